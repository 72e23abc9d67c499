//! Atomic output: every file saqa writes goes to a temp name beside its
//! destination and is renamed into place when complete, so an interrupted run
//! leaves nothing half-made.

use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
#[error("{}: {source}", path.display())]
pub struct OutputError {
    pub path: PathBuf,
    pub source: std::io::Error,
}

fn io_err(path: &Path, source: std::io::Error) -> OutputError {
    OutputError {
        path: path.to_path_buf(),
        source,
    }
}

/// A file written under a temp name and renamed into place on commit; dropped uncommitted, it is removed.
pub struct AtomicFile {
    pub path: PathBuf,
    tmp: PathBuf,
    file: Option<std::io::BufWriter<std::fs::File>>,
}

impl AtomicFile {
    pub fn create(path: &Path) -> Result<AtomicFile, OutputError> {
        let tmp = temp_name(path);
        let file = std::fs::File::create(&tmp).map_err(|source| io_err(&tmp, source))?;
        Ok(AtomicFile {
            path: path.to_path_buf(),
            tmp,
            file: Some(std::io::BufWriter::new(file)),
        })
    }
    pub fn write(&mut self, bytes: &[u8]) -> Result<(), OutputError> {
        match &mut self.file {
            Some(f) => f
                .write_all(bytes)
                .map_err(|source| io_err(&self.tmp, source)),
            None => Ok(()),
        }
    }
    pub fn commit(mut self) -> Result<(), OutputError> {
        if let Some(f) = self.file.take() {
            f.into_inner()
                .map_err(|e| io_err(&self.tmp, e.into_error()))?
                .sync_all()
                .map_err(|source| io_err(&self.tmp, source))?;
        }
        std::fs::rename(&self.tmp, &self.path).map_err(|source| io_err(&self.path, source))
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.file.is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

fn temp_name(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.partial-{}", std::process::id()))
}

/// Write `bytes` to a temp file beside `path`, then rename it into place.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
    let tmp = temp_name(path);
    std::fs::write(&tmp, bytes).map_err(|source| io_err(&tmp, source))?;
    std::fs::rename(&tmp, path).map_err(|source| io_err(path, source))
}
