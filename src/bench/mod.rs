//! Benchmark construction: the 3D-grounding benchmark and the open-loop
//! planning ground truth, each record self-contained.

pub mod grounding;
pub mod planning;
