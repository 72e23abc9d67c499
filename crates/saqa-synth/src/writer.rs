//! The files of a generated world, written under its root and counted.

use std::path::PathBuf;

use serde_json::Value;

use super::SynthError;

/// Writes a world's files under `root`, counting them.
pub(super) struct Writer {
    pub(super) root: PathBuf,
    pub(super) files: usize,
}

impl Writer {
    pub(super) fn write(&mut self, rel: &str, bytes: &[u8]) -> Result<(), SynthError> {
        let path = self.root.join(rel);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(|source| SynthError::Io {
                path: parent.to_path_buf(),
                source,
            })?;
        }
        std::fs::write(&path, bytes).map_err(|source| SynthError::Io { path, source })?;
        self.files += 1;
        Ok(())
    }

    /// nuScenes-style JSON: one space of indent.
    pub(super) fn json(&mut self, rel: &str, value: &Value) -> Result<(), SynthError> {
        let mut buf = Vec::new();
        let fmt = serde_json::ser::PrettyFormatter::with_indent(b" ");
        let mut ser = serde_json::Serializer::with_formatter(&mut buf, fmt);
        serde::Serialize::serialize(value, &mut ser).map_err(|e| SynthError::Encode {
            path: self.root.join(rel),
            message: e.to_string(),
        })?;
        buf.push(b'\n');
        self.write(rel, &buf)
    }
}
