//! The output layouts (`--format`): `qa.jsonl` alone, the records again in
//! a trainer's layout, or in shards with the images. [`registry`] is the one
//! list of them; each trainer layout is one file here (its records file, its
//! item, its registration), the shard formats live in
//! [`shards`](crate::generate::shards).
//!
//! Every trainer layout has one `<image>` tag per image, all of them before
//! the question (the six cameras in the record's order), and the answer as
//! the assistant turn with no tag; where its image paths are rooted is
//! [`PathMap`](crate::generate::trainer::PathMap)'s rule.

mod internvl;
mod llava;
mod qwen;
mod registry;
pub(crate) mod sharegpt;

use std::path::Path;

use serde_json::Value;

use super::record::QaRecord;

pub use registry::Format;

/// What a layout writes beside `qa.jsonl`.
#[derive(Clone, Copy)]
pub enum FormatKind {
    /// Nothing: `qa.jsonl` is the layout.
    Records,
    /// A trainer's records file (and its registration, if it needs one).
    Trainer(&'static dyn TrainerLayout),
    /// Shards holding the records and their images, instead of `images/`.
    Shards,
}

/// A trainer's layout of the records: one file of items beside `qa.jsonl`.
pub trait TrainerLayout: Sync {
    /// The file its records go to (in OUT), and whether it is JSON Lines
    /// (else one JSON array, an item a line).
    fn records_file(&self) -> (&'static str, bool);

    /// Whether, when no image root was given, it writes the records' own
    /// image paths (LLaVA, as it always has) instead of paths from OUT.
    fn keeps_record_paths(&self) -> bool {
        false
    }

    /// Whether its items hold the images' sizes (read from the images'
    /// headers where the run did not make them).
    fn needs_sizes(&self) -> bool {
        false
    }

    /// One record's item, given its images' paths as the layout writes them
    /// and their (width, height), in the record's order.
    fn item(&self, r: &QaRecord, images: &[String], sizes: &[(u32, u32)]) -> Value;

    /// The registration file it needs beside its records, as (file name,
    /// contents), if any. `out` is the final output folder, `image_root`
    /// the absolute folder its image paths are relative to, `records` the
    /// number of records.
    fn registration(
        &self,
        _out: &Path,
        _image_root: &Path,
        _records: usize,
    ) -> std::io::Result<Option<(&'static str, Value)>> {
        Ok(None)
    }
}

/// One `<image>` tag, then `sep`, per image of `r`.
fn image_tags(r: &QaRecord, sep: &str) -> String {
    format!("<image>{sep}").repeat(r.images.len())
}

/// The `conversations` of LLaVA, InternVL and Qwen-VL: the human turn (one
/// `<image>` line per image, then the question) and the answer.
fn conversations(r: &QaRecord) -> Value {
    serde_json::json!([
        {"from": "human", "value": format!("{}{}", image_tags(r, "\n"), r.question)},
        {"from": "gpt", "value": r.answer},
    ])
}

impl Format {
    /// Whether this is a shard format (the images go into the shards, not `images/`).
    pub fn is_shards(self) -> bool {
        matches!(self.kind(), FormatKind::Shards)
    }

    /// The trainer layout it writes, if it is one.
    pub fn trainer(self) -> Option<&'static dyn TrainerLayout> {
        match self.kind() {
            FormatKind::Trainer(layout) => Some(layout),
            FormatKind::Records | FormatKind::Shards => None,
        }
    }

    /// Why this build cannot write the format, if it cannot (Parquet without
    /// the `parquet` feature).
    pub fn unavailable(self) -> Option<String> {
        (self == Format::Parquet && !cfg!(feature = "parquet")).then(|| {
            "format parquet: this saqa was built without Parquet (cargo feature `parquet`; \
             the Python wheel has it)"
                .to_string()
        })
    }

    /// The layout named `name` (see [`Format::name`]).
    pub fn from_name(name: &str) -> Option<Format> {
        Format::ALL.into_iter().find(|f| f.name() == name)
    }
}

impl std::str::FromStr for Format {
    type Err = String;
    /// A layout by its name, or an error listing the names.
    fn from_str(s: &str) -> Result<Self, String> {
        Format::from_name(s)
            .ok_or_else(|| format!("format {s:?}: expected one of {}", Format::NAMES.join(", ")))
    }
}
