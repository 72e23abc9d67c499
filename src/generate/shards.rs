//! Streaming shards: the records and the images the model sees, packed into
//! a few large files instead of a folder of small ones.
//!
//! - `webdataset`: POSIX tar files `saqa-000000.tar`, `saqa-000001.tar`, ...
//!   Each sample (one record) is a run of members under one key (the
//!   record's id made tar-safe by [`sample_key`]): `KEY.json`, the record as
//!   `qa.jsonl` has it with each image path replaced by its member's name,
//!   then `KEY.<CAMERA>.jpg` for the six cameras in the record's order, the
//!   same bytes `generate` writes (rendered prompts) or reads (originals).
//!   Headers are fixed (mode 0644, owner 0, time 0), so the same run gives
//!   the same bytes.
//! - `parquet` (cargo feature `parquet`): files `data/saqa-000000.parquet`,
//!   ... with one row per record (columns in the book's Shards page).
//!
//! A shard is closed before a sample that would take it past the shard size
//! (a sample is never split), so every shard but a lone oversized sample's
//! stays within it. `saqa-index.json` lists the shards with their sample
//! counts and the run's summary, so a reader on many nodes knows the counts
//! without opening a shard.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::config::{DEFAULT_SHARD_BYTES, check_shard_bytes};
use super::layouts::Format;
use super::record::QaRecord;
use crate::output::{AtomicFile, OutputError};

/// The index written beside the shards.
pub const INDEX_FILE: &str = "saqa-index.json";

/// The folder of a `parquet` run's files, inside the output folder.
pub const PARQUET_DIR: &str = "data";

/// The `n`-th shard file of `format` (a shard format), relative to the output
/// folder: `saqa-000000.tar`, or `data/saqa-000000.parquet`.
pub fn shard_file(format: Format, n: usize) -> String {
    match format {
        Format::Parquet => format!("{PARQUET_DIR}/saqa-{n:06}.parquet"),
        _ => format!("saqa-{n:06}.tar"),
    }
}

#[cfg(feature = "parquet")]
mod parquet;

/// The shard size of a run or export of `format`: `given`, else
/// [`DEFAULT_SHARD_BYTES`]; a size given for a format that writes no shard
/// files is refused (it would be ignored without a word).
pub fn shard_size_for(format: Format, given: Option<u64>) -> Result<u64, String> {
    match given {
        Some(_) if !format.is_shards() => Err(format!(
            "shard size: format {} writes no shard files (webdataset and parquet do; the scene \
             shard of a multi-job run is --shard K/N, shard=(k, n))",
            format.name()
        )),
        Some(n) => Ok(n),
        None => Ok(DEFAULT_SHARD_BYTES),
    }
}

/// The rules of `export`'s options, as one message: `jsonl` is no layout to
/// export to, an image root is for a trainer layout's paths (a shard format
/// holds the images), and a shard size is for a shard format (see
/// [`shard_size_for`]). Returns the shard size.
pub fn check_export_options(
    format: Format,
    image_root_given: bool,
    shard_size: Option<u64>,
) -> Result<u64, String> {
    if format == Format::Jsonl {
        return Err(super::trainer::ExportError::NotATrainerFormat.to_string());
    }
    if format.is_shards() && image_root_given {
        return Err(format!(
            "image root: format {} holds the images in its shards, so there are no image paths \
             to root",
            format.name()
        ));
    }
    shard_size_for(format, shard_size)
}

/// A byte count as `--shard-size` takes it: digits, then optionally `K`,
/// `M`, `G` or `T` (powers of 1000; `B` may follow) or `KiB`, `MiB`, `GiB`,
/// `TiB` (powers of 1024), in either case: `1G`, `500MB`, `64KiB`, `1000000`.
pub fn parse_size(s: &str) -> Result<u64, String> {
    let t = s.trim();
    let digits = t.bytes().take_while(u8::is_ascii_digit).count();
    let bad = || format!("size {s:?}: expected a byte count such as 1G, 500M, 64KiB or 1000000");
    let n: u64 = t[..digits].parse().map_err(|_| bad())?;
    let unit = t[digits..].trim().to_ascii_lowercase();
    let scale: u64 = match unit.as_str() {
        "" | "b" => 1,
        "k" | "kb" => 1_000,
        "m" | "mb" => 1_000_000,
        "g" | "gb" => 1_000_000_000,
        "t" | "tb" => 1_000_000_000_000,
        "kib" => 1 << 10,
        "mib" => 1 << 20,
        "gib" => 1 << 30,
        "tib" => 1 << 40,
        _ => return Err(bad()),
    };
    n.checked_mul(scale)
        .ok_or_else(|| format!("size {s:?}: over the largest byte count ({})", u64::MAX))
}

/// A record and its six images' bytes, in the record's image order.
#[derive(Debug, Clone)]
pub struct ShardSample {
    /// The record as `qa.jsonl` has it.
    pub record: QaRecord,
    /// The bytes of each of `record.images`.
    pub images: Vec<Arc<[u8]>>,
}

/// One shard file of a run.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShardEntry {
    /// Its path, relative to the output folder.
    pub file: String,
    /// Samples (records) it holds.
    pub samples: usize,
    /// Its size in bytes.
    pub bytes: u64,
}

/// `saqa-index.json`: what a reader needs to plan without opening a shard.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardIndex {
    /// `webdataset` or `parquet`.
    pub format: String,
    /// Samples in all shards.
    pub samples: usize,
    /// The shards, in order: read in this order they give the records in `qa.jsonl`'s order.
    pub shards: Vec<ShardEntry>,
    /// The part of the split's scenes the run covered (`K/N` of `--shard`), when `generate` wrote it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scene_shard: Option<String>,
    /// The run's summary, when `generate` wrote it (as `summary.json`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub summary: Option<serde_json::Value>,
}

/// A record's id made into a tar-safe WebDataset key: ASCII letters, digits,
/// `-` and `_` are kept, every other byte becomes `%XX` (upper-case hex).
/// WebDataset splits a member name at its first `.` into key and field, so a
/// key holds no `.` (nor `/`); [`sample_id`] gives the id back.
pub fn sample_key(id: &str) -> String {
    let mut key = String::with_capacity(id.len());
    for b in id.bytes() {
        if b.is_ascii_alphanumeric() || b == b'-' || b == b'_' {
            key.push(b as char);
        } else {
            key.push_str(&format!("%{b:02X}"));
        }
    }
    key
}

/// The record id a [`sample_key`] was made from; `None` for a string that no id gives.
pub fn sample_id(key: &str) -> Option<String> {
    let bytes = key.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        let b = bytes[i];
        if b == b'%' {
            let hex = key.get(i + 1..i + 3)?;
            let v = u8::from_str_radix(hex, 16).ok()?;
            if hex.bytes().any(|c| c.is_ascii_lowercase())
                || v.is_ascii_alphanumeric()
                || v == b'-'
                || v == b'_'
            {
                return None;
            }
            out.push(v);
            i += 3;
        } else if b.is_ascii_alphanumeric() || b == b'-' || b == b'_' {
            out.push(b);
            i += 1;
        } else {
            return None;
        }
    }
    String::from_utf8(out).ok()
}

/// The member names of a sample: `KEY.json`, then `KEY.<CAMERA>.<ext>` per
/// image (`ext` from the image's path, `jpg` when it has none).
pub fn member_names(record: &QaRecord) -> (String, Vec<String>) {
    let key = sample_key(&record.id);
    let images = record
        .images
        .iter()
        .map(|img| {
            let ext = Path::new(&img.path)
                .extension()
                .and_then(|e| e.to_str())
                .filter(|e| !e.is_empty() && e.bytes().all(|b| b.is_ascii_alphanumeric()))
                .unwrap_or("jpg")
                .to_ascii_lowercase();
            format!("{key}.{}.{ext}", img.camera.name())
        })
        .collect();
    (format!("{key}.json"), images)
}

/// The record a sample's `KEY.json` holds: `qa.jsonl`'s, with each image
/// path replaced by its member's name.
pub fn member_record(record: &QaRecord) -> QaRecord {
    let (_, names) = member_names(record);
    let mut r = record.clone();
    for (img, name) in r.images.iter_mut().zip(names) {
        img.path = name;
    }
    r
}

/// Writes a run's shards into a folder (the staging folder of the output).
pub struct ShardWriter {
    dir: PathBuf,
    limit: u64,
    kind: Kind,
    done: Vec<ShardEntry>,
    samples: usize,
}

enum Kind {
    Tar(Option<TarShard>),
    #[cfg(feature = "parquet")]
    Parquet(Option<Box<parquet::ParquetShard>>),
}

impl ShardWriter {
    /// A writer of `format`'s shards into `dir`, each at most `limit` bytes
    /// (but for a lone sample larger than that); `None` when `format` is not
    /// a shard format.
    pub fn create(
        dir: &Path,
        format: Format,
        limit: u64,
    ) -> Result<Option<ShardWriter>, OutputError> {
        let kind = match format {
            Format::Webdataset => Kind::Tar(None),
            #[cfg(feature = "parquet")]
            Format::Parquet => {
                let data = dir.join(PARQUET_DIR);
                std::fs::create_dir(&data).map_err(|source| OutputError { path: data, source })?;
                Kind::Parquet(None)
            }
            _ => return Ok(None),
        };
        Ok(Some(ShardWriter {
            dir: dir.to_path_buf(),
            limit,
            kind,
            done: Vec::new(),
            samples: 0,
        }))
    }

    /// Append one sample, first closing the current shard if the sample would take it past the size.
    pub fn write(&mut self, sample: ShardSample) -> Result<(), OutputError> {
        let (dir, limit) = (&self.dir, self.limit);
        match &mut self.kind {
            Kind::Tar(current) => {
                let members = tar_members(&sample)?;
                let size: u64 = members.iter().map(|(n, b)| member_size(n, b.len())).sum();
                if let Some(shard) = current
                    && shard.samples > 0
                    && shard.bytes + size + TAR_END > limit
                {
                    self.done
                        .push(current.take().expect("a shard is open").close()?);
                }
                let shard = match current {
                    Some(s) => s,
                    None => current.insert(TarShard::create(dir, self.done.len())?),
                };
                for (name, bytes) in &members {
                    shard.append(name, bytes)?;
                }
                shard.samples += 1;
            }
            #[cfg(feature = "parquet")]
            Kind::Parquet(current) => {
                let size = parquet::sample_size(&sample);
                if let Some(shard) = current
                    && shard.samples() > 0
                    && shard.bytes_with(size) > limit
                {
                    self.done
                        .push(current.take().expect("a shard is open").close()?);
                }
                let shard = match current {
                    Some(s) => s,
                    None => current.insert(Box::new(parquet::ParquetShard::create(
                        dir,
                        self.done.len(),
                    )?)),
                };
                shard.append(sample)?;
            }
        }
        self.samples += 1;
        Ok(())
    }

    /// Close the last shard and write the index; `summary` and `scene_shard`
    /// are `generate`'s (none for `export`). Returns the index written.
    pub fn finish(
        mut self,
        summary: Option<serde_json::Value>,
        scene_shard: Option<String>,
    ) -> Result<ShardIndex, OutputError> {
        let format = match &mut self.kind {
            Kind::Tar(current) => {
                if let Some(s) = current.take() {
                    self.done.push(s.close()?);
                }
                Format::Webdataset
            }
            #[cfg(feature = "parquet")]
            Kind::Parquet(current) => {
                if let Some(s) = current.take() {
                    self.done.push(s.close()?);
                }
                parquet::write_registration(&self.dir)?;
                Format::Parquet
            }
        };
        let index = ShardIndex {
            format: format.name().to_string(),
            samples: self.samples,
            shards: self.done,
            scene_shard,
            summary,
        };
        crate::output::write_json(&self.dir.join(INDEX_FILE), &index)?;
        Ok(index)
    }
}

/// `saqa export` into a shard format: the records of `qa` (a `qa.jsonl`)
/// with their images (rendered ones relative to the folder holding `qa`,
/// originals under `dataroot`) packed into shards of at most `shard_bytes`
/// in the folder `out` (replaced as a whole, as `generate` does; `force` as
/// there), beside a copy of `qa.jsonl`. `out` may not hold an input. One
/// record is held at a time, with the originals of its sample.
///
/// The dataroot's tables (`version`, or the only version there) give each
/// camera's size: every image packed must be a whole image of that size, as
/// `generate` requires. Every record's id must be non-empty and unique (it
/// is the sample's key). When the run's `summary.json` and `saqa-run.json`
/// are beside `qa`, they are carried over (the run record with this format
/// and shard size), so the folder is what `generate` writes in this format
/// and can be combined.
pub fn export_shards(
    qa: &Path,
    dataroot: &Path,
    version: Option<&str>,
    format: Format,
    out: &Path,
    force: bool,
    shard_bytes: u64,
) -> Result<super::trainer::ExportSummary, super::trainer::ExportError> {
    use super::trainer::ExportError;
    if let Some(why) = format.unavailable() {
        return Err(ExportError::Settings(why));
    }
    if !format.is_shards() {
        return Err(ExportError::NotATrainerFormat);
    }
    check_shard_bytes(shard_bytes).map_err(ExportError::Settings)?;
    let inputs = crate::output::RunInputs::check(out, qa, dataroot)?;
    let version = match version {
        Some(v) => v.to_string(),
        None => crate::source::resolve_version(dataroot)
            .map_err(|e| ExportError::Settings(format!("{e} (pass the version)")))?,
    };
    let db = crate::nuscenes::NuScenes::load(dataroot, &version).map_err(|e| {
        ExportError::Settings(format!(
            "the dataroot's tables give the cameras' sizes: {e}"
        ))
    })?;
    let qa_dir = crate::files::folder_of(qa);
    let mut run = read_run_files(qa_dir)?;
    let records = super::stats::qa_records(qa)?;
    let folder =
        crate::output::OutputFolder::begin(out, crate::output::FolderKind::Generated, force)?;
    let staging = folder.path().to_path_buf();
    let Some(mut writer) = ShardWriter::create(&staging, format, shard_bytes)? else {
        return Err(ExportError::NotATrainerFormat);
    };
    let mut qa_copy = AtomicFile::create(&staging.join("qa.jsonl"))?;
    let mut qa_hash = super::run::ContentHash::default();
    let mut ids: std::collections::HashMap<String, usize> = Default::default();
    // The originals of the sample at hand: records of one sample share them.
    let mut sample = String::new();
    let mut originals: std::collections::HashMap<PathBuf, Arc<[u8]>> = Default::default();
    for record in records {
        let (line, record) = record?;
        let bad = |message: String| ExportError::Record {
            file: qa.to_path_buf(),
            line,
            message,
        };
        if record.id.is_empty() {
            return Err(bad(
                "the record's id is empty: a shard sample's key is its record's id".to_string(),
            ));
        }
        if let Some(first) = ids.insert(record.id.clone(), line) {
            return Err(bad(format!(
                "id {:?} repeats the record on line {first}: a shard sample's key is its \
                 record's id, so ids must be unique",
                record.id
            )));
        }
        if record.sample_token != sample {
            sample.clone_from(&record.sample_token);
            originals.clear();
        }
        let sample_index = db
            .sample
            .index_of_str(&record.sample_token)
            .ok_or_else(|| {
                bad(format!(
                    "sample {:?} is not in the tables of {} ({version}): is this the dataroot the \
                 run read?",
                    record.sample_token,
                    dataroot.display()
                ))
            })?;
        let mut images = Vec::with_capacity(record.images.len());
        for img in &record.images {
            let file = super::trainer::export_image_file(qa, line, img, &inputs, dataroot)?;
            let row = db
                .keyframe(sample_index, img.camera.name())
                .ok_or_else(|| {
                    bad(format!(
                        "sample {:?} has no {} keyframe in the tables",
                        record.sample_token,
                        img.camera.name()
                    ))
                })?;
            if !img.rendered && !img.prompts.is_empty() {
                return Err(bad(format!(
                    "{} has prompts to draw on an original image (a --no-images run): a shard \
                     holds the images the model sees, so export a run with rendered images",
                    img.camera.name()
                )));
            }
            if !img.rendered && img.path != row.filename {
                return Err(bad(format!(
                    "{} names the original {:?}, but the tables give {:?} for that camera of \
                     the sample",
                    img.camera.name(),
                    img.path,
                    row.filename
                )));
            }
            let read = |file: &Path| {
                let image_err = |e: crate::render::CameraImageError| ExportError::Image {
                    path: e.path,
                    id: record.id.clone(),
                    message: e.message,
                };
                let bytes = crate::render::read_regular_file(file).map_err(image_err)?;
                crate::render::check_camera_bytes(file, &bytes, row.width, row.height)
                    .map_err(image_err)?;
                Ok::<_, ExportError>(Arc::<[u8]>::from(bytes))
            };
            let bytes = if img.rendered {
                read(&file)?
            } else if let Some(b) = originals.get(&file) {
                b.clone()
            } else {
                let b = read(&file)?;
                originals.insert(file, b.clone());
                b
            };
            images.push(bytes);
        }
        let mut text = serde_json::to_vec(&record).map_err(|e| ExportError::Io {
            path: staging.join("qa.jsonl"),
            source: e.into(),
        })?;
        text.push(b'\n');
        qa_copy.write(&text)?;
        qa_hash.update(&text);
        writer.write(ShardSample { record, images })?;
    }
    qa_copy.commit()?;
    // The run's files describe the records only while they are the ones the
    // run wrote: the copy (generate's canonical lines) is then its qa.jsonl
    // byte for byte. Otherwise neither is carried over, and a note says so.
    let mut notes = Vec::new();
    if let Some((_, record)) = &run {
        if qa_hash.len() != record.qa_bytes || qa_hash.hex() != record.qa_hash {
            notes.push(format!(
                "{} is not the qa.jsonl its run wrote (its records are {} bytes with hash {}; \
                 {} says {} bytes with hash {}): its summary.json and run record are not \
                 carried over, so the folder cannot be combined",
                qa.display(),
                qa_hash.len(),
                qa_hash.hex(),
                super::run::RUN_FILE,
                record.qa_bytes,
                record.qa_hash
            ));
            run = None;
        }
    } else {
        notes.push(format!(
            "no summary.json and {} beside {}: none is written, so the folder cannot be combined",
            super::run::RUN_FILE,
            qa.display()
        ));
    }
    let summary = run
        .as_ref()
        .map(|(s, _)| serde_json::from_slice::<serde_json::Value>(s))
        .transpose()
        .map_err(|e| {
            ExportError::Settings(format!("{}: {e}", qa_dir.join("summary.json").display()))
        })?;
    let scene_shard = run.as_ref().map(|(_, r)| r.scene_shard.clone());
    let index = writer.finish(summary, scene_shard)?;
    let mut files: Vec<String> = index.shards.iter().map(|s| s.file.clone()).collect();
    files.extend([INDEX_FILE.to_string(), "qa.jsonl".to_string()]);
    if format == Format::Parquet {
        files.push(super::layouts::sharegpt::REGISTRATION_FILE.to_string());
    }
    if let Some((summary, mut record)) = run {
        crate::output::write_atomic(&staging.join("summary.json"), &summary)?;
        record
            .settings
            .insert("format".into(), format.name().into());
        record
            .settings
            .insert("shard_size".into(), shard_bytes.into());
        record
            .settings
            .insert("image_root".into(), serde_json::Value::Null);
        // Every image of the shards is final (prompts on an original are
        // refused above), as in a run that renders them.
        record.settings.insert("images".into(), true.into());
        record.dataroot = crate::files::lexical_absolute(dataroot)
            .map_err(|source| ExportError::Io {
                path: dataroot.to_path_buf(),
                source,
            })?
            .to_string_lossy()
            .into_owned();
        record.records = index.samples;
        record.qa_bytes = qa_hash.len();
        record.qa_hash = qa_hash.hex();
        crate::output::write_json(&staging.join(super::run::RUN_FILE), &record)?;
        files.extend(["summary.json".to_string(), super::run::RUN_FILE.to_string()]);
    }
    folder.commit()?;
    Ok(super::trainer::ExportSummary {
        records: index.samples,
        files,
        unresolved: 0,
        notes,
    })
}

/// The run's `summary.json` (its bytes) and `saqa-run.json` beside its
/// `qa.jsonl`, when both are there and the run record reads.
fn read_run_files(
    qa_dir: &Path,
) -> Result<Option<(Vec<u8>, super::run::RunRecord)>, super::trainer::ExportError> {
    let (summary, run) = (
        qa_dir.join("summary.json"),
        qa_dir.join(super::run::RUN_FILE),
    );
    if !(summary.is_file() && run.is_file()) {
        return Ok(None);
    }
    let read = |p: &Path| {
        std::fs::read(p).map_err(|source| super::trainer::ExportError::Io {
            path: p.to_path_buf(),
            source,
        })
    };
    let record = serde_json::from_slice(&read(&run)?).map_err(|e| {
        super::trainer::ExportError::Settings(format!("{}: not a run record ({e})", run.display()))
    })?;
    Ok(Some((read(&summary)?, record)))
}

/// A member of a tar file: its name, and a sample's record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TarMember {
    /// Its name, as a tar reader sees it (a pax `path` record applied).
    pub name: String,
    /// The bytes of a `.json` member (a sample's record, small); `None` for
    /// the others (the images are not read).
    pub json: Option<Vec<u8>>,
}

/// The members of a WebDataset tar that saqa wrote, in order, found by
/// walking its headers (a pax `path` record applied; the data skipped but
/// for the `.json` members'): every header's checksum must hold, its name be the name
/// field as written (no ustar prefix, nothing trimmed), every member fit in
/// the file, and the file end with the two zero blocks and nothing after.
pub fn read_tar_members(path: &Path) -> Result<Vec<TarMember>, String> {
    use std::io::{Read, Seek, SeekFrom};
    let mut f = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let len = f.metadata().map_err(|e| e.to_string())?.len();
    let (mut at, mut members, mut long_name) = (0u64, Vec::new(), None::<String>);
    let mut h = [0u8; 512];
    loop {
        if at + BLOCK > len {
            return Err(format!(
                "ends at byte {len} inside a header, without the tar's end (truncated?)"
            ));
        }
        f.seek(SeekFrom::Start(at)).map_err(|e| e.to_string())?;
        f.read_exact(&mut h).map_err(|e| e.to_string())?;
        if h.iter().all(|&b| b == 0) {
            if len != at + TAR_END {
                return Err(format!(
                    "the tar's end at byte {at} is not followed by one more zero block and the \
                     file's end ({len} bytes)"
                ));
            }
            let mut rest = [0u8; 512];
            f.read_exact(&mut rest).map_err(|e| e.to_string())?;
            if rest.iter().any(|&b| b != 0) {
                return Err(format!(
                    "the tar's last block at byte {} is not zero",
                    at + BLOCK
                ));
            }
            return Ok(members);
        }
        let mut blank = h;
        blank[148..156].copy_from_slice(b"        ");
        let sum: u32 = blank.iter().map(|&b| u32::from(b)).sum();
        let raw = |a: usize, b: usize| {
            let f = &h[a..b];
            let end = f.iter().position(|&c| c == 0).unwrap_or(f.len());
            String::from_utf8_lossy(&f[..end]).into_owned()
        };
        let number = |a: usize, b: usize| raw(a, b).trim().to_string();
        let bad = || format!("no tar header at byte {at} (truncated or not a tar saqa wrote)");
        if u32::from_str_radix(&number(148, 154), 8).ok() != Some(sum) {
            return Err(bad());
        }
        if h[345..500].iter().any(|&b| b != 0) {
            return Err(format!(
                "the header at byte {at} has a ustar name prefix: not a tar saqa wrote"
            ));
        }
        let size = u64::from_str_radix(&number(124, 136), 8).map_err(|_| bad())?;
        let data_at = at + BLOCK;
        if data_at + padded(size) > len {
            return Err(format!(
                "the member at byte {at} needs {size} bytes, past the file's end (truncated?)"
            ));
        }
        match h[156] {
            b'x' => {
                let mut data = vec![0u8; size as usize];
                f.read_exact(&mut data).map_err(|e| e.to_string())?;
                let text = String::from_utf8_lossy(&data);
                long_name = text
                    .split_once(" path=")
                    .map(|(_, v)| v.strip_suffix('\n').unwrap_or(v).to_string());
            }
            b'0' => {
                let name = long_name.take().unwrap_or_else(|| raw(0, 100));
                let json = if name.ends_with(".json") {
                    let mut data = vec![0u8; size as usize];
                    f.read_exact(&mut data).map_err(|e| e.to_string())?;
                    Some(data)
                } else {
                    None
                };
                members.push(TarMember { name, json });
            }
            t => {
                return Err(format!(
                    "member type {:?} at byte {at}: not a tar saqa wrote",
                    t as char
                ));
            }
        }
        at = data_at + padded(size);
    }
}

/// A tar's end: two zero blocks.
const TAR_END: u64 = 1024;
const BLOCK: u64 = 512;

/// A tar member: its name and bytes.
type Member = (String, Arc<[u8]>);

/// A sample's tar members, in order: `KEY.json`, then the images.
fn tar_members(sample: &ShardSample) -> Result<Vec<Member>, OutputError> {
    let (json_name, image_names) = member_names(&sample.record);
    let mut json = serde_json::to_vec(&member_record(&sample.record)).map_err(|e| OutputError {
        path: PathBuf::from(&json_name),
        source: e.into(),
    })?;
    json.push(b'\n');
    let mut members = vec![(json_name, Arc::from(json))];
    members.extend(image_names.into_iter().zip(sample.images.iter().cloned()));
    Ok(members)
}

/// Bytes a member takes in a tar: its header(s) and its data padded to a block.
fn member_size(name: &str, len: usize) -> u64 {
    let pax = if name.len() > 100 {
        BLOCK + padded(pax_record("path", name).len() as u64)
    } else {
        0
    };
    pax + BLOCK + padded(len as u64)
}

fn padded(n: u64) -> u64 {
    n.div_ceil(BLOCK) * BLOCK
}

/// One POSIX pax record, `"<len> <key>=<value>\n"`, `len` counting itself.
fn pax_record(key: &str, value: &str) -> Vec<u8> {
    let body = format!(" {key}={value}\n");
    let mut len = body.len() + 1;
    while len.to_string().len() + body.len() != len {
        len += 1;
    }
    format!("{len}{body}").into_bytes()
}

/// A ustar header block with fixed metadata.
fn ustar_header(name: &[u8], size: u64, typeflag: u8) -> [u8; 512] {
    let mut h = [0u8; 512];
    let n = name.len().min(100);
    h[..n].copy_from_slice(&name[..n]);
    let octal = |h: &mut [u8; 512], at: usize, width: usize, v: u64| {
        let s = format!("{v:0w$o}", w = width - 1);
        h[at..at + width - 1].copy_from_slice(s.as_bytes());
    };
    octal(&mut h, 100, 8, 0o644);
    octal(&mut h, 108, 8, 0);
    octal(&mut h, 116, 8, 0);
    octal(&mut h, 124, 12, size);
    octal(&mut h, 136, 12, 0);
    h[156] = typeflag;
    h[257..263].copy_from_slice(b"ustar\0");
    h[263..265].copy_from_slice(b"00");
    h[148..156].copy_from_slice(b"        ");
    let sum: u32 = h.iter().map(|&b| u32::from(b)).sum();
    let s = format!("{sum:06o}\0 ");
    h[148..156].copy_from_slice(s.as_bytes());
    h
}

/// The largest member the 11 octal digits of a ustar size hold.
const MAX_MEMBER: u64 = 0o77777777777;

struct TarShard {
    file: AtomicFile,
    name: String,
    bytes: u64,
    samples: usize,
}

impl TarShard {
    fn create(dir: &Path, n: usize) -> Result<TarShard, OutputError> {
        let name = shard_file(Format::Webdataset, n);
        Ok(TarShard {
            file: AtomicFile::create(&dir.join(&name))?,
            name,
            bytes: 0,
            samples: 0,
        })
    }

    fn append(&mut self, name: &str, data: &[u8]) -> Result<(), OutputError> {
        if data.len() as u64 > MAX_MEMBER {
            return Err(OutputError {
                path: self.file.path.clone(),
                source: std::io::Error::other(format!(
                    "member {name}: {} bytes, over the 8 GiB a tar member holds",
                    data.len()
                )),
            });
        }
        if name.len() > 100 {
            let record = pax_record("path", name);
            let pax_name = format!("PaxHeaders/{}", &name[name.len() - 80..]);
            self.block(&ustar_header(
                pax_name.as_bytes(),
                record.len() as u64,
                b'x',
            ))?;
            self.data(&record)?;
        }
        self.block(&ustar_header(name.as_bytes(), data.len() as u64, b'0'))?;
        self.data(data)
    }

    fn block(&mut self, b: &[u8; 512]) -> Result<(), OutputError> {
        self.file.write(b)?;
        self.bytes += BLOCK;
        Ok(())
    }

    fn data(&mut self, d: &[u8]) -> Result<(), OutputError> {
        self.file.write(d)?;
        let pad = padded(d.len() as u64) - d.len() as u64;
        self.file.write(&[0u8; 512][..pad as usize])?;
        self.bytes += padded(d.len() as u64);
        Ok(())
    }

    fn close(mut self) -> Result<ShardEntry, OutputError> {
        self.file.write(&[0u8; TAR_END as usize])?;
        self.bytes += TAR_END;
        self.file.commit()?;
        Ok(ShardEntry {
            file: self.name,
            samples: self.samples,
            bytes: self.bytes,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_tar_safe_and_give_the_id_back() {
        for id in ["SP-01-abc123-0", "SR-04-a.b/c d-12", "x%y", "ünï", ""] {
            let key = sample_key(id);
            assert!(
                key.bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b"-_%".contains(&b)),
                "{key}"
            );
            assert_eq!(sample_id(&key).as_deref(), Some(id));
        }
        assert_eq!(sample_key("SP-02-t.k-1"), "SP-02-t%2Ek-1");
        // Strings no id gives: a kept byte escaped, lower-case hex, a cut escape, a dot.
        for key in ["%41", "%2e", "%2", "a.b"] {
            assert_eq!(sample_id(key), None, "{key}");
        }
    }

    #[test]
    fn sizes_take_decimal_and_binary_units() {
        assert_eq!(parse_size("1G"), Ok(1_000_000_000));
        assert_eq!(parse_size("500MB"), Ok(500_000_000));
        assert_eq!(parse_size("64KiB"), Ok(65_536));
        assert_eq!(parse_size(" 7 "), Ok(7));
        assert_eq!(parse_size("2gib"), Ok(2 << 30));
        for bad in ["", "G", "1.5G", "1X", "-1", "99999999999T"] {
            assert!(parse_size(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn a_pax_record_counts_its_own_length() {
        for len in [1, 5, 90, 95, 96, 1000] {
            let value = "v".repeat(len);
            let r = pax_record("path", &value);
            let s = String::from_utf8(r.clone()).unwrap();
            let (n, _) = s.split_once(' ').unwrap();
            assert_eq!(n.parse::<usize>().unwrap(), r.len(), "{s}");
        }
    }

    #[test]
    fn a_ustar_header_has_its_checksum() {
        let h = ustar_header(b"KEY.json", 1234, b'0');
        let mut blank = h;
        blank[148..156].copy_from_slice(b"        ");
        let sum: u32 = blank.iter().map(|&b| u32::from(b)).sum();
        let field = std::str::from_utf8(&h[148..154]).unwrap();
        assert_eq!(u32::from_str_radix(field, 8).unwrap(), sum);
        assert_eq!(&h[124..135], b"00000002322");
    }
}
