//! Where a JSON file failed to parse: serde_json's line and column, and its
//! message without the trailing " at line L column C" (every reader prints
//! `file:line:column: message` itself, so the location is said once).

/// The position and reason of a serde_json error.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct JsonLocation {
    /// 1-based line of the error.
    pub line: usize,
    /// 1-based column of the error.
    pub column: usize,
    /// serde_json's reason, without its position suffix.
    pub message: String,
}

impl From<&serde_json::Error> for JsonLocation {
    fn from(e: &serde_json::Error) -> Self {
        let text = e.to_string();
        let message = text
            .split(" at line ")
            .next()
            .unwrap_or_default()
            .to_string();
        JsonLocation {
            line: e.line(),
            column: e.column(),
            message,
        }
    }
}
