//! Typed errors with one-line messages that name the offending value.

/// Errors of the `mixing` crate.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum Error {
    /// Per-point arrays of a scan disagree in length.
    #[error("{what} has {got} entries for {points} points")]
    LengthMismatch { what: &'static str, got: usize, points: usize },
    /// A point has a NaN or infinite coordinate or intensity.
    #[error("point {index} has a non-finite value ({value}) in channel {channel}")]
    NonFinite { index: usize, channel: String, value: f32 },
    /// An augmentation got a scan without points.
    #[error("{what} has no points")]
    Empty { what: &'static str },
    /// A scan source (dataset) failed to deliver the scan a mixer drew.
    #[error("scan {index} of the mixing source: {message}")]
    Source { index: usize, message: String },
    /// A configuration value is out of its valid range.
    #[error("invalid {key} = {value}: {reason}")]
    Invalid { key: &'static str, value: String, reason: &'static str },
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
