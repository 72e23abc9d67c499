//! `saqa-run.json`: what made a run's output folder, written by `generate`
//! beside `qa.jsonl` (every format), so that `combine` can tell the parts of
//! one run from parts of different runs and check each part against its own
//! files.
//!
//! It holds the part's scene shard (`K/N`), every setting that changes the
//! records or the files (`settings`), and what `qa.jsonl` must be: its record
//! count, its size in bytes and a 64-bit content hash ([`ContentHash`]).

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

/// The run record's file, in the output folder.
pub const RUN_FILE: &str = "saqa-run.json";

/// `saqa-run.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// The saqa that wrote the run.
    pub saqa_version: String,
    /// The part of the split's scenes the run covered (`K/N` of `--shard`; `0/1`: all).
    pub scene_shard: String,
    /// Every setting that changes the records or the files, by name (see [`settings`]).
    pub settings: BTreeMap<String, Value>,
    /// The dataroot the run read, absolute (a trainer layout's image paths lead into it).
    pub dataroot: String,
    /// Records in `qa.jsonl`.
    pub records: usize,
    /// `qa.jsonl`'s size in bytes.
    pub qa_bytes: u64,
    /// `qa.jsonl`'s [`ContentHash`], 16 hex digits.
    pub qa_hash: String,
}

/// The settings of a run that its parts must share, by name: the format, the
/// split's scenes (their count and a hash of their names), the tasks and their
/// draws, the seed and epoch, the task rules, the images (rendered or not, blind, JPEG
/// quality), the shard size of a shard format and the image root of a trainer
/// layout (and whether its unresolved paths were allowed). Not the scene
/// shard (each part's own) nor where OUT is.
pub fn settings(config: &super::config::GenerateConfig) -> BTreeMap<String, Value> {
    let names: Vec<&str> = config.split_scenes.iter().map(String::as_str).collect();
    let per_task: BTreeMap<&str, usize> = config
        .per_task
        .iter()
        .map(|(t, n)| (t.code(), *n))
        .collect();
    let mut s = BTreeMap::new();
    let mut put = |k: &str, v: Value| {
        s.insert(k.to_string(), v);
    };
    put("format", json!(config.format.name()));
    put("split_scenes", json!(names.len()));
    put(
        "split_scenes_hash",
        json!(format!("{:016x}", crate::seed::hash64(&names))),
    );
    put(
        "tasks",
        json!(config.tasks.iter().map(|t| t.code()).collect::<Vec<_>>()),
    );
    put("per_sample", json!(config.per_sample));
    put("per_task", json!(per_task));
    put("seed", json!(config.seed));
    put("epoch", json!(config.epoch));
    put("images", json!(config.images));
    put("blind", json!(config.blind));
    put("jpeg_quality", json!(config.jpeg_quality));
    put(
        "shard_size",
        json!(config.format.is_shards().then_some(config.shard_bytes)),
    );
    put(
        "image_root",
        json!(config.image_root.as_ref().map(|r| {
            match r {
                super::trainer::ImageRoot::Out => "out".to_string(),
                super::trainer::ImageRoot::Absolute => "absolute".to_string(),
                // Absolute, so that it means the same folder from wherever a
                // part is combined.
                super::trainer::ImageRoot::Dir(d) => crate::files::lexical_absolute(d)
                    .unwrap_or_else(|_| d.clone())
                    .to_string_lossy()
                    .into_owned(),
            }
        })),
    );
    put("allow_unresolved", json!(config.allow_unresolved));
    s.extend(config.task_config.settings());
    s
}

/// The first setting in which `b` differs from `a`: its name and both values
/// (`null` where one lacks it).
pub fn first_difference(
    a: &BTreeMap<String, Value>,
    b: &BTreeMap<String, Value>,
) -> Option<(String, Value, Value)> {
    let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    keys.into_iter().find_map(|k| {
        let (x, y) = (
            a.get(k).cloned().unwrap_or(Value::Null),
            b.get(k).cloned().unwrap_or(Value::Null),
        );
        (x != y).then(|| (k.clone(), x, y))
    })
}

/// A 64-bit content hash of a byte stream, fed in any pieces: FNV-1a over
/// the bytes, then the splitmix64 finaliser (as [`crate::seed::hash64`], a
/// check against truncation and edits, not a cryptographic digest).
#[derive(Debug, Clone, Copy)]
pub struct ContentHash {
    h: u64,
    bytes: u64,
}

impl Default for ContentHash {
    fn default() -> Self {
        ContentHash {
            h: crate::seed::FNV_BASIS,
            bytes: 0,
        }
    }
}

impl ContentHash {
    /// Feed more bytes.
    pub fn update(&mut self, bytes: &[u8]) {
        self.h = crate::seed::fnv1a(self.h, bytes);
        self.bytes += bytes.len() as u64;
    }

    /// Bytes fed so far.
    pub fn len(&self) -> u64 {
        self.bytes
    }

    /// Whether nothing was fed.
    pub fn is_empty(&self) -> bool {
        self.bytes == 0
    }

    /// The hash as 16 hex digits.
    pub fn hex(&self) -> String {
        format!("{:016x}", crate::seed::finalise(self.h))
    }

    /// The hash of a whole file, read in pieces.
    pub fn of_file(path: &Path) -> std::io::Result<ContentHash> {
        use std::io::Read;
        let mut f = std::fs::File::open(path)?;
        let mut hash = ContentHash::default();
        let mut buf = vec![0u8; 1 << 16];
        loop {
            let n = f.read(&mut buf)?;
            if n == 0 {
                return Ok(hash);
            }
            hash.update(&buf[..n]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_content_hash_is_the_same_in_any_pieces_and_tells_a_cut() {
        let text = b"{\"id\": \"SP-01-a-0\"}\n{\"id\": \"SP-01-b-0\"}\n";
        let mut whole = ContentHash::default();
        whole.update(text);
        let mut pieces = ContentHash::default();
        for chunk in text.chunks(7) {
            pieces.update(chunk);
        }
        assert_eq!(whole.hex(), pieces.hex());
        assert_eq!(whole.len(), text.len() as u64);
        let mut cut = ContentHash::default();
        cut.update(&text[..text.len() - 1]);
        assert_ne!(cut.hex(), whole.hex());
    }
}
