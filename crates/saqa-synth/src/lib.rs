//! The bundled example data: a small synthetic world written in the REAL
//! on-disk formats (nuScenes tables, camera JPEGs, `.pcd.bin` sweeps,
//! OpenLane-V2 frames and index, a map-expansion JSON, a splits file).
//!
//! Deterministic by construction: no clock, no randomness, no hash-map order
//! reaches the output, so regenerating reproduces `fixtures/` byte for byte
//! (`saqa synth --out fixtures`; a test checks it).
//!
//! What the world holds (see [`world::scenes`]): three scenes of 10
//! keyframes at 2 Hz on roads of different curvature (two train, one val),
//! with moving and parked cars, a truck, a bus, a trailer, a construction
//! vehicle, motorcycles, bicycles, adults, children, cones, barriers and a
//! non-target cart. Annotated boxes are those within 60 m of the ego; their
//! `num_lidar_pts` are counted in the simulated sweep with nuscenes-devkit's
//! `points_in_box` rule, and their visibility level is the fraction of the
//! box's pixels that are in front in the six rendered images. The world has
//! no radar: `num_radar_pts` is 0.

pub mod demo;
mod example;
mod lidar;
mod map;
mod openlane;
mod raycast;
mod render;
mod schema;
pub mod trainval;
pub mod world;
mod writer;

use std::path::{Path, PathBuf};

use example::{README, WorldPlan, write_world};

/// Why writing a synthetic world failed.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// A file or folder could not be created or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// A table, image or map could not be encoded.
    #[error("encoding {}: {message}", path.display())]
    Encode {
        /// The file being written.
        path: PathBuf,
        /// The encoder's message.
        message: String,
    },
    /// The output folder could not be prepared or put in place.
    #[error(transparent)]
    Folder(#[from] saqa::output::FolderError),
}

/// What was written.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SynthSummary {
    /// Scenes written.
    pub scenes: usize,
    /// Keyframes (`sample` records) written.
    pub samples: usize,
    /// `sample_annotation` records written.
    pub annotations: usize,
    /// Camera JPEGs written (none for the trainval preset).
    pub images: usize,
    /// LIDAR_TOP `.pcd.bin` sweeps written (none for the trainval preset).
    pub sweeps: usize,
    /// Points in all the sweeps written.
    pub lidar_points: usize,
    /// OpenLane-V2 frame files written.
    pub openlane_frames: usize,
    /// Files written in all.
    pub files: usize,
}

/// Which world to write.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Preset {
    /// The bundled example data (`fixtures/`): images, sweeps, maps, OpenLane-V2.
    Fixtures,
    /// The fusion model's training world (`saqa train`): `train_scenes` +
    /// `val_scenes` procedurally laid out scenes of 10 keyframes, cameras at
    /// 800 x 450, in the same formats as the fixtures (see [`demo`]).
    Demo {
        /// Scenes in the `train` split.
        train_scenes: usize,
        /// Scenes in the `val` split.
        val_scenes: usize,
    },
    /// Tables at nuScenes v1.0-trainval's record counts times `scale` (no sensor files).
    Trainval {
        /// Factor on every record count (1 gives v1.0-trainval's; at least one scene).
        scale: f64,
    },
}

/// Write the world under `out`, atomically: everything goes to a sibling
/// staging folder first, which replaces `out` at the end (see
/// [`OutputFolder`](saqa::output::OutputFolder)). `out` must be absent,
/// empty or a world saqa wrote before (its `.saqa-world` marker), unless
/// `force`; a file is never replaced.
pub fn generate(
    out: &Path,
    preset: Preset,
    force: bool,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<SynthSummary, SynthError> {
    let folder = saqa::output::OutputFolder::begin(out, saqa::output::FolderKind::World, force)?;
    let tmp = folder.path();
    let summary = match preset {
        Preset::Fixtures => write_world(
            tmp,
            &WorldPlan {
                scenes: world::scenes(),
                cameras: world::cameras(),
                readme: README,
            },
            progress,
        ),
        Preset::Demo {
            train_scenes,
            val_scenes,
        } => write_world(
            tmp,
            &WorldPlan {
                scenes: demo::scenes(train_scenes, val_scenes),
                cameras: world::cameras().map(|c| c.scaled(0.5)),
                readme: demo::README,
            },
            progress,
        ),
        Preset::Trainval { scale } => {
            trainval::write_trainval(tmp, &trainval::Counts::TRAINVAL.scaled(scale), progress)
        }
    }?;
    folder.commit()?;
    Ok(summary)
}
