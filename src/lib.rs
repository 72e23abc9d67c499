#![warn(missing_docs)]
//! saqa: spatial-aware question answering for driving VLMs.
//!
//! Reads nuScenes-schema tables and OpenLane-V2 lane centerlines, builds an
//! ego-frame model of each keyframe ([`scene::Keyframe`]), turns it into SA-QA
//! pairs ([`tasks`], [`generate`](mod@generate), [`loader`]), builds benchmarks ([`bench`](mod@bench))
//! and evaluates model answers ([`eval`]). [`source`] opens a dataset (tables,
//! lanes, splits) as the CLI and the Python package do. With the `model`
//! feature, the Gradual Fusion Q-Former (`model`).
//!
//! The types most programs need are at the root:
//!
//! ```no_run
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! use std::sync::Arc;
//! // The bundled example data, with its lanes and splits.
//! let source = saqa::Source::open(&saqa::OpenOptions::default())?;
//! let scenes = source.split_scenes("train")?;
//! let dataset = saqa::SaqaDataset::new(
//!     source.db.clone(),
//!     source.openlane.clone(),
//!     Arc::new(saqa::Templates::bundled()?),
//!     &scenes,
//!     saqa::LoaderConfig::default(),
//! )?;
//! if let saqa::Slot::Item(item) = dataset.get(0, 0)? {
//!     println!("{}: {} -> {}", item.id, item.question, item.answer);
//! }
//! # Ok(())
//! # }
//! ```
//!
//! Layers, lowest first; a module imports only modules of lower layers
//! (`tests/module_graph.rs` declares the order and checks it):
//!
//! 1. `geometry`, `files`, `seed`, `json_location`; `output` (on `files`).
//! 2. `scene`, the ego-frame keyframe model (on `geometry` only).
//! 3. The readers `nuscenes` and `openlane`, which build it; then `splits`
//!    and `source` (a dataset opened: tables, lanes, splits).
//! 4. `tasks` (the eight SA-QA tasks, on `scene`), then `render` (prompts
//!    laid out and drawn into camera images, on `tasks`).
//! 5. `generate` (QA records and files), then `bench` (benchmark records),
//!    then `eval` (which imports `bench`'s record types, never the other way).
//! 6. `loader` (items in memory), `show` and `gallery` (pictures of records).
//! 7. `model` (feature `model`).
//!
//! The library prints nothing and parses no command line: the `saqa`
//! command (`crates/saqa-cli`, with `saqa train`), the synthetic worlds
//! (`crates/saqa-synth`) and the Python binding (`python/`) are crates of
//! their own on top of it.

pub mod bench;
pub mod eval;
pub mod files;
pub mod gallery;
pub mod generate;
pub mod geometry;
pub(crate) mod json_location;
pub mod loader;
#[cfg(feature = "model")]
pub mod model;
pub mod nuscenes;
pub mod openlane;
pub mod output;
pub mod render;
pub mod scene;
pub mod seed;
pub mod show;
pub mod source;
pub mod splits;
pub mod tasks;

// The surface most programs need, at the root.
pub use generate::{GenerateConfig, QaRecord, Summary, generate};
pub use loader::{Item, LoaderConfig, LoaderError, Partition, SaqaDataset, Slot};
pub use nuscenes::NuScenes;
pub use scene::{CameraChannel, DetectionClass, DistanceRange, Keyframe};
pub use source::{OpenOptions, Shard, Source};
pub use tasks::{TaskConfig, TaskId, Templates};

/// An error and its causes joined by ": ", leaving out a cause whose text
/// the message already ends with (library errors often name their source):
/// what the CLI prints, and the Python package's `SaqaError` message.
pub fn error_message(err: &(dyn std::error::Error + 'static)) -> String {
    let mut text = String::new();
    let mut cause = Some(err);
    while let Some(c) = cause {
        let part = c.to_string();
        if !text.ends_with(&part) {
            if !text.is_empty() {
                text.push_str(": ");
            }
            text.push_str(&part);
        }
        cause = c.source();
    }
    text
}
