//! The library's integration tests, in one binary: each file beside this
//! one is a module of it (`cargo test --test suite shards::` runs one), so
//! they share one build and one link instead of one each. `memory.rs` keeps
//! a binary of its own (it measures the process's peak memory, so no other
//! test may allocate beside it), as do the fusion model's tests, built only
//! with `--features model`.

mod common;

mod baseline;
mod cache;
mod doc_paths;
mod eval;
mod fixtures;
mod gallery;
mod generate;
mod golden;
mod loader;
mod lyft;
mod module_graph;
mod openlane_splits;
mod readers;
mod real_sample;
mod render;
mod shards;
mod task_properties;
mod templates;
mod trainer_formats;
mod trainval;
