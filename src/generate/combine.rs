//! `saqa combine`: the outputs of one run's scene shards (`generate
//! --shard K/N`, one per machine or job) made into the output of the whole
//! run.
//!
//! The parts are given in shard order. The result holds `qa.jsonl`, the
//! parts' files concatenated (byte for byte the unsharded run's), and
//! `summary.json`, the parts' counts added (the unsharded run's, but that a
//! `blind` run counts each part's own blank images). Its images are the
//! parts' own files, hard-linked where the file system allows and copied
//! where it does not: for `jsonl` their `images/` folders, for `webdataset`
//! and `parquet` their shards, numbered on across the parts, with one
//! `saqa-index.json` listing them all (for `parquet` also
//! `dataset_info.json`). Read in the index's order, the shards give the
//! unsharded run's samples, each member byte for byte; only where one shard
//! ends and the next begins differs.
//!
//! Records are written in scene-name order and shards are contiguous
//! ranges of the name-sorted scene list, so parts out of order (or one part
//! twice) are caught: each part's first scene must come after the previous
//! part's last. A shard format's index also names its part (`K/N`); those
//! must be 0/N, 1/N, ... N-1/N, all of them.

use std::path::{Path, PathBuf};

use super::Format;
use super::shards::{INDEX_FILE, ShardEntry, ShardIndex};
use crate::output::{FolderKind, OutputFolder};

/// Why parts could not be combined.
#[derive(Debug, thiserror::Error)]
pub enum CombineError {
    /// No part was given.
    #[error("no parts to combine: give the output folders of a run's shards, in shard order")]
    NoParts,
    /// A part is not what `generate` writes, or does not go with the others.
    #[error("{}: {problem}", part.display())]
    Part {
        /// The part's folder.
        part: PathBuf,
        /// What is wrong with it.
        problem: String,
    },
    /// A part's file could not be read.
    #[error("{}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The output folder cannot be used, locked or replaced.
    #[error(transparent)]
    Folder(#[from] crate::output::FolderError),
    /// Writing the output.
    #[error(transparent)]
    Write(#[from] crate::output::OutputError),
}

/// What `combine` wrote.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CombineSummary {
    /// Parts combined.
    pub parts: usize,
    /// Records in the combined `qa.jsonl`.
    pub records: usize,
    /// The format of the parts: `jsonl` (loose images) or a shard format.
    pub format: String,
    /// Image files (loose) or shards brought in.
    pub files: usize,
    /// Of those, how many were copied because a hard link was not possible.
    pub copied: usize,
    /// The combined summary (`summary.json`).
    pub summary: super::Summary,
}

/// One part as read: its records file, summary, index and scene range.
struct Part {
    dir: PathBuf,
    summary: super::Summary,
    index: Option<ShardIndex>,
    first_scene: Option<String>,
    last_scene: Option<String>,
    records: usize,
}

/// Combine `parts` (the output folders of one run's scene shards, in shard
/// order) into the folder `out`, replaced as a whole as `generate` replaces
/// its output (`force` as there). `out` may not hold a part.
pub fn combine(parts: &[PathBuf], out: &Path, force: bool) -> Result<CombineSummary, CombineError> {
    if parts.is_empty() {
        return Err(CombineError::NoParts);
    }
    let read: Vec<Part> = parts
        .iter()
        .map(|p| read_part(p))
        .collect::<Result<_, _>>()?;
    check_order(&read)?;
    let held: Vec<&Path> = parts.iter().map(PathBuf::as_path).collect();
    crate::output::refuse_holding_inputs(out, &held)?;
    let folder = OutputFolder::begin(out, FolderKind::Generated, force)?;
    let staging = folder.path().to_path_buf();

    let mut qa = crate::output::AtomicFile::create(&staging.join("qa.jsonl"))?;
    let mut records = 0;
    for part in &read {
        let path = part.dir.join("qa.jsonl");
        let bytes = std::fs::read(&path).map_err(|source| CombineError::Read { path, source })?;
        qa.write(&bytes)?;
        records += part.records;
    }
    qa.commit()?;

    let mut summary = super::Summary::default();
    for part in &read {
        summary.add(&part.summary);
    }
    let (mut files, mut copied) = (0, 0);
    let format = match &read[0].index {
        None => {
            let images = staging.join("images");
            for part in &read {
                let from = part.dir.join("images");
                if !from.is_dir() {
                    continue;
                }
                if !images.is_dir() {
                    std::fs::create_dir(&images).map_err(|source| write_err(&images, source))?;
                }
                let mut names = read_dir_sorted(&from)?;
                names.retain(|n| !n.starts_with('.'));
                for name in names {
                    let to = images.join(&name);
                    if to.exists() {
                        // The blank image of a blind run: the same bytes in every part.
                        continue;
                    }
                    copied += usize::from(link_or_copy(&from.join(&name), &to)?);
                    files += 1;
                }
            }
            Format::Jsonl.name().to_string()
        }
        Some(first) => {
            let format = shard_format(&first.format).expect("checked when the part was read");
            let mut shards = Vec::new();
            if format == Format::Parquet {
                let dir = staging.join(super::shards::PARQUET_DIR);
                std::fs::create_dir(&dir).map_err(|source| write_err(&dir, source))?;
            }
            for part in &read {
                let index = part
                    .index
                    .as_ref()
                    .expect("checked: every part has an index");
                for entry in &index.shards {
                    let file = super::shards::shard_file(format, shards.len());
                    let from = part.dir.join(&entry.file);
                    copied += usize::from(link_or_copy(&from, &staging.join(&file))?);
                    files += 1;
                    shards.push(ShardEntry {
                        file,
                        samples: entry.samples,
                        bytes: entry.bytes,
                    });
                }
            }
            let index = ShardIndex {
                format: format.name().to_string(),
                samples: shards.iter().map(|s| s.samples).sum(),
                shards,
                scene_shard: Some(crate::source::Shard::ALL.to_string()),
                summary: Some(
                    serde_json::to_value(&summary)
                        .map_err(|e| write_err(&staging.join(INDEX_FILE), e.into()))?,
                ),
            };
            write_json(&staging.join(INDEX_FILE), &index)?;
            if format == Format::Parquet {
                // Every part registers the same name and folder.
                let reg = super::shards::REGISTRATION_FILE;
                let from = read[0].dir.join(reg);
                if from.is_file() {
                    link_or_copy(&from, &staging.join(reg))?;
                }
            }
            format.name().to_string()
        }
    };
    write_json(&staging.join("summary.json"), &summary)?;
    folder.commit()?;
    Ok(CombineSummary {
        parts: read.len(),
        records,
        format,
        files,
        copied,
        summary,
    })
}

fn read_part(dir: &Path) -> Result<Part, CombineError> {
    let problem = |problem: String| CombineError::Part {
        part: dir.to_path_buf(),
        problem,
    };
    if !dir.is_dir() {
        return Err(problem(
            "no such folder (give the output folders of the run's parts)".to_string(),
        ));
    }
    if !dir.join(FolderKind::Generated.marker()).is_file() {
        return Err(problem(format!(
            "not a saqa generate output (no {} marker)",
            FolderKind::Generated.marker()
        )));
    }
    let json = |name: &str| -> Result<serde_json::Value, CombineError> {
        let path = dir.join(name);
        let bytes = std::fs::read(&path).map_err(|source| CombineError::Read {
            path: path.clone(),
            source,
        })?;
        serde_json::from_slice(&bytes).map_err(|e| CombineError::Part {
            part: dir.to_path_buf(),
            problem: format!("{name}: not JSON ({e})"),
        })
    };
    let summary = serde_json::from_value(json("summary.json")?)
        .map_err(|e| problem(format!("summary.json: not a generate summary ({e})")))?;
    let index = if dir.join(INDEX_FILE).is_file() {
        let v = json(INDEX_FILE)?;
        let index = serde_json::from_value::<ShardIndex>(v)
            .map_err(|e| problem(format!("{INDEX_FILE}: not a shard index ({e})")))?;
        if shard_format(&index.format).is_none() {
            return Err(problem(format!(
                "{INDEX_FILE}: format {:?} is not a shard format (webdataset, parquet)",
                index.format
            )));
        }
        Some(index)
    } else {
        None
    };
    let (mut first_scene, mut last_scene, mut records) = (None, None, 0);
    for r in super::stats::qa_records(&dir.join("qa.jsonl")).map_err(|e| problem(e.to_string()))? {
        let (_, r) = r.map_err(|e| problem(e.to_string()))?;
        if first_scene.is_none() {
            first_scene = Some(r.scene.clone());
        }
        last_scene = Some(r.scene);
        records += 1;
    }
    Ok(Part {
        dir: dir.to_path_buf(),
        summary,
        index,
        first_scene,
        last_scene,
        records,
    })
}

/// The parts are of one format, each shard format's part named in order, and their scenes ascending.
fn check_order(parts: &[Part]) -> Result<(), CombineError> {
    let problem = |p: &Part, problem: String| CombineError::Part {
        part: p.dir.clone(),
        problem,
    };
    let format = |p: &Part| {
        p.index
            .as_ref()
            .map_or(Format::Jsonl.name(), |i| i.format.as_str())
            .to_string()
    };
    let first = format(&parts[0]);
    for p in parts {
        if format(p) != first {
            return Err(problem(
                p,
                format!(
                    "format {}, but the first part's is {first}: parts of one run share its format",
                    format(p)
                ),
            ));
        }
    }
    for (k, p) in parts.iter().enumerate() {
        if let Some(index) = &p.index {
            let want = crate::source::Shard {
                index: k,
                count: parts.len(),
            }
            .to_string();
            match &index.scene_shard {
                Some(s) if *s == want => {}
                Some(s) => {
                    return Err(problem(
                        p,
                        format!(
                            "part {} of those given is scene shard {s}, expected {want} (give all \
                             N parts of the run, in shard order)",
                            k + 1
                        ),
                    ));
                }
                None => {
                    return Err(problem(
                        p,
                        format!("{INDEX_FILE} names no scene shard: not written by generate"),
                    ));
                }
            }
        }
    }
    let mut last: Option<(&Part, &String)> = None;
    for p in parts {
        if let (Some((prev, prev_last)), Some(first)) = (last, &p.first_scene)
            && first <= prev_last
        {
            return Err(problem(
                p,
                format!(
                    "its first scene {first} does not come after {prev_last}, the last of {}: \
                     give the parts in shard order, each once",
                    prev.dir.display()
                ),
            ));
        }
        if let Some(l) = &p.last_scene {
            last = Some((p, l));
        }
    }
    Ok(())
}

/// The shard format named `name`.
fn shard_format(name: &str) -> Option<Format> {
    Format::from_name(name).filter(|f| f.is_shards())
}

/// Hard-link `from` to `to`, or copy it where a link is not possible; `true` when copied.
fn link_or_copy(from: &Path, to: &Path) -> Result<bool, CombineError> {
    if std::fs::hard_link(from, to).is_ok() {
        return Ok(false);
    }
    std::fs::copy(from, to).map_err(|source| CombineError::Read {
        path: from.to_path_buf(),
        source,
    })?;
    Ok(true)
}

fn read_dir_sorted(dir: &Path) -> Result<Vec<String>, CombineError> {
    let err = |source| CombineError::Read {
        path: dir.to_path_buf(),
        source,
    };
    let mut names = Vec::new();
    for e in std::fs::read_dir(dir).map_err(err)? {
        let e = e.map_err(err)?;
        names.push(e.file_name().to_string_lossy().into_owned());
    }
    names.sort();
    Ok(names)
}

fn write_err(path: &Path, source: std::io::Error) -> CombineError {
    CombineError::Write(crate::output::OutputError {
        path: path.to_path_buf(),
        source,
    })
}

fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<(), CombineError> {
    let mut bytes = serde_json::to_vec_pretty(value).map_err(|e| write_err(path, e.into()))?;
    bytes.push(b'\n');
    crate::output::write_atomic(path, &bytes)?;
    Ok(())
}
