//! `saqa combine`: the outputs of one run's scene shards (`generate
//! --shard K/N`, one per machine or job) made into the output of the whole
//! run.
//!
//! The parts are given in shard order. The result holds `qa.jsonl`, the
//! parts' files concatenated (byte for byte the unsharded run's),
//! `summary.json`, the parts' counts added (the unsharded run's, but that a
//! `blind` run counts each part's own blank images), and `saqa-run.json`.
//! Its images are the parts' own files, hard-linked where the file system
//! allows and copied where it does not: for a loose run the rendered images
//! its records name, for `webdataset` and `parquet` their shards, numbered
//! on across the parts, with one `saqa-index.json` listing them all (for
//! `parquet` also `dataset_info.json`). A trainer layout (`llava`,
//! `sharegpt`, `internvl`, `qwen`) is written anew from the combined records,
//! as the unsharded run writes it. Read in the index's order, the shards give
//! the unsharded run's samples, each member byte for byte; only where one
//! shard ends and the next begins differs.
//!
//! Nothing a part says is taken on trust. Each part must be a folder that
//! `generate` wrote, with its `saqa-run.json`; its `qa.jsonl` must have the
//! record count, size and content hash that file gives, and its summary the
//! same count; a shard part's index must name exactly the files `generate`
//! names (`saqa-000000.tar`, ...: never a path out of the part), each a
//! regular file (not a link) of the size listed, every tar walked to its end
//! with the samples listed; a loose part's every rendered image must be a
//! regular file in its `images/`. The parts must share every setting of
//! `saqa-run.json` (format, split, tasks, draws, seed, rules, images,
//! blindness, JPEG quality, shard size, image root) and be scene shards
//! 0/N, 1/N, ... N-1/N of one N, each part's scenes after the previous
//! part's. What does not hold is refused, naming the part and what.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use super::layouts::Format;
use super::run::{ContentHash, RUN_FILE, RunRecord};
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
    /// The output folder is one of the parts, or inside one.
    #[error("{}: {problem}; write the combined run to a folder outside every part", out.display())]
    Out {
        /// The output folder given.
        out: PathBuf,
        /// How it meets a part.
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
    /// The run's trainer layout could not be written.
    #[error(transparent)]
    Layout(#[from] super::trainer::ExportError),
    /// A trainer layout's image path does not lead to its file.
    #[error(
        "record {id}: the image path {written:?} of the run's layout does not resolve (it is {}, \
         no such file); is the run's dataroot {} on this machine?",
        physical.display(),
        dataroot.display()
    )]
    Unresolved {
        /// The record.
        id: String,
        /// The path as the layout writes it.
        written: String,
        /// Where it leads.
        physical: PathBuf,
        /// The dataroot the run read.
        dataroot: PathBuf,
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
    /// The format of the parts (`jsonl`, a trainer layout or a shard format).
    pub format: String,
    /// Image files (loose) or shards brought in.
    pub files: usize,
    /// Of those, how many were copied because a hard link was not possible.
    pub copied: usize,
    /// The combined summary (`summary.json`).
    pub summary: super::summary::Summary,
}

/// One part as read and checked.
struct Part {
    dir: PathBuf,
    run: RunRecord,
    format: Format,
    summary: super::summary::Summary,
    index: Option<ShardIndex>,
    /// The rendered images its records name, by their path (`images/NAME`).
    rendered: BTreeSet<String>,
    /// Its records' ids, in order.
    ids: Vec<String>,
    first_scene: Option<String>,
    last_scene: Option<String>,
}

/// Combine `parts` (the output folders of one run's scene shards, in shard
/// order) into the folder `out`, replaced as a whole as `generate` replaces
/// its output (`force` as there). `out` may not be a part, lie inside one,
/// or hold one.
pub fn combine(parts: &[PathBuf], out: &Path, force: bool) -> Result<CombineSummary, CombineError> {
    if parts.is_empty() {
        return Err(CombineError::NoParts);
    }
    refuse_out_in_parts(out, parts)?;
    let read: Vec<Part> = parts
        .iter()
        .map(|p| read_part(p))
        .collect::<Result<_, _>>()?;
    check_parts(&read)?;
    // The dataroots the parts read are inputs too: `--force` must never delete one.
    let dataroots: Vec<PathBuf> = read
        .iter()
        .map(|p| PathBuf::from(&p.run.dataroot))
        .collect();
    let mut held: Vec<&Path> = parts.iter().map(PathBuf::as_path).collect();
    held.extend(dataroots.iter().map(PathBuf::as_path));
    crate::output::refuse_holding_inputs(out, &held)?;
    for d in &dataroots {
        crate::output::refuse_inside(out, d)?;
    }
    let folder = OutputFolder::begin(out, FolderKind::Generated, force)?;
    let staging = folder.path().to_path_buf();
    let format = read[0].format;

    let qa_path = staging.join("qa.jsonl");
    let mut qa = crate::output::AtomicFile::create(&qa_path)?;
    let mut hash = ContentHash::default();
    for part in &read {
        // Copied in pieces, hashed again on the way (a part changed since it
        // was checked is refused).
        use std::io::Read;
        let path = part.dir.join("qa.jsonl");
        let read_err = |source| CombineError::Read {
            path: path.clone(),
            source,
        };
        let mut file = std::fs::File::open(&path).map_err(read_err)?;
        let (mut own, mut buf) = (ContentHash::default(), vec![0u8; 1 << 20]);
        loop {
            let n = file.read(&mut buf).map_err(read_err)?;
            if n == 0 {
                break;
            }
            own.update(&buf[..n]);
            hash.update(&buf[..n]);
            qa.write(&buf[..n])?;
        }
        if own.hex() != part.run.qa_hash {
            return Err(part_problem(
                part,
                "qa.jsonl changed while it was combined".to_string(),
            ));
        }
    }
    qa.commit()?;
    let records: usize = read.iter().map(|p| p.run.records).sum();

    let mut summary = super::summary::Summary::default();
    for part in &read {
        summary.add(&part.summary);
    }
    let (mut files, mut copied) = (0, 0);
    if format.is_shards() {
        let mut shards = Vec::new();
        if format == Format::Parquet {
            let dir = staging.join(super::shards::PARQUET_DIR);
            std::fs::create_dir(&dir).map_err(|source| write_err(&dir, source))?;
        }
        for part in &read {
            let index = part
                .index
                .as_ref()
                .expect("checked: a shard part has an index");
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
            let reg = super::layouts::sharegpt::REGISTRATION_FILE;
            let from = read[0].dir.join(reg);
            if from.is_file() {
                link_or_copy(&from, &staging.join(reg))?;
            }
        }
    } else {
        let images = staging.join("images");
        for part in &read {
            for path in &part.rendered {
                let to = staging.join(path);
                if to.exists() {
                    // The blank image of a blind run: the same bytes in every part
                    // (the same JPEG quality), which is checked, not assumed.
                    let read = |p: &Path| {
                        std::fs::read(p).map_err(|source| CombineError::Read {
                            path: p.to_path_buf(),
                            source,
                        })
                    };
                    if read(&part.dir.join(path))? != read(&to)? {
                        return Err(part_problem(
                            part,
                            format!("{path} differs from the one an earlier part holds"),
                        ));
                    }
                    continue;
                }
                if !images.is_dir() {
                    std::fs::create_dir(&images).map_err(|source| write_err(&images, source))?;
                }
                copied += usize::from(link_or_copy(&part.dir.join(path), &to)?);
                files += 1;
            }
        }
        if let Some((name, lines)) = format.trainer().map(|l| l.records_file()) {
            write_layout(
                &read[0], format, out, &staging, &qa_path, name, lines, records,
            )?;
        }
    }
    let run = RunRecord {
        // The saqa that made the records (every part's, checked).
        saqa_version: read[0].run.saqa_version.clone(),
        scene_shard: crate::source::Shard::ALL.to_string(),
        settings: read[0].run.settings.clone(),
        dataroot: read[0].run.dataroot.clone(),
        records,
        qa_bytes: hash.len(),
        qa_hash: hash.hex(),
    };
    write_json(&staging.join(RUN_FILE), &run)?;
    write_json(&staging.join("summary.json"), &summary)?;
    folder.commit()?;
    Ok(CombineSummary {
        parts: read.len(),
        records,
        format: format.name().to_string(),
        files,
        copied,
        summary,
    })
}

/// The trainer layout of the combined records, as the unsharded run writes
/// it: image paths rooted as the run's were, originals under its dataroot.
#[allow(clippy::too_many_arguments)]
fn write_layout(
    first: &Part,
    format: Format,
    out: &Path,
    staging: &Path,
    qa: &Path,
    name: &str,
    lines: bool,
    records: usize,
) -> Result<(), CombineError> {
    use super::trainer::{ExportError, ImageRoot, PathMap, TrainerFile};
    let dataroot = PathBuf::from(&first.run.dataroot);
    let image_root: Option<ImageRoot> = match first.run.settings.get("image_root") {
        Some(serde_json::Value::String(s)) if s == "out" => Some(ImageRoot::Out),
        Some(serde_json::Value::String(s)) => {
            Some(s.parse().map_err(|e: String| part_problem(first, e))?)
        }
        _ => None,
    };
    let allow_unresolved = first.run.settings.get("allow_unresolved") == Some(&true.into());
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| ExportError::Io { path, source }
    };
    let paths = PathMap::new(out, out, &dataroot, image_root.as_ref()).map_err(io(out))?;
    let mut file = TrainerFile::create(&staging.join(name), lines)?;
    let mut sizes = super::trainer::ImageSizes::default();
    let needs_sizes = format.trainer().is_some_and(|l| l.needs_sizes());
    for record in super::stats::qa_records(qa).map_err(ExportError::from)? {
        let (_, r) = record.map_err(ExportError::from)?;
        let mut record_sizes = Vec::with_capacity(r.images.len());
        if needs_sizes {
            for img in &r.images {
                let file = if img.rendered {
                    staging.join(&img.path)
                } else {
                    dataroot.join(&img.path)
                };
                record_sizes.push(sizes.of(file, &r.id)?);
            }
        }
        let Some((v, written)) = super::trainer::item(format, &r, &paths, &record_sizes) else {
            continue;
        };
        if !allow_unresolved {
            for (img, written) in r.images.iter().zip(written) {
                let physical = paths.physical(format, &written, img.rendered, &img.path, staging);
                if !physical.is_file() {
                    let shown = physical
                        .strip_prefix(staging)
                        .map_or(physical.clone(), |rest| out.join(rest));
                    return Err(CombineError::Unresolved {
                        id: r.id.clone(),
                        written,
                        physical: shown,
                        dataroot: dataroot.clone(),
                    });
                }
            }
        }
        let bytes = serde_json::to_vec(&v).map_err(|e| write_err(&staging.join(name), e.into()))?;
        file.write(&bytes)?;
    }
    file.commit()?;
    if let Some((reg, value)) =
        super::trainer::registration(format, out, &paths, records).map_err(io(out))?
    {
        write_json(&staging.join(reg), &value)?;
    }
    Ok(())
}

/// An output folder that is a part or inside one: rerunning that part
/// would delete the combined run.
fn refuse_out_in_parts(out: &Path, parts: &[PathBuf]) -> Result<(), CombineError> {
    let Some(o) = crate::output::resolved(out) else {
        return Ok(());
    };
    for part in parts {
        let Some(p) = crate::output::resolved(part) else {
            continue;
        };
        if o == p {
            return Err(CombineError::Out {
                out: out.to_path_buf(),
                problem: format!("is the part {}", part.display()),
            });
        }
        if o.starts_with(&p) {
            return Err(CombineError::Out {
                out: out.to_path_buf(),
                problem: format!(
                    "is inside the part {} (rerunning that part would delete it)",
                    part.display()
                ),
            });
        }
    }
    Ok(())
}

fn part_problem(part: &Part, problem: String) -> CombineError {
    CombineError::Part {
        part: part.dir.clone(),
        problem,
    }
}

/// A regular file of the part, not a symbolic link (a link could lead anywhere).
fn own_file(dir: &Path, name: &str) -> Result<std::fs::Metadata, String> {
    let path = dir.join(name);
    match std::fs::symlink_metadata(&path) {
        Ok(m) if m.file_type().is_symlink() => Err(format!(
            "{name} is a symbolic link; a part's files are its own (combine links or copies them)"
        )),
        Ok(m) if m.is_file() => Ok(m),
        Ok(_) => Err(format!("{name} is not a regular file")),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(format!("{name} is missing")),
        Err(e) => Err(format!("{name}: {e}")),
    }
}

fn read_part(dir: &Path) -> Result<Part, CombineError> {
    let problem = |problem: String| CombineError::Part {
        part: dir.to_path_buf(),
        problem,
    };
    match std::fs::metadata(dir) {
        Ok(m) if m.is_dir() => {}
        Ok(_) => {
            return Err(problem(
                "is a file, not a folder (give the output folders of the run's parts)".to_string(),
            ));
        }
        Err(_) => {
            return Err(problem(
                "no such folder (give the output folders of the run's parts)".to_string(),
            ));
        }
    }
    if !dir.join(FolderKind::Generated.marker()).is_file() {
        return Err(problem(format!(
            "not a saqa generate output (no {} marker)",
            FolderKind::Generated.marker()
        )));
    }
    let json = |name: &str| -> Result<serde_json::Value, CombineError> {
        own_file(dir, name).map_err(&problem)?;
        let path = dir.join(name);
        let bytes = std::fs::read(&path).map_err(|source| CombineError::Read {
            path: path.clone(),
            source,
        })?;
        serde_json::from_slice(&bytes).map_err(|e| problem(format!("{name}: not JSON ({e})")))
    };
    if own_file(dir, RUN_FILE).is_err_and(|e| e.ends_with("is missing")) {
        return Err(problem(format!(
            "{RUN_FILE} is missing: the part was not written by this saqa's generate (make it \
             again with `saqa generate --shard K/N`)"
        )));
    }
    let run: RunRecord = serde_json::from_value(json(RUN_FILE)?)
        .map_err(|e| problem(format!("{RUN_FILE}: not a run record ({e})")))?;
    let format = run
        .settings
        .get("format")
        .and_then(|v| v.as_str())
        .and_then(Format::from_name)
        .ok_or_else(|| problem(format!("{RUN_FILE}: names no format saqa writes")))?;
    let summary: super::summary::Summary = serde_json::from_value(json("summary.json")?)
        .map_err(|e| problem(format!("summary.json: not a generate summary ({e})")))?;

    // qa.jsonl, read once: its size and hash against the run record's, then
    // every line the record `generate` writes for it, byte for byte (a final
    // newline, no blank line, the canonical JSON). The hash is judged first,
    // so the first bad line is reported only for a file the run record
    // describes.
    own_file(dir, "qa.jsonl").map_err(&problem)?;
    let qa_path = dir.join("qa.jsonl");
    let (mut first_scene, mut last_scene) = (None, None);
    let mut rendered = BTreeSet::new();
    let mut ids = Vec::new();
    let mut made: std::collections::BTreeMap<crate::tasks::TaskId, usize> = Default::default();
    let mut members: Vec<(String, Option<Vec<u8>>)> = Vec::new();
    let dataroot = PathBuf::from(&run.dataroot);
    let mut take = |n: usize, line: &[u8]| -> Result<(), CombineError> {
        let bad = |what: String| problem(format!("qa.jsonl:{n}: {what}"));
        let Some(text) = line.strip_suffix(b"\n") else {
            return Err(bad(
                "the last line has no newline (the file was cut short)".into()
            ));
        };
        let r: super::record::QaRecord =
            serde_json::from_slice(text).map_err(|e| bad(format!("not a QA record ({e})")))?;
        let canonical = serde_json::to_vec(&r).map_err(|e| bad(e.to_string()))?;
        if canonical != text {
            return Err(bad(
                "not the line generate writes for its record (edited, re-encoded, or a \
                 blank line or a CR LF ending)"
                    .into(),
            ));
        }
        for img in &r.images {
            img.file(dir, &dataroot)
                .map_err(|p| bad(format!("record {}: image {:?} {p}", r.id, img.path)))?;
            if img.rendered {
                rendered.insert(img.path.clone());
            } else if !img.prompts.is_empty() && format.is_shards() {
                return Err(bad(format!(
                    "record {}: {} has prompts to draw on an image that was not rendered",
                    r.id,
                    img.camera.name()
                )));
            }
        }
        if format.is_shards() {
            let (json, images) = super::shards::member_names(&r);
            let mut bytes = serde_json::to_vec(&super::shards::member_record(&r))
                .map_err(|e| bad(e.to_string()))?;
            bytes.push(b'\n');
            members.push((json, Some(bytes)));
            members.extend(images.into_iter().map(|n| (n, None)));
        }
        *made.entry(r.task).or_default() += 1;
        if first_scene.is_none() {
            first_scene = Some(r.scene.clone());
        }
        last_scene = Some(r.scene);
        ids.push(r.id);
        Ok(())
    };
    let mut hash = ContentHash::default();
    let mut first_bad = None;
    {
        use std::io::BufRead;
        let read_err = |source| CombineError::Read {
            path: qa_path.clone(),
            source,
        };
        let file = std::fs::File::open(&qa_path).map_err(read_err)?;
        let mut reader = std::io::BufReader::new(file);
        let (mut line, mut n) = (Vec::new(), 0);
        loop {
            line.clear();
            if reader.read_until(b'\n', &mut line).map_err(read_err)? == 0 {
                break;
            }
            n += 1;
            hash.update(&line);
            if first_bad.is_none() {
                first_bad = take(n, &line).err();
            }
        }
    }
    if hash.len() != run.qa_bytes || hash.hex() != run.qa_hash {
        return Err(problem(format!(
            "qa.jsonl is {} bytes with hash {}, but {RUN_FILE} says {} bytes with hash {}: the \
             file was cut short or changed after generate wrote it",
            hash.len(),
            hash.hex(),
            run.qa_bytes,
            run.qa_hash
        )));
    }
    if let Some(e) = first_bad {
        return Err(e);
    }
    let records = ids.len();
    if records != run.records || records != summary.records {
        return Err(problem(format!(
            "qa.jsonl holds {records} records, but {RUN_FILE} says {} and summary.json {}",
            run.records, summary.records
        )));
    }
    for (t, counts) in &summary.per_task {
        let have = made.get(t).copied().unwrap_or(0);
        if counts.made != have {
            return Err(problem(format!(
                "summary.json says {} made {}, but qa.jsonl holds {have} of its records",
                t.code(),
                counts.made
            )));
        }
        // Every draw of the task on every sample is made or skipped, once.
        if let Some(draws) = draws_of(&run, *t) {
            let skipped: usize = counts.skipped.values().sum();
            if counts.made + skipped != summary.samples * draws {
                return Err(problem(format!(
                    "summary.json says {} made {} and skipped {skipped}, but its {} samples \
                     with {draws} draws each are {} draws",
                    t.code(),
                    counts.made,
                    summary.samples,
                    summary.samples * draws
                )));
            }
        }
    }
    if let Some(t) = made.keys().find(|t| !summary.per_task.contains_key(t)) {
        return Err(problem(format!(
            "qa.jsonl holds {} records, a task summary.json does not count",
            t.code()
        )));
    }
    if summary.images_rendered != rendered.len() {
        return Err(problem(format!(
            "summary.json counts {} rendered images, but the records name {}",
            summary.images_rendered,
            rendered.len()
        )));
    }
    if let Some(want) = scenes_of_shard(&run) {
        let have = summary.scenes + summary.scenes_not_in_tables;
        if have != want {
            return Err(problem(format!(
                "summary.json counts {have} scenes, but scene shard {} of the split's {} scenes \
                 has {want}",
                run.scene_shard,
                run.settings
                    .get("split_scenes")
                    .map_or("?".to_string(), ToString::to_string)
            )));
        }
    }
    if format.is_shards() && run.settings.get("images") == Some(&false.into()) {
        return Err(problem(
            "a shard part made without rendered images: its shards would hold the prompted \
             cameras without their prompts"
                .to_string(),
        ));
    }
    if !format.is_shards() && !rendered.is_empty() {
        own_folder(dir, "images").map_err(&problem)?;
        for path in &rendered {
            let name = path
                .strip_prefix("images/")
                .filter(|n| !n.is_empty() && !n.contains(['/', '\\']) && *n != "." && *n != "..");
            let Some(name) = name else {
                return Err(problem(format!(
                    "qa.jsonl names the rendered image {path:?}, not a file in images/"
                )));
            };
            let meta =
                own_file(&dir.join("images"), name).map_err(|e| problem(format!("images/{e}")))?;
            whole_jpeg(&dir.join(path), meta.len()).map_err(|e| problem(format!("{path}: {e}")))?;
        }
    }

    let has_index = std::fs::symlink_metadata(dir.join(INDEX_FILE)).is_ok();
    let index = match (format.is_shards(), has_index) {
        (true, true) => {
            let index = serde_json::from_value::<ShardIndex>(json(INDEX_FILE)?)
                .map_err(|e| problem(format!("{INDEX_FILE}: not a shard index ({e})")))?;
            check_index(dir, format, &run, &index, &members).map_err(&problem)?;
            Some(index)
        }
        (true, false) => {
            return Err(problem(format!(
                "{INDEX_FILE} is missing, but {RUN_FILE} says format {}",
                format.name()
            )));
        }
        (false, true) => {
            return Err(problem(format!(
                "holds a {INDEX_FILE}, but {RUN_FILE} says format {}, which has no shards",
                format.name()
            )));
        }
        (false, false) => None,
    };
    Ok(Part {
        dir: dir.to_path_buf(),
        run,
        format,
        summary,
        index,
        rendered,
        ids,
        first_scene,
        last_scene,
    })
}

/// The draws of task `t` on each sample, as the run record's settings give them.
fn draws_of(run: &RunRecord, t: crate::tasks::TaskId) -> Option<usize> {
    let own = run.settings.get("per_task")?.get(t.code());
    let n = match own {
        Some(v) => v.as_u64()?,
        None => run.settings.get("per_sample")?.as_u64()?,
    };
    usize::try_from(n).ok()
}

/// How many of the split's scenes the run record's scene shard holds (as
/// `generate --shard K/N` cuts them), when the record says.
fn scenes_of_shard(run: &RunRecord) -> Option<usize> {
    let n = run.settings.get("split_scenes")?.as_u64()? as usize;
    let shard: crate::source::Shard = run.scene_shard.parse().ok()?;
    let (k, parts) = (shard.index, shard.count);
    Some((k + 1) * n / parts - k * n / parts)
}

/// A folder of the part, not a symbolic link (which could lead anywhere).
fn own_folder(dir: &Path, name: &str) -> Result<(), String> {
    match std::fs::symlink_metadata(dir.join(name)) {
        Ok(m) if m.file_type().is_symlink() => Err(format!(
            "{name}/ is a symbolic link; a part's files are its own (combine links or copies them)"
        )),
        Ok(m) if m.is_dir() => Ok(()),
        Ok(_) => Err(format!("{name} is not a folder")),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(format!("{name}/ is missing")),
        Err(e) => Err(format!("{name}/: {e}")),
    }
}

/// A rendered image is a whole JPEG: not empty, its start-of-image and
/// end-of-image markers at its two ends (read there, not decoded).
fn whole_jpeg(path: &Path, len: u64) -> Result<(), String> {
    if len < 4 {
        return Err(format!("{len} bytes: not a JPEG"));
    }
    let ends = file_ends::<2>(path)?;
    if ends != Some(([0xFF, 0xD8], [0xFF, 0xD9])) {
        return Err(
            "not a whole JPEG (no start- and end-of-image markers at its ends)".to_string(),
        );
    }
    Ok(())
}

/// A shard part's index against its files: the names `generate` gives, in
/// order; each a regular file of the listed size; a tar's samples counted
/// by walking it, a Parquet file's magic at both ends; the samples adding
/// up to the records.
fn check_index(
    dir: &Path,
    format: Format,
    run: &RunRecord,
    index: &ShardIndex,
    members: &[(String, Option<Vec<u8>>)],
) -> Result<(), String> {
    if index.format != format.name() {
        return Err(format!(
            "{INDEX_FILE} says format {:?}, but {RUN_FILE} says {}",
            index.format,
            format.name()
        ));
    }
    if index.scene_shard.as_deref() != Some(run.scene_shard.as_str()) {
        return Err(format!(
            "{INDEX_FILE} names {}, but {RUN_FILE} says scene shard {}",
            index
                .scene_shard
                .as_ref()
                .map_or("no scene shard".to_string(), |s| format!("scene shard {s}")),
            run.scene_shard
        ));
    }
    if format == Format::Parquet {
        own_folder(dir, super::shards::PARQUET_DIR)?;
    }
    // The members the records give, in order, shard after shard.
    let mut expected = members.iter();
    for (n, entry) in index.shards.iter().enumerate() {
        if entry.samples == 0 {
            return Err(format!(
                "{INDEX_FILE} lists shard {n} with no sample: generate writes no empty shard"
            ));
        }
        let want = super::shards::shard_file(format, n);
        if entry.file != want {
            return Err(format!(
                "{INDEX_FILE} lists shard {n} as {:?}; generate names it {want:?} (an index \
                 naming other files is not one generate wrote)",
                entry.file
            ));
        }
        let meta = own_file(dir, &entry.file)?;
        if meta.len() != entry.bytes {
            return Err(format!(
                "{} is {} bytes, but {INDEX_FILE} lists {} (cut short or changed?)",
                entry.file,
                meta.len(),
                entry.bytes
            ));
        }
        let path = dir.join(&entry.file);
        match format {
            Format::Webdataset => {
                let found = super::shards::read_tar_members(&path)
                    .map_err(|e| format!("{}: {e}", entry.file))?;
                let samples = found.iter().filter(|m| m.name.ends_with(".json")).count();
                if samples != entry.samples {
                    return Err(format!(
                        "{} holds {samples} samples, but {INDEX_FILE} lists {}",
                        entry.file, entry.samples
                    ));
                }
                for member in &found {
                    let name = &member.name;
                    match expected.next() {
                        Some((want, json)) if want == name => {
                            // A sample's record, compared byte for byte (it
                            // is small; the images are not read: both sides
                            // are `None` for them).
                            if member.json != *json {
                                return Err(format!(
                                    "{}: member {name} is not the record qa.jsonl holds for it \
                                     (a shard of another run or an edited one)",
                                    entry.file
                                ));
                            }
                        }
                        Some((want, _)) => {
                            return Err(format!(
                                "{}: member {name:?} where qa.jsonl's records give {want:?} (the \
                                 shards do not hold qa.jsonl's records in its order)",
                                entry.file
                            ));
                        }
                        None => {
                            return Err(format!(
                                "{}: member {name:?} past the members of qa.jsonl's records",
                                entry.file
                            ));
                        }
                    }
                }
            }
            _ => parquet_magic(&path).map_err(|e| format!("{}: {e}", entry.file))?,
        }
    }
    if format == Format::Webdataset
        && let Some((want, _)) = expected.next()
    {
        return Err(format!(
            "the shards end before the member {want:?} of qa.jsonl's records"
        ));
    }
    let samples: usize = index.shards.iter().map(|s| s.samples).sum();
    if samples != index.samples || samples != run.records {
        return Err(format!(
            "the shards hold {samples} samples, but {INDEX_FILE} says {} and qa.jsonl holds {} \
             records",
            index.samples, run.records
        ));
    }
    Ok(())
}

/// A file's first and last `N` bytes.
type Ends<const N: usize> = ([u8; N], [u8; N]);

/// The first and the last `N` bytes of a file (`None` when it is shorter
/// than `N`).
fn file_ends<const N: usize>(path: &Path) -> Result<Option<Ends<N>>, String> {
    use std::io::{Read, Seek, SeekFrom};
    let mut f = std::fs::File::open(path).map_err(|e| e.to_string())?;
    if f.metadata().map_err(|e| e.to_string())?.len() < N as u64 {
        return Ok(None);
    }
    let (mut head, mut tail) = ([0u8; N], [0u8; N]);
    f.read_exact(&mut head).map_err(|e| e.to_string())?;
    f.seek(SeekFrom::End(-(N as i64)))
        .map_err(|e| e.to_string())?;
    f.read_exact(&mut tail).map_err(|e| e.to_string())?;
    Ok(Some((head, tail)))
}

/// A Parquet file begins and ends with `PAR1`.
fn parquet_magic(path: &Path) -> Result<(), String> {
    match file_ends::<4>(path)? {
        Some((head, tail)) if &head == b"PAR1" && &tail == b"PAR1" => Ok(()),
        _ => Err("not a whole Parquet file (no PAR1 at its start and end: truncated?)".to_string()),
    }
}

/// The parts are of one run: the same settings, scene shards 0/N .. N-1/N
/// in order, their scenes ascending.
fn check_parts(parts: &[Part]) -> Result<(), CombineError> {
    let first = &parts[0];
    for p in &parts[1..] {
        if p.format != first.format {
            return Err(part_problem(
                p,
                format!(
                    "format {}, but the first part's is {}: parts of one run share its format",
                    p.format.name(),
                    first.format.name()
                ),
            ));
        }
        if let Some((name, mine, theirs)) =
            super::run::first_difference(&first.run.settings, &p.run.settings)
        {
            let with = |v: &serde_json::Value, run: &RunRecord| {
                if v.is_null() && !run.settings.contains_key(&name) {
                    format!("no {name} setting")
                } else {
                    format!("{name} {v}")
                }
            };
            return Err(part_problem(
                p,
                format!(
                    "made with {}, but the first part ({}) with {}: parts of one run share every \
                     setting",
                    with(&theirs, &p.run),
                    first.dir.display(),
                    with(&mine, &first.run)
                ),
            ));
        }
        if p.run.saqa_version != first.run.saqa_version {
            return Err(part_problem(
                p,
                format!(
                    "made by saqa {}, but the first part by saqa {}: parts of one run are made \
                     by one saqa",
                    p.run.saqa_version, first.run.saqa_version
                ),
            ));
        }
        let same_folder = |a: &str, b: &str| {
            a == b
                || crate::output::resolved(Path::new(a))
                    .is_some_and(|x| crate::output::resolved(Path::new(b)).is_some_and(|y| x == y))
        };
        if first.format.trainer().is_some() && !same_folder(&p.run.dataroot, &first.run.dataroot) {
            return Err(part_problem(
                p,
                format!(
                    "read the dataroot {}, but the first part {}: the layout's image paths lead \
                     into one dataroot",
                    p.run.dataroot, first.run.dataroot
                ),
            ));
        }
    }
    if let Ok(shard) = first.run.scene_shard.parse::<crate::source::Shard>()
        && shard.count != parts.len()
    {
        return Err(part_problem(
            first,
            format!(
                "{} parts were given, but they are scene shards of a run of {} ({} is {}): give \
                 all {} parts of the run, each once, in shard order",
                parts.len(),
                shard.count,
                first.dir.display(),
                first.run.scene_shard,
                shard.count
            ),
        ));
    }
    for (k, p) in parts.iter().enumerate() {
        let want = crate::source::Shard {
            index: k,
            count: parts.len(),
        }
        .to_string();
        if p.run.scene_shard != want {
            return Err(part_problem(
                p,
                format!(
                    "part {} of those given is scene shard {}, expected {want} (give all N parts \
                     of the run, in shard order)",
                    k + 1,
                    p.run.scene_shard
                ),
            ));
        }
    }
    let mut last: Option<(&Part, &String)> = None;
    for p in parts {
        if let (Some((prev, prev_last)), Some(first)) = (last, &p.first_scene)
            && first <= prev_last
        {
            return Err(part_problem(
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
    let mut seen: std::collections::HashMap<&str, &Path> = Default::default();
    for p in parts {
        for id in &p.ids {
            if let Some(other) = seen.insert(id, &p.dir) {
                let where_ = if other == p.dir.as_path() {
                    "twice in its qa.jsonl".to_string()
                } else {
                    format!("also in {}", other.display())
                };
                return Err(part_problem(
                    p,
                    format!("record {id} is {where_}: a record is in one part, once"),
                ));
            }
        }
    }

    Ok(())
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

fn write_err(path: &Path, source: std::io::Error) -> CombineError {
    CombineError::Write(crate::output::OutputError {
        path: path.to_path_buf(),
        source,
    })
}

fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<(), CombineError> {
    Ok(crate::output::write_json(path, value)?)
}
