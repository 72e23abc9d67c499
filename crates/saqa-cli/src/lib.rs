//! The library half of the `saqa` command: the training application of the
//! fusion model, `saqa train` (feature `model`), kept a library so that its
//! tests (`crates/saqa-cli/tests/train.rs`) can drive its parts. The rest of
//! the command is the binary (`crates/saqa-cli/src/main.rs`).

#[cfg(feature = "model")]
pub mod train;
