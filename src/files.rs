//! Input files must be regular files: a FIFO or device would block or never
//! end, a folder or a symbolic-link loop is not data. Each case gets its own
//! message instead of "missing" or "is not there".

use std::path::Path;

/// Why a path is not a readable regular file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FileProblem {
    /// Nothing is there (a dangling symbolic link counts as nothing).
    #[error("does not exist")]
    Missing,
    /// A folder.
    #[error("is a folder, not a file")]
    Folder,
    /// A symbolic link that leads back to itself.
    #[error("is a symbolic link loop")]
    SymlinkLoop,
    /// A FIFO, socket or device.
    #[error("is not a regular file (a FIFO, socket or device); refused")]
    NotRegular,
    /// It cannot be inspected (permissions, I/O).
    #[error("cannot be read (no permission or an I/O error)")]
    Unreadable,
}

/// `Ok` when `path` is (or links to) a regular file.
pub fn regular_file(path: &Path) -> Result<(), FileProblem> {
    match std::fs::metadata(path) {
        Ok(m) if m.is_file() => Ok(()),
        Ok(m) if m.is_dir() => Err(FileProblem::Folder),
        Ok(_) => Err(FileProblem::NotRegular),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(FileProblem::Missing),
        // ELOOP on Linux and the BSDs.
        Err(e) if matches!(e.raw_os_error(), Some(40) | Some(62)) => Err(FileProblem::SymlinkLoop),
        Err(_) => Err(FileProblem::Unreadable),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_kind_of_non_file_is_named() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path();
        std::fs::write(p.join("f"), b"x").unwrap();
        assert_eq!(regular_file(&p.join("f")), Ok(()));
        assert_eq!(regular_file(&p.join("none")), Err(FileProblem::Missing));
        assert_eq!(regular_file(p), Err(FileProblem::Folder));
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink(p.join("loop"), p.join("loop")).unwrap();
            assert_eq!(regular_file(&p.join("loop")), Err(FileProblem::SymlinkLoop));
            let fifo = p.join("fifo");
            let ok = std::process::Command::new("mkfifo").arg(&fifo).status();
            if ok.is_ok_and(|s| s.success()) {
                assert_eq!(regular_file(&fifo), Err(FileProblem::NotRegular));
            }
        }
    }
}
