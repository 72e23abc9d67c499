//! Trainer files: the same records as `qa.jsonl`, in one of the trainer
//! layouts (see [`Format::trainer`]), written beside it or exported from
//! it. Image paths:
//!
//! - `llava` keeps `qa.jsonl`'s paths as they are (rendered images relative
//!   to OUT, original ones relative to the dataroot), as it always has,
//!   unless `--image-root` is given: then its paths follow it as below, so
//!   that LLaVA's one `--image_folder` finds every image (`--image-root
//!   absolute` with `--image_folder /`, or `--image-root DIR` with DIR).
//! - `sharegpt`, `internvl` and `qwen` need one root for all images, so each
//!   path is written relative to the image root: OUT by default (a rendered
//!   image is `images/<id>_<CAM>.jpg`, an original one the path from OUT to
//!   the dataroot's file, e.g. `../nuscenes/samples/CAM_FRONT/x.jpg`), another
//!   folder with `--image-root DIR`, or absolute with `--image-root absolute`.
//!   Relative paths are computed lexically from the absolute forms of OUT,
//!   the dataroot and DIR (symbolic links are not followed), so they stay
//!   valid as long as those folders keep their places relative to each other.

use std::path::{Path, PathBuf};

use crate::files::lexical_absolute;
use crate::output::{AtomicFile, OutputError};

use serde_json::Value;

use super::layouts::Format;
use super::record::QaRecord;

/// Where the image paths of the trainer layouts are rooted (`--image-root`).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum ImageRoot {
    /// Relative to the output folder (the trainers' dataset folder).
    #[default]
    Out,
    /// Absolute paths.
    Absolute,
    /// Relative to this folder.
    Dir(PathBuf),
}

impl std::str::FromStr for ImageRoot {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "" => Err("an empty image root: give a folder, or `absolute`".into()),
            "absolute" => Ok(ImageRoot::Absolute),
            dir => Ok(ImageRoot::Dir(PathBuf::from(dir))),
        }
    }
}

/// `path` relative to `base` (both absolute and lexically normal).
fn relative_to(path: &Path, base: &Path) -> PathBuf {
    let (p, b): (Vec<_>, Vec<_>) = (path.components().collect(), base.components().collect());
    let common = p.iter().zip(&b).take_while(|(x, y)| x == y).count();
    let mut out = PathBuf::new();
    for _ in common..b.len() {
        out.push("..");
    }
    for c in &p[common..] {
        out.push(c);
    }
    out
}

/// How record image paths become trainer image paths.
#[derive(Debug, Clone)]
pub struct PathMap {
    /// Where rendered paths (`rendered: true`) are relative to: the folder of `qa.jsonl`.
    pub rendered_base: PathBuf,
    /// Where original paths are relative to: the dataroot.
    pub dataroot: PathBuf,
    /// The root the written paths are relative to; `None` for absolute paths.
    pub root: Option<PathBuf>,
    /// No image root was given: a layout that keeps the records' own paths
    /// (`llava`) writes them.
    pub keep_record_paths: bool,
    /// The final output folder the layout is written for, absolute.
    pub out: PathBuf,
}

impl PathMap {
    /// Paths for trainer files written into `out` (the final folder, not a
    /// staging one), for records whose rendered images are relative to
    /// `rendered_base` (the folder of their `qa.jsonl`) and whose originals
    /// are under `dataroot`. `image_root` `None` is [`ImageRoot::Out`] for
    /// every layout but `llava`, which then keeps the records' own paths.
    pub fn new(
        out: &Path,
        rendered_base: &Path,
        dataroot: &Path,
        image_root: Option<&ImageRoot>,
    ) -> std::io::Result<PathMap> {
        Ok(PathMap {
            rendered_base: lexical_absolute(rendered_base)?,
            dataroot: lexical_absolute(dataroot)?,
            root: match image_root.unwrap_or(&ImageRoot::Out) {
                ImageRoot::Out => Some(lexical_absolute(out)?),
                ImageRoot::Absolute => None,
                ImageRoot::Dir(d) => Some(lexical_absolute(d)?),
            },
            keep_record_paths: image_root.is_none(),
            out: lexical_absolute(out)?,
        })
    }

    /// The trainer path of one of a record's images.
    pub fn image(&self, rendered: bool, path: &str) -> String {
        let base = if rendered {
            &self.rendered_base
        } else {
            &self.dataroot
        };
        let abs = base.join(path);
        let written = match &self.root {
            Some(root) => relative_to(&abs, root),
            None => abs,
        };
        // Trainers run on POSIX paths; a Windows separator would be a name character there.
        written.to_string_lossy().replace('\\', "/")
    }

    /// The file an image of a record is: `path` under the folder of
    /// `qa.jsonl` (rendered) or the dataroot.
    pub fn source(&self, rendered: bool, path: &str) -> PathBuf {
        if rendered {
            self.rendered_base.join(path)
        } else {
            self.dataroot.join(path)
        }
    }

    /// Whether `format` writes the records' own image paths: a layout that
    /// keeps them ([`TrainerLayout::keeps_record_paths`](super::layouts::TrainerLayout::keeps_record_paths)) when no image root was given.
    fn keeps_record_paths(&self, format: Format) -> bool {
        self.keep_record_paths && format.trainer().is_some_and(|l| l.keeps_record_paths())
    }

    /// The image paths a layout writes for `r`, in its images' order.
    pub fn written(&self, format: Format, r: &QaRecord) -> Vec<String> {
        r.images
            .iter()
            .map(|i| {
                if self.keeps_record_paths(format) {
                    i.path.clone()
                } else {
                    self.image(i.rendered, &i.path)
                }
            })
            .collect()
    }

    /// Where the file system takes the path `written` that `format` writes
    /// for an image (`rendered`, `path` as the record gives them) from the
    /// trainer's root (`llava` keeping the records' own paths: from their own
    /// roots), for a layout being written into `staging`, the folder that
    /// replaces the final one on commit. A path into the final folder is
    /// looked up in `staging` instead: as written when it starts there (its
    /// `..` then walk the real folders beside it, symbolic links included,
    /// as they will from the final folder), else after resolving `..`
    /// lexically.
    pub fn physical(
        &self,
        format: Format,
        written: &str,
        rendered: bool,
        path: &str,
        staging: &Path,
    ) -> PathBuf {
        let target = if self.keeps_record_paths(format) {
            self.source(rendered, path)
        } else {
            match &self.root {
                None => PathBuf::from(written),
                Some(root) => root.join(written),
            }
        };
        if let Ok(rest) = target.strip_prefix(&self.out) {
            return staging.join(rest);
        }
        if let Ok(abs) = lexical_absolute(&target)
            && let Ok(rest) = abs.strip_prefix(&self.out)
        {
            return staging.join(rest);
        }
        target
    }

    /// The image root itself, absolute (what a meta file's `root` names).
    pub fn root_absolute(&self) -> PathBuf {
        self.root.clone().unwrap_or_else(|| PathBuf::from("/"))
    }
}

/// A trainer layout's item of one record and the image paths it holds (as
/// `paths` writes them for `format`); `None` for a format without one.
/// `sizes` are the images' (width, height).
pub fn item(
    format: Format,
    r: &QaRecord,
    paths: &PathMap,
    sizes: &[(u32, u32)],
) -> Option<(Value, Vec<String>)> {
    let layout = format.trainer()?;
    let written = paths.written(format, r);
    Some((layout.item(r, &written, sizes), written))
}

/// The registration file `format` needs beside its records, as (file name,
/// contents): LLaMA-Factory's `dataset_info.json`, InternVL's meta JSON.
/// `out` is the final output folder, `records` the number of records.
pub fn registration(
    format: Format,
    out: &Path,
    paths: &PathMap,
    records: usize,
) -> std::io::Result<Option<(&'static str, Value)>> {
    match format.trainer() {
        Some(layout) => layout.registration(out, &paths.root_absolute(), records),
        None => Ok(None),
    }
}

/// A trainer layout's records file, written item by item: a JSON array
/// (one item a line) or JSON Lines, atomically (see [`AtomicFile`]).
pub(crate) struct TrainerFile {
    file: AtomicFile,
    lines: bool,
    first: bool,
}

impl TrainerFile {
    pub(crate) fn create(path: &Path, lines: bool) -> Result<TrainerFile, OutputError> {
        let mut file = AtomicFile::create(path)?;
        if !lines {
            file.write(b"[")?;
        }
        Ok(TrainerFile {
            file,
            lines,
            first: true,
        })
    }

    /// One item (its JSON, without a newline).
    pub(crate) fn write(&mut self, item: &[u8]) -> Result<(), OutputError> {
        if self.lines {
            self.file.write(item)?;
            self.file.write(b"\n")?;
        } else {
            self.file.write(if self.first { b"\n" } else { b",\n" })?;
            self.file.write(item)?;
        }
        self.first = false;
        Ok(())
    }

    pub(crate) fn commit(mut self) -> Result<(), OutputError> {
        if !self.lines {
            self.file.write(b"\n]\n")?;
        }
        self.file.commit()
    }
}

/// Why `export` failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// `qa.jsonl` could not be read or holds a bad record.
    #[error(transparent)]
    Records(#[from] super::stats::StatsError),
    /// An image path of a record leaves its root.
    #[error("{}:{line}: image {path:?} {problem}", file.display())]
    Path {
        /// The `qa.jsonl` read.
        file: PathBuf,
        /// 1-based line of the record.
        line: usize,
        /// The image path as the record gives it.
        path: String,
        /// What is wrong with it.
        problem: crate::files::PathProblem,
    },
    /// A record cannot be exported as it is (an empty or repeated id, a sample not in the tables).
    #[error("{}:{line}: {message}", file.display())]
    Record {
        /// The `qa.jsonl` read.
        file: PathBuf,
        /// 1-based line of the record.
        line: usize,
        /// What is wrong with it.
        message: String,
    },
    /// An image's size could not be read (InternVL needs it).
    #[error("{}: {message} (record {id})", path.display())]
    Image {
        /// The image file.
        path: PathBuf,
        /// The record's id.
        id: String,
        /// Why its size could not be read.
        message: String,
    },
    /// `--image-root DIR` is not a folder.
    #[error("--image-root {}: is not a folder (give an existing folder, or `absolute`)", path.display())]
    ImageRoot {
        /// The folder given.
        path: PathBuf,
    },
    /// Written image paths that do not lead to their image from the trainer's root.
    #[error(
        "{count} image paths do not resolve from the image root {} (first: {first}); \
         pass --allow-unresolved (allow_unresolved=True) to write them anyway",
        root.display()
    )]
    Unresolved {
        /// How many.
        count: usize,
        /// The root they are relative to (`/` for absolute paths).
        root: PathBuf,
        /// The first, with its record.
        first: String,
    },
    /// `jsonl` is not a trainer layout.
    #[error(
        "format jsonl is qa.jsonl itself: pick llava, sharegpt, internvl, qwen, webdataset or parquet"
    )]
    NotATrainerFormat,
    /// The settings cannot be used (a shard size too small, a format this build lacks).
    #[error("{0}")]
    Settings(String),
    /// The output folder.
    #[error(transparent)]
    Output(#[from] crate::output::FolderError),
    /// Writing a file into it.
    #[error(transparent)]
    Write(#[from] crate::output::OutputError),
    /// Writing the output.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
}

/// What `export` wrote.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct ExportSummary {
    /// Records converted.
    pub records: usize,
    /// The records file and the registration file (if any) in `out`.
    pub files: Vec<String>,
    /// Written image paths that do not resolve to their file (0 unless
    /// `allow_unresolved`).
    pub unresolved: usize,
    /// What the user should know of the result (a shard export that did not
    /// carry the run's summary and run record over, and why).
    pub notes: Vec<String>,
}

/// The layouts `export` writes: every format but `jsonl` (which is
/// `qa.jsonl` itself), in `--format` order.
pub const EXPORT_FORMATS: [&str; 6] = {
    let mut names = [""; 6];
    let (mut i, mut n) = (0, 0);
    while i < Format::ALL.len() {
        let f = Format::ALL[i];
        if !matches!(f, Format::Jsonl) {
            names[n] = f.name();
            n += 1;
        }
        i += 1;
    }
    names
};

/// `saqa export`: the records of `qa` (a `qa.jsonl`) in a trainer's layout,
/// written into the folder `out` (replaced as a whole, as `generate` does;
/// `force` as there). Rendered images stay where they are (relative to the
/// folder holding `qa`), originals under `dataroot`; the written paths
/// follow `image_root`, where [`ImageRoot::Out`] is `out` (see [`PathMap::new`]
/// for `None`). Image sizes (for InternVL) are read from the images' headers.
///
/// Records are converted one at a time (memory does not grow with the run).
/// `out` may not hold an input (the QA file, the dataroot, a rendered image)
/// nor lie inside the dataroot. Every written image path is checked to
/// resolve to its file from the trainer's root, through the file system as
/// the trainer will (symbolic links included); paths that do not are an
/// error naming the first, or, with `allow_unresolved`, counted in the
/// summary and written as they are. A shard format is refused: its records
/// and images are packed by [`export_shards`](super::shards::export_shards).
pub fn export(
    qa: &Path,
    dataroot: &Path,
    format: Format,
    out: &Path,
    image_root: Option<&ImageRoot>,
    force: bool,
    allow_unresolved: bool,
) -> Result<ExportSummary, ExportError> {
    if format.is_shards() {
        return Err(ExportError::Settings(format!(
            "format {}: a shard format, exported by shards::export_shards",
            format.name()
        )));
    }
    let Some(layout) = format.trainer() else {
        return Err(ExportError::NotATrainerFormat);
    };
    let (name, lines) = layout.records_file();
    let inputs = crate::output::RunInputs::check(out, qa, dataroot)?;
    if let Some(ImageRoot::Dir(d)) = image_root
        && !d.is_dir()
    {
        return Err(ExportError::ImageRoot { path: d.clone() });
    }
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| ExportError::Io { path, source }
    };
    let qa_dir = crate::files::folder_of(qa);
    let paths = PathMap::new(out, qa_dir, dataroot, image_root).map_err(io(out))?;
    let records = super::stats::qa_records(qa)?;
    let folder =
        crate::output::OutputFolder::begin(out, crate::output::FolderKind::Generated, force)?;
    let staging = folder.path().to_path_buf();
    let mut file = TrainerFile::create(&staging.join(name), lines)?;
    let mut image_sizes = ImageSizes::default();
    let mut n = 0;
    let mut unresolved = Unresolved::default();
    for record in records {
        let (line, r) = record?;
        n += 1;
        let mut sizes = Vec::with_capacity(r.images.len());
        for img in &r.images {
            export_image_file(qa, line, img, &inputs, dataroot)?;
            if layout.needs_sizes() {
                sizes.push(image_sizes.of(paths.source(img.rendered, &img.path), &r.id)?);
            }
        }
        let Some((v, written)) = item(format, &r, &paths, &sizes) else {
            continue;
        };
        for (img, written) in r.images.iter().zip(written) {
            let physical = paths.physical(format, &written, img.rendered, &img.path, &staging);
            if !physical.is_file() {
                unresolved.add(&r.id, &written, &physical);
            }
        }
        let bytes = serde_json::to_vec(&v).map_err(|e| ExportError::Io {
            path: out.join(name),
            source: e.into(),
        })?;
        file.write(&bytes)?;
    }
    if unresolved.count > 0 && !allow_unresolved {
        return Err(ExportError::Unresolved {
            count: unresolved.count,
            root: paths.root_absolute(),
            first: unresolved.first.unwrap_or_default(),
        });
    }
    file.commit()?;
    let mut files = vec![name.to_string()];
    if let Some((reg, value)) = registration(format, out, &paths, n).map_err(io(out))? {
        crate::output::write_json(&staging.join(reg), &value)?;
        files.push(reg.to_string());
    }
    folder.commit()?;
    Ok(ExportSummary {
        records: n,
        files,
        unresolved: unresolved.count,
        notes: Vec::new(),
    })
}

/// The file of an image of the record on line `line` of `qa`, checked for export: its path
/// stays inside its root (the folder of `qa` or `dataroot`), and the output folder does not
/// hold it (replacing the folder would delete it).
pub(super) fn export_image_file(
    qa: &Path,
    line: usize,
    img: &super::record::ImageRef,
    inputs: &crate::output::RunInputs,
    dataroot: &Path,
) -> Result<PathBuf, ExportError> {
    let file = img
        .file(crate::files::folder_of(qa), dataroot)
        .map_err(|problem| ExportError::Path {
            file: qa.to_path_buf(),
            line,
            path: img.path.clone(),
            problem,
        })?;
    if img.rendered {
        inputs.refuse_holding_rendered(&img.path)?;
    }
    Ok(file)
}

/// Written image paths that do not resolve to their file.
#[derive(Default)]
struct Unresolved {
    count: usize,
    first: Option<String>,
}

impl Unresolved {
    fn add(&mut self, id: &str, written: &str, physical: &Path) {
        self.count += 1;
        self.first.get_or_insert_with(|| {
            format!(
                "record {id}: {written:?} (is {}, no such file)",
                physical.display()
            )
        });
    }
}

/// Image sizes (InternVL's `width_list`, `height_list`) read from the files'
/// headers, each file once.
#[derive(Default)]
pub(crate) struct ImageSizes(std::collections::HashMap<PathBuf, (u32, u32)>);

impl ImageSizes {
    /// (width, height) of `file`, an image of the record `id`.
    pub(crate) fn of(&mut self, file: PathBuf, id: &str) -> Result<(u32, u32), ExportError> {
        if let Some(s) = self.0.get(&file) {
            return Ok(*s);
        }
        let s = image_size(&file).map_err(|message| ExportError::Image {
            path: file.clone(),
            id: id.to_string(),
            message,
        })?;
        self.0.insert(file, s);
        Ok(s)
    }
}

/// (width, height) from an image file's header.
fn image_size(path: &Path) -> Result<(u32, u32), String> {
    crate::files::regular_file(path).map_err(|p| p.to_string())?;
    image::ImageReader::open(path)
        .and_then(|r| r.with_guessed_format())
        .map_err(|e| e.to_string())?
        .into_dimensions()
        .map_err(|e| format!("unreadable image header ({e})"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_are_relative_to_the_image_root_lexically() {
        let map = PathMap {
            rendered_base: "/w/out".into(),
            dataroot: "/data/nuscenes".into(),
            root: Some("/w/out".into()),
            keep_record_paths: false,
            out: "/w/out".into(),
        };
        assert_eq!(map.image(true, "images/a.jpg"), "images/a.jpg");
        assert_eq!(
            map.image(false, "samples/CAM_FRONT/x.jpg"),
            "../../data/nuscenes/samples/CAM_FRONT/x.jpg"
        );
        let abs = PathMap { root: None, ..map };
        assert_eq!(abs.image(true, "images/a.jpg"), "/w/out/images/a.jpg");
        assert_eq!(
            "absolute".parse::<ImageRoot>().unwrap(),
            ImageRoot::Absolute
        );
        assert!("".parse::<ImageRoot>().is_err());
    }
}
