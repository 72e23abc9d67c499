//! The on-disk cache of the three big tables' compact columns.
//!
//! Layout (little-endian, every piece padded to 8 bytes): a magic line; a
//! header (format number; the key: for each of the 13 table files its name,
//! byte length and modification time; the big tables' dangling-link
//! counts); every column's bytes; a directory of (offset, length, checksum)
//! per piece; a footer pointing at the directory. A cache whose key differs
//! from the tables on disk (a table was edited, replaced or touched), whose
//! format is older, or that fails a checksum or a bounds check is ignored
//! and rewritten: it can make loading fast, never wrong. Written atomically
//! (temp file + rename).
//!
//! Columns are read in parallel, each whole and then decoded, so a warm load
//! needs the tables plus one column's bytes at a time per thread.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use super::compact::{AnnotationTable, EgoPoseTable, NONE, SampleDataTable, StrColumn, Tokens};
use super::tables::{DanglingLinks, TABLE_NAMES};

const MAGIC: &[u8; 16] = b"saqa-tables\n\0\0\0\0";
/// Bump when the layout or the meaning of a column changes.
const FORMAT: u32 = 1;
/// The writer's buffer.
const WRITE_BUFFER: usize = 1 << 20;

/// Why a cache was not used.
#[derive(Debug, thiserror::Error)]
pub enum CacheMiss {
    #[error("no cache yet")]
    Absent,
    #[error("the tables changed since it was written ({0})")]
    Stale(String),
    #[error("unreadable: {0}")]
    Corrupt(String),
}

impl From<std::io::Error> for CacheMiss {
    fn from(e: std::io::Error) -> Self {
        if e.kind() == std::io::ErrorKind::NotFound {
            CacheMiss::Absent
        } else {
            CacheMiss::Corrupt(e.to_string())
        }
    }
}

/// The identity of the table files a cache was made from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Key {
    files: Vec<(String, u64, i128)>,
}

impl Key {
    /// Length and modification time of every table file.
    pub(crate) fn of(dir: &Path) -> std::io::Result<Key> {
        let mut files = Vec::new();
        for t in TABLE_NAMES {
            let meta = std::fs::metadata(dir.join(format!("{t}.json")))?;
            let modified = meta
                .modified()?
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_nanos() as i128)
                .unwrap_or_else(|e| -(e.duration().as_nanos() as i128));
            files.push((t.to_string(), meta.len(), modified));
        }
        Ok(Key { files })
    }
    pub(crate) fn total_bytes(&self) -> u64 {
        self.files.iter().map(|f| f.1).sum()
    }
}

/// What the cache holds besides the key.
pub(crate) struct Cached {
    pub(crate) sample_data: SampleDataTable,
    pub(crate) ego_pose: EgoPoseTable,
    pub(crate) sample_annotation: AnnotationTable,
    /// Dangling-link counts.
    pub(crate) dangling: DanglingLinks,
}

/// A little-endian value of a column.
trait Le: Copy + Send {
    const SIZE: usize;
    fn put(&self, out: &mut Vec<u8>);
    fn take(b: &[u8]) -> Self;
}

macro_rules! le_num {
    ($($t:ty),*) => {$(
        impl Le for $t {
            const SIZE: usize = std::mem::size_of::<$t>();
            fn put(&self, out: &mut Vec<u8>) { out.extend_from_slice(&self.to_le_bytes()); }
            fn take(b: &[u8]) -> Self {
                let mut a = [0u8; std::mem::size_of::<$t>()];
                a.copy_from_slice(&b[..Self::SIZE]);
                <$t>::from_le_bytes(a)
            }
        }
    )*};
}
le_num!(u32, u64, i64, f64);

impl Le for bool {
    const SIZE: usize = 1;
    fn put(&self, out: &mut Vec<u8>) {
        out.push(u8::from(*self));
    }
    fn take(b: &[u8]) -> Self {
        b[0] != 0
    }
}

impl<const K: usize> Le for [f64; K] {
    const SIZE: usize = 8 * K;
    fn put(&self, out: &mut Vec<u8>) {
        for v in self {
            v.put(out);
        }
    }
    fn take(b: &[u8]) -> Self {
        std::array::from_fn(|i| f64::take(&b[8 * i..]))
    }
}

/// A checksum of a byte string: four independent lanes over 32-byte blocks
/// (so it runs at memory speed), folded at the end.
fn checksum(bytes: &[u8]) -> u64 {
    const K: u64 = 0x2545_f491_4f6c_dd1d;
    let mut lanes = [
        0x9e37_79b9_7f4a_7c15u64,
        0xc2b2_ae3d_27d4_eb4f,
        0x1656_67b1_9e37_79f9,
        0x85eb_ca77_c2b2_ae63,
    ];
    let mut blocks = bytes.chunks_exact(32);
    for block in &mut blocks {
        for (lane, word) in lanes.iter_mut().zip(block.chunks_exact(8)) {
            *lane = (*lane ^ u64::take(word)).wrapping_mul(K).rotate_left(29);
        }
    }
    let mut tail = [0u8; 32];
    let rest = blocks.remainder();
    tail[..rest.len()].copy_from_slice(rest);
    for (lane, word) in lanes.iter_mut().zip(tail.chunks_exact(8)) {
        *lane = (*lane ^ u64::take(word)).wrapping_mul(K).rotate_left(29);
    }
    lanes.iter().fold(bytes.len() as u64, |h, l| {
        (h ^ l).wrapping_mul(K).rotate_left(31)
    })
}

/// Where a column sits in the file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Extent {
    offset: u64,
    bytes: u64,
    sum: u64,
}

/// The writer: columns in order, then their directory, then a footer.
struct Writer {
    out: std::io::BufWriter<std::fs::File>,
    at: u64,
    extents: Vec<Extent>,
}

impl Writer {
    fn raw(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.out.write_all(bytes)?;
        self.at += bytes.len() as u64;
        let pad = (8 - bytes.len() % 8) % 8;
        self.out.write_all(&[0u8; 8][..pad])?;
        self.at += pad as u64;
        Ok(())
    }
    fn blob(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.extents.push(Extent {
            offset: self.at,
            bytes: bytes.len() as u64,
            sum: checksum(bytes),
        });
        self.raw(bytes)
    }
    fn column<T: Le>(&mut self, values: &[T]) -> std::io::Result<()> {
        let mut bytes = Vec::with_capacity(values.len() * T::SIZE);
        for v in values {
            v.put(&mut bytes);
        }
        self.blob(&bytes)
    }
    fn strings(&mut self, c: &StrColumn) -> std::io::Result<()> {
        self.blob(c.text.as_bytes())?;
        self.column(&c.ends)
    }
}

fn header(key: &Key, dangling: &DanglingLinks) -> Vec<u8> {
    let mut h = Vec::new();
    FORMAT.put(&mut h);
    (key.files.len() as u32).put(&mut h);
    for (name, len, modified) in &key.files {
        (name.len() as u64).put(&mut h);
        h.extend_from_slice(name.as_bytes());
        len.put(&mut h);
        (*modified as u64).put(&mut h);
        ((*modified >> 64) as u64).put(&mut h);
    }
    let counts = dangling.counts();
    (counts.len() as u64).put(&mut h);
    for d in counts {
        d.put(&mut h);
    }
    h
}

/// Write the cache for `key` at `path` (temp file + rename).
pub(crate) fn write(
    path: &Path,
    key: &Key,
    sample_data: &SampleDataTable,
    ego_pose: &EgoPoseTable,
    sample_annotation: &AnnotationTable,
    dangling: &DanglingLinks,
) -> std::io::Result<()> {
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent)?;
    }
    let tmp = path.with_extension(format!("partial-{}", std::process::id()));
    let result = (|| {
        let file = std::fs::File::create(&tmp)?;
        let mut w = Writer {
            out: std::io::BufWriter::with_capacity(WRITE_BUFFER, file),
            at: 0,
            extents: Vec::new(),
        };
        w.raw(MAGIC)?;
        let h = header(key, dangling);
        w.blob(&h)?;
        sample_data.write_columns(&mut w)?;
        ego_pose.write_columns(&mut w)?;
        sample_annotation.write_columns(&mut w)?;
        // Directory, then the footer: directory offset, column count, its checksum.
        let mut dir = Vec::new();
        for e in &w.extents {
            e.offset.put(&mut dir);
            e.bytes.put(&mut dir);
            e.sum.put(&mut dir);
        }
        let dir_at = w.at;
        w.raw(&dir)?;
        let mut footer = Vec::new();
        dir_at.put(&mut footer);
        (w.extents.len() as u64).put(&mut footer);
        checksum(&dir).put(&mut footer);
        footer.extend_from_slice(MAGIC);
        w.raw(&footer)?;
        let file = w.out.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        drop(file);
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

fn corrupt(what: impl Into<String>) -> CacheMiss {
    CacheMiss::Corrupt(what.into())
}

/// Read `extent` of the file at `path` and check its checksum.
fn read_extent(path: &Path, e: Extent) -> Result<Vec<u8>, CacheMiss> {
    let bytes = read_bytes(path, e.offset, e.bytes as usize)?;
    if checksum(&bytes) != e.sum {
        return Err(corrupt("checksum mismatch"));
    }
    Ok(bytes)
}

fn values<T: Le>(bytes: &[u8]) -> Result<Vec<T>, CacheMiss> {
    if !bytes.len().is_multiple_of(T::SIZE) {
        return Err(corrupt("column length"));
    }
    Ok(bytes.chunks_exact(T::SIZE).map(T::take).collect())
}

/// A column as read.
enum Col {
    Text(String),
    U32(Vec<u32>),
    U64(Vec<u64>),
    I64(Vec<i64>),
    Bool(Vec<bool>),
    F7(Vec<[f64; 7]>),
    F10(Vec<[f64; 10]>),
}

#[derive(Clone, Copy)]
enum Kind {
    /// A string column: its text, then its end offsets (two pieces).
    Strings,
    Text,
    U32,
    U64,
    I64,
    Bool,
    F7,
    F10,
}

/// The cache's column layout, declared once: for each big table, its
/// columns after its tokens in file order, with their kinds; a column marked
/// `[flat]` does not hold one value per record. The declaration drives the
/// writer, the reader, the list of column kinds the reader expects, and the
/// check that every per-record column has one value per record.
macro_rules! cached_tables {
    ($($ty:ident $file:literal { $($field:ident: $kind:ident $([$flat:ident])?),* $(,)? })*) => {
        $(impl CachedTable for $ty {
            const KINDS: &'static [Kind] = &[Kind::Strings, $(cached_tables!(@kind $kind)),*];
            fn write_columns(&self, w: &mut Writer) -> std::io::Result<()> {
                w.strings(&self.tokens.column)?;
                $(cached_tables!(@write w, self.$field, $kind);)*
                Ok(())
            }
            fn read_columns(c: &mut Columns, dir: &Path) -> Result<Self, CacheMiss> {
                Ok($ty {
                    path: dir.join($file),
                    tokens: Tokens::new(c.strings()?),
                    $($field: cached_tables!(@read c, $kind),)*
                })
            }
            fn rows_agree(&self) -> bool {
                let n = self.tokens.column.len();
                true $(&& cached_tables!(@rows self.$field, n $(, $flat)?))*
            }
        })*
        /// The pieces after the header, in file order (a string column is two).
        fn pieces() -> Vec<Kind> {
            [$(<$ty as CachedTable>::KINDS),*]
                .concat()
                .into_iter()
                .flat_map(|k| match k {
                    Kind::Strings => vec![Kind::Text, Kind::U64],
                    k => vec![k],
                })
                .collect()
        }
    };
    (@kind strings) => { Kind::Strings };
    (@kind u32) => { Kind::U32 };
    (@kind u64) => { Kind::U64 };
    (@kind i64) => { Kind::I64 };
    (@kind bool) => { Kind::Bool };
    (@kind f7) => { Kind::F7 };
    (@kind f10) => { Kind::F10 };
    (@write $w:ident, $v:expr, strings) => { $w.strings(&$v)? };
    (@write $w:ident, $v:expr, $other:ident) => { $w.column(&$v)? };
    (@read $c:ident, $kind:ident) => { $c.$kind()? };
    (@rows $v:expr, $n:ident) => { $v.len() == $n };
    (@rows $v:expr, $n:ident, flat) => { true };
}

/// A big table as the cache stores it (see [`cached_tables!`]).
trait CachedTable: Sized {
    /// Its columns' kinds, tokens first.
    const KINDS: &'static [Kind];
    /// Write its columns in order.
    fn write_columns(&self, w: &mut Writer) -> std::io::Result<()>;
    /// Read its columns in order.
    fn read_columns(c: &mut Columns, dir: &Path) -> Result<Self, CacheMiss>;
    /// Every per-record column has one value per record.
    fn rows_agree(&self) -> bool;
}

cached_tables! {
    SampleDataTable "sample_data.json" {
        sample: u32,
        ego_pose: u32,
        calibrated_sensor: u32,
        timestamp: i64,
        is_key_frame: bool,
        width: u32,
        height: u32,
        prev: u32,
        next: u32,
        fileformat: strings,
        filename: strings,
    }
    EgoPoseTable "ego_pose.json" {
        timestamp: i64,
        pose: f7,
    }
    AnnotationTable "sample_annotation.json" {
        sample: u32,
        instance: u32,
        visibility: u32,
        attributes: u32 [flat],
        attribute_ends: u64,
        geometry: f10,
        prev: u32,
        next: u32,
        num_lidar_pts: i64,
        num_radar_pts: i64,
    }
}

fn decode(kind: Kind, bytes: Vec<u8>) -> Result<Col, CacheMiss> {
    Ok(match kind {
        Kind::Text => {
            Col::Text(String::from_utf8(bytes).map_err(|_| corrupt("text is not UTF-8"))?)
        }
        Kind::U32 => Col::U32(values(&bytes)?),
        Kind::U64 => Col::U64(values(&bytes)?),
        Kind::I64 => Col::I64(values(&bytes)?),
        Kind::Bool => Col::Bool(values(&bytes)?),
        Kind::F7 => Col::F7(values(&bytes)?),
        Kind::F10 => Col::F10(values(&bytes)?),
        // Split into its two pieces by `pieces()`.
        Kind::Strings => return Err(corrupt("column kind")),
    })
}

/// Takes the decoded columns in order.
struct Columns(std::vec::IntoIter<Col>);

impl Columns {
    fn next(&mut self) -> Result<Col, CacheMiss> {
        self.0.next().ok_or_else(|| corrupt("too few columns"))
    }
    fn text(&mut self) -> Result<String, CacheMiss> {
        match self.next()? {
            Col::Text(t) => Ok(t),
            _ => Err(corrupt("column kind")),
        }
    }
    fn strings(&mut self) -> Result<StrColumn, CacheMiss> {
        let text = self.text()?;
        let ends = self.u64()?;
        let c = StrColumn { text, ends };
        if c.is_consistent() {
            Ok(c)
        } else {
            Err(corrupt("string offsets"))
        }
    }
    fn u32(&mut self) -> Result<Vec<u32>, CacheMiss> {
        match self.next()? {
            Col::U32(v) => Ok(v),
            _ => Err(corrupt("column kind")),
        }
    }
    fn u64(&mut self) -> Result<Vec<u64>, CacheMiss> {
        match self.next()? {
            Col::U64(v) => Ok(v),
            _ => Err(corrupt("column kind")),
        }
    }
    fn i64(&mut self) -> Result<Vec<i64>, CacheMiss> {
        match self.next()? {
            Col::I64(v) => Ok(v),
            _ => Err(corrupt("column kind")),
        }
    }
    fn bool(&mut self) -> Result<Vec<bool>, CacheMiss> {
        match self.next()? {
            Col::Bool(v) => Ok(v),
            _ => Err(corrupt("column kind")),
        }
    }
    fn f7(&mut self) -> Result<Vec<[f64; 7]>, CacheMiss> {
        match self.next()? {
            Col::F7(v) => Ok(v),
            _ => Err(corrupt("column kind")),
        }
    }
    fn f10(&mut self) -> Result<Vec<[f64; 10]>, CacheMiss> {
        match self.next()? {
            Col::F10(v) => Ok(v),
            _ => Err(corrupt("column kind")),
        }
    }
}

/// Read the cache at `path` if it was made from tables with `key`.
pub(crate) fn read(path: &Path, key: &Key, dir: &Path) -> Result<Cached, CacheMiss> {
    use rayon::prelude::*;
    let total = std::fs::metadata(path)?.len();
    let footer_len = 24 + MAGIC.len() as u64;
    if total < MAGIC.len() as u64 + footer_len || !total.is_multiple_of(8) {
        return Err(corrupt("too short"));
    }
    let head = read_bytes(path, 0, MAGIC.len())?;
    let footer = read_bytes(path, total - footer_len, footer_len as usize)?;
    if head != MAGIC || &footer[24..] != MAGIC {
        return Err(corrupt("not a saqa table cache"));
    }
    let (dir_at, n, dir_sum) = (
        u64::take(&footer[..8]),
        u64::take(&footer[8..16]),
        u64::take(&footer[16..24]),
    );
    let pieces = pieces();
    if n != 1 + pieces.len() as u64 || dir_at.checked_add(24 * n) != Some(total - footer_len) {
        return Err(corrupt("directory"));
    }
    let directory = read_extent(
        path,
        Extent {
            offset: dir_at,
            bytes: 24 * n,
            sum: dir_sum,
        },
    )?;
    let extents: Vec<Extent> = directory
        .chunks_exact(24)
        .map(|e| Extent {
            offset: u64::take(&e[..8]),
            bytes: u64::take(&e[8..16]),
            sum: u64::take(&e[16..24]),
        })
        .collect();
    if extents
        .iter()
        .any(|e| e.offset.checked_add(e.bytes).is_none_or(|end| end > dir_at))
    {
        return Err(corrupt("a column lies outside the file"));
    }

    // The header: format, key, link counts.
    let h = read_extent(path, extents[0])?;
    let mut at = 0usize;
    let mut take = |size: usize| -> Result<&[u8], CacheMiss> {
        let b = h.get(at..at + size).ok_or_else(|| corrupt("header"))?;
        at += size;
        Ok(b)
    };
    let format = u32::take(take(4)?);
    if format != FORMAT {
        return Err(CacheMiss::Stale(format!(
            "cache format {format}, this saqa writes {FORMAT}"
        )));
    }
    let files = u32::take(take(4)?) as usize;
    let mut cached_files = Vec::new();
    for _ in 0..files.min(64) {
        let len = u64::take(take(8)?) as usize;
        let name = String::from_utf8_lossy(take(len.min(256))?).into_owned();
        let size = u64::take(take(8)?);
        let lo = u64::take(take(8)?) as u128;
        let hi = u64::take(take(8)?) as u128;
        cached_files.push((name, size, ((hi << 64) | lo) as i128));
    }
    let cached_key = Key {
        files: cached_files,
    };
    if &cached_key != key {
        let changed = key
            .files
            .iter()
            .find(|f| !cached_key.files.contains(f))
            .map(|f| format!("{}.json", f.0))
            .unwrap_or_else(|| "table list".into());
        return Err(CacheMiss::Stale(changed));
    }
    let links = u64::take(take(8)?) as usize;
    let mut dangling = Vec::new();
    for _ in 0..links.min(64) {
        dangling.push(u64::take(take(8)?));
    }
    let Ok(counts) = <[u64; 6]>::try_from(dangling) else {
        return Err(corrupt("link counts"));
    };
    let dangling = DanglingLinks::from_counts(counts);

    // The columns, in parallel.
    let cols = extents[1..]
        .par_iter()
        .zip(&pieces)
        .map(|(e, kind)| decode(*kind, read_extent(path, *e)?))
        .collect::<Result<Vec<Col>, CacheMiss>>()?;
    let mut c = Columns(cols.into_iter());
    let sample_data = SampleDataTable::read_columns(&mut c, dir)?;
    let ego_pose = EgoPoseTable::read_columns(&mut c, dir)?;
    let sample_annotation = AnnotationTable::read_columns(&mut c, dir)?;
    Ok(Cached {
        sample_data,
        ego_pose,
        sample_annotation,
        dangling,
    })
}

/// `len` bytes of the file at `offset`.
fn read_bytes(path: &Path, offset: u64, len: usize) -> Result<Vec<u8>, CacheMiss> {
    use std::io::Seek;
    let mut f = std::fs::File::open(path)?;
    f.seek(std::io::SeekFrom::Start(offset))?;
    let mut bytes = vec![0u8; len];
    f.read_exact(&mut bytes)?;
    Ok(bytes)
}

/// Column lengths agree and every position points inside its table.
pub(crate) fn check_bounds(
    c: &Cached,
    samples: usize,
    calibrated_sensors: usize,
    instances: usize,
    visibilities: usize,
    attributes: usize,
) -> Result<(), CacheMiss> {
    let within = |col: &[u32], n: usize, optional: bool| {
        col.iter()
            .all(|&v| (v as usize) < n || (optional && v == NONE))
    };
    let sd = &c.sample_data;
    let n = sd.tokens.column.len();
    let ok_sd = sd.rows_agree()
        && within(&sd.sample, samples, false)
        && within(&sd.ego_pose, c.ego_pose.tokens.column.len(), false)
        && within(&sd.calibrated_sensor, calibrated_sensors, false)
        && within(&sd.prev, n, true)
        && within(&sd.next, n, true);
    let ok_ep = c.ego_pose.rows_agree();
    let a = &c.sample_annotation;
    let n = a.tokens.column.len();
    let mut prev_end = 0u64;
    let ok_a = a.rows_agree()
        && within(&a.sample, samples, false)
        && within(&a.instance, instances, false)
        && within(&a.visibility, visibilities, true)
        && within(&a.attributes, attributes, false)
        && within(&a.prev, n, true)
        && within(&a.next, n, true)
        && a.attribute_ends.iter().all(|&e| {
            let ok = e >= prev_end && e as usize <= a.attributes.len();
            prev_end = e;
            ok
        });
    if ok_sd && ok_ep && ok_a {
        Ok(())
    } else {
        Err(corrupt("a position points outside its table"))
    }
}

/// Where `TableCache::Auto` keeps the cache of `dataroot/version`.
pub(crate) fn auto_path(dataroot: &Path, version: &str) -> PathBuf {
    dataroot
        .join(".saqa-cache")
        .join(format!("{version}.tables"))
}
