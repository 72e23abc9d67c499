//! The scene source: the nuScenes tables joined with the OpenLane-V2 lanes,
//! and a split's scene names turned into its samples in order. Generation,
//! the loader, `inspect`, `show`, `bench` and `train` all read keyframes
//! through here.

use std::collections::BTreeMap;

use crate::nuscenes::{NuScenes, SceneError, SceneOptions};
use crate::openlane::{OpenLaneError, SubsetIndex};
use crate::scene::{CameraChannel, Scene};

/// Why a keyframe could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// The nuScenes tables or sensor files.
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// The OpenLane-V2 frame of the keyframe.
    #[error(transparent)]
    OpenLane(#[from] OpenLaneError),
}

/// The scene model of a sample with its lanes (when OpenLane-V2 covers it,
/// matched by scene token and CAM_FRONT timestamp).
pub fn scene_with_lanes(
    db: &NuScenes,
    openlane: Option<&SubsetIndex>,
    token: &str,
    options: SceneOptions,
) -> Result<Scene, SourceError> {
    let mut scene = db.build_scene(token, options)?;
    if let (Some(index), Some(front)) = (openlane, scene.camera(CameraChannel::Front))
        && let Some(lanes) = index.lanes_for(
            &scene.scene_token,
            front.timestamp_us,
            &scene.ego_from_global,
        )?
    {
        scene.lanes = lanes;
    }
    Ok(scene)
}

/// The samples of a split's scenes.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SplitSamples {
    /// Sample tokens in (scene name, timestamp) order.
    pub samples: Vec<String>,
    /// Scenes found in the tables.
    pub scenes: usize,
    /// Scene names not in the tables (e.g. a mini database with the full split lists).
    pub scenes_not_in_tables: usize,
}

/// The samples of the scenes named `names` (sorted by name, repeats
/// dropped), keeping the scenes at positions `shard.0` modulo `shard.1` of
/// that sorted list (`(0, 1)` keeps all).
pub fn split_samples(db: &NuScenes, names: &[String], shard: (usize, usize)) -> SplitSamples {
    let mut sorted: Vec<&String> = names.iter().collect();
    sorted.sort();
    sorted.dedup();
    let by_name: BTreeMap<&str, &crate::nuscenes::tables::Scene> = db
        .scene
        .records()
        .iter()
        .map(|s| (s.name.as_str(), s))
        .collect();
    let (index, count) = (shard.0, shard.1.max(1));
    let mut out = SplitSamples::default();
    for (i, name) in sorted.iter().enumerate() {
        if i % count != index {
            continue;
        }
        match by_name.get(name.as_str()) {
            Some(scene) => {
                out.scenes += 1;
                out.samples
                    .extend(db.scene_samples(scene).iter().map(|s| s.token.to_string()));
            }
            None => out.scenes_not_in_tables += 1,
        }
    }
    out
}
