//! saqa: spatial-aware question answering for driving VLMs.
//!
//! Reads nuScenes-schema tables and OpenLane-V2 lane centerlines, builds an
//! ego-frame model of each keyframe ([`scene::Scene`]), and (in later
//! modules) turns it into SA-QA pairs and evaluates model answers.
//! See `SPEC.md`-derived docs in each module and the README.

pub mod bench;
pub mod cli;
pub mod eval;
pub mod generate;
pub mod geometry;
pub mod loader;
#[cfg(feature = "model")]
pub mod model;
pub mod nuscenes;
pub mod openlane;
pub mod output;
pub mod render;
pub mod scene;
pub mod seed;
pub mod splits;
pub mod synth;
pub mod tasks;
