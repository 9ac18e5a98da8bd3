//! One error type for dataset I/O; every message names the file and the cause on one line.

use std::path::PathBuf;

/// An error reading or writing a dataset file.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// The OS refused: missing file, permission, full disk. The cause is part of the message
    /// and deliberately not a `source`, so `{e:#}` chains do not print it twice.
    #[error("{}: {cause}", path.display())]
    Io { path: PathBuf, cause: std::io::Error },
    /// The file exists but its content is wrong (size, count, value).
    #[error("{}: {reason}", path.display())]
    Format { path: PathBuf, reason: String },
}

impl DataError {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io { path: path.into(), cause: source }
    }

    pub fn format(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        Self::Format { path: path.into(), reason: reason.into() }
    }
}

pub type DataResult<T> = std::result::Result<T, DataError>;
