//! The command's integration tests, in one binary: each file beside this
//! one is a module of it (`cargo test -p saqa-cli --test command hardening::`
//! runs one). `train.rs`, the fusion model's demo, keeps its own binary,
//! built only with `--features model`.

#[path = "../../../tests/common/mod.rs"]
mod common;

mod book;
mod cli;
mod cli_inspect;
mod hardening;
mod output_safety;
