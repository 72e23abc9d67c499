//! `saqa generate`: the SA-QA dataset for a split, written as it is made.
//!
//! Samples are processed in chunks, in parallel within a chunk, and written
//! in a fixed order (scene name, timestamp, task, k), so the same seed gives
//! byte-identical output whatever the thread count, and memory stays flat as
//! the split grows. `qa.jsonl` (and `llava.json`) are written to a temp file
//! and renamed when complete; each rendered image is written the same way.
//!
//! Shards: `--shard K/N` (0 <= K < N) keeps the K-th of N contiguous ranges
//! of the split's name-sorted scene list (`[K*n/N, (K+1)*n/N)`). Records
//! depend only on (seed, sample, task, k), so the shards' `qa.jsonl` files
//! concatenated in shard order are exactly the unsharded run's.

pub mod combine;
mod config;
mod error;
mod images;
mod layouts;
mod pipeline;
mod record;
pub mod run;
pub mod shards;
pub mod stats;
mod summary;
pub mod trainer;

pub use config::{
    DEFAULT_CHUNK, DEFAULT_JPEG_QUALITY, DEFAULT_SHARD_BYTES, GenerateConfig, MIN_SHARD_BYTES,
};
pub use error::GenerateError;
pub use images::blind_image_name;
pub use layouts::{Format, FormatKind, TrainerLayout};
pub use pipeline::generate;
pub use record::{ImageRef, PromptGeometry, QaRecord};
pub use summary::{Summary, TaskCounts};
