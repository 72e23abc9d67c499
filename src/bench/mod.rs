//! Benchmark construction: the 3D-grounding benchmark and the open-loop
//! planning ground truth, each record self-contained, and the manifest that
//! names a benchmark file by id and hash.

/// The split the benchmarks are built from unless another is named: the
/// held-out one.
pub const DEFAULT_SPLIT: &str = "val";

pub mod grounding;
pub mod manifest;
pub mod planning;
