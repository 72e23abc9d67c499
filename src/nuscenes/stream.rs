//! Reading a JSON table (an array of records) in bounded memory.
//!
//! The file is read in blocks; each record is parsed straight out of the
//! block (strings borrowed where they have no escapes) and handed to a
//! [`RowSink`], which keeps only what it needs in compact columns. So a
//! 1.4 GB `sample_data.json` never sits in memory whole, and parsing runs at
//! serde_json's slice speed. Errors carry the file's own line and column.

use std::io::Read;
use std::path::Path;

use serde::Deserialize;

use super::error::LoadError;
use crate::json_location::JsonLocation;

const BLOCK: usize = 8 << 20;

/// Receives the records of one table in file order.
pub(crate) trait RowSink {
    type Rec<'de>: Deserialize<'de>;
    /// Take record `index`; an error stops the parse.
    fn push(&mut self, index: usize, rec: Self::Rec<'_>) -> Result<(), LoadError>;
    /// About `records` more records are coming, each with a token of `token_len` bytes.
    fn reserve(&mut self, _records: usize, _token_len: usize) {}
}

/// The block buffer and where its first byte sits in the file.
struct Buffer {
    bytes: Vec<u8>,
    /// Parse position in `bytes`.
    pos: usize,
    /// Newlines in the file before `bytes[0]`.
    lines_before: usize,
    /// Bytes since the last newline before `bytes[0]`.
    column_before: usize,
    eof: bool,
}

impl Buffer {
    /// Line and column (1-based) of `bytes[at]`.
    fn location(&self, at: usize) -> (usize, usize) {
        let head = &self.bytes[..at.min(self.bytes.len())];
        let newlines = head.iter().filter(|&&b| b == b'\n').count();
        let column = match head.iter().rposition(|&b| b == b'\n') {
            Some(nl) => at - nl,
            None => self.column_before + at + 1,
        };
        (self.lines_before + newlines + 1, column)
    }

    /// Drop the parsed bytes and read another block; false at end of file.
    fn fill(&mut self, file: &mut std::fs::File, path: &Path) -> Result<bool, LoadError> {
        if self.eof {
            return Ok(false);
        }
        if self.pos > 0 {
            let gone = &self.bytes[..self.pos];
            let newlines = gone.iter().filter(|&&b| b == b'\n').count();
            self.lines_before += newlines;
            self.column_before = match gone.iter().rposition(|&b| b == b'\n') {
                Some(nl) => self.pos - nl - 1,
                None => self.column_before + self.pos,
            };
            self.bytes.drain(..self.pos);
            self.pos = 0;
        }
        let old = self.bytes.len();
        self.bytes.resize(old + BLOCK, 0);
        let mut filled = old;
        while filled < self.bytes.len() {
            match file.read(&mut self.bytes[filled..]) {
                Ok(0) => {
                    self.eof = true;
                    break;
                }
                Ok(n) => filled += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(source) => {
                    return Err(LoadError::File(crate::files::FileError::Io {
                        path: path.to_path_buf(),
                        source,
                    }));
                }
            }
        }
        self.bytes.truncate(filled);
        Ok(filled > old)
    }

    fn skip_whitespace(&mut self) {
        while self
            .bytes
            .get(self.pos)
            .is_some_and(|b| b.is_ascii_whitespace())
        {
            self.pos += 1;
        }
    }

    /// The next non-whitespace byte, reading more as needed.
    fn peek(&mut self, file: &mut std::fs::File, path: &Path) -> Result<Option<u8>, LoadError> {
        loop {
            self.skip_whitespace();
            if let Some(&b) = self.bytes.get(self.pos) {
                return Ok(Some(b));
            }
            if !self.fill(file, path)? {
                return Ok(None);
            }
        }
    }
}

fn syntax(path: &Path, buf: &Buffer, message: String) -> LoadError {
    let (line, column) = buf.location(buf.pos);
    LoadError::File(crate::files::FileError::Json {
        path: path.to_path_buf(),
        line,
        column,
        message,
    })
}

enum Step {
    Parsed(usize),
    More,
    Failed(serde_json::Error),
}

/// Parse the JSON array in `path`, handing each record to `sink`; returns the count.
pub(crate) fn parse_array<S: RowSink>(path: &Path, sink: &mut S) -> Result<usize, LoadError> {
    let mut file = std::fs::File::open(path).map_err(|source| crate::files::FileError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let file_len = file.metadata().map(|m| m.len()).unwrap_or(0).min(1 << 40);
    let mut buf = Buffer {
        bytes: Vec::with_capacity(BLOCK),
        pos: 0,
        lines_before: 0,
        column_before: 0,
        eof: false,
    };
    match buf.peek(&mut file, path)? {
        Some(b'[') => buf.pos += 1,
        Some(other) => {
            return Err(syntax(
                path,
                &buf,
                format!(
                    "expected `[` (a table is a JSON array of records), found `{}`",
                    other as char
                ),
            ));
        }
        None => {
            return Err(syntax(
                path,
                &buf,
                "empty file (a table is a JSON array of records)".into(),
            ));
        }
    }
    let mut index = 0;
    loop {
        match buf.peek(&mut file, path)? {
            Some(b']') if index == 0 => {
                buf.pos += 1;
                break;
            }
            None => {
                return Err(syntax(
                    path,
                    &buf,
                    format!("file ends after record {index}: expected a record or `]`"),
                ));
            }
            _ => {}
        }
        // One record, parsed from the buffer; an incomplete one reads more.
        loop {
            let step = {
                let mut records = serde_json::Deserializer::from_slice(&buf.bytes[buf.pos..])
                    .into_iter::<S::Rec<'_>>();
                match records.next() {
                    Some(Ok(rec)) => {
                        let used = records.byte_offset();
                        if index == 0 {
                            // Size the columns once, from the first record's length.
                            sink.reserve((file_len as usize / used.max(1)) + 16, 32);
                        }
                        sink.push(index, rec)?;
                        Step::Parsed(used)
                    }
                    Some(Err(e)) if e.is_eof() && !buf.eof => Step::More,
                    Some(Err(e)) => Step::Failed(e),
                    None => Step::More,
                }
            };
            match step {
                Step::Parsed(used) => {
                    buf.pos += used;
                    break;
                }
                Step::More => {
                    if !buf.fill(&mut file, path)? {
                        return Err(syntax(
                            path,
                            &buf,
                            format!("file ends inside record {index}"),
                        ));
                    }
                }
                Step::Failed(e) => {
                    let at = JsonLocation::from(&e);
                    let (line0, col0) = buf.location(buf.pos);
                    return Err(LoadError::File(crate::files::FileError::Json {
                        path: path.to_path_buf(),
                        line: line0 + at.line - 1,
                        column: if at.line == 1 {
                            col0 + at.column - 1
                        } else {
                            at.column
                        },
                        message: at.message,
                    }));
                }
            }
        }
        index += 1;
        match buf.peek(&mut file, path)? {
            Some(b',') => buf.pos += 1,
            Some(b']') => {
                buf.pos += 1;
                break;
            }
            Some(other) => {
                return Err(syntax(
                    path,
                    &buf,
                    format!(
                        "expected `,` or `]` after record {}, found `{}`",
                        index - 1,
                        other as char
                    ),
                ));
            }
            None => {
                return Err(syntax(
                    path,
                    &buf,
                    format!("file ends after record {}: expected `,` or `]`", index - 1),
                ));
            }
        }
    }
    if let Some(other) = buf.peek(&mut file, path)? {
        return Err(syntax(
            path,
            &buf,
            format!("trailing `{}` after the table's closing `]`", other as char),
        ));
    }
    Ok(index)
}
