//! saqa: spatial-aware question answering for driving VLMs.
//!
//! Reads nuScenes-schema tables and OpenLane-V2 lane centerlines, builds an
//! ego-frame model of each keyframe ([`scene::Scene`]), turns it into SA-QA
//! pairs ([`tasks`], [`generate`], [`loader`]), builds benchmarks ([`bench`](mod@bench))
//! and evaluates model answers ([`eval`]). With the `model` feature, the
//! Gradual Fusion Q-Former (`model`). Dependencies point one way: geometry
//! <- scene <- readers, tasks, render, eval <- loader <- model <- cli.

pub mod bench;
pub mod cli;
pub mod eval;
pub mod files;
pub mod generate;
pub mod geometry;
pub mod json_location;
pub mod loader;
#[cfg(feature = "model")]
pub mod model;
pub mod nuscenes;
pub mod openlane;
pub mod output;
pub mod render;
pub mod scene;
pub mod seed;
pub mod source;
pub mod splits;
pub mod synth;
pub mod tasks;
