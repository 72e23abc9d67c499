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
mod lidar;
mod raycast;
mod render;
pub mod trainval;
pub mod world;
mod write;

pub use write::{Preset, SynthError, SynthSummary, generate};
