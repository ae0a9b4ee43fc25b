//! The one error type of the library.
//!
//! Every message names what the caller can act on: the buffer (by its role, e.g.
//! `normal` or `diffuse`), the pixel `(x, y)` and the channel where a value is wrong.

use std::fmt;

/// Result alias used throughout the library.
pub type Result<T> = std::result::Result<T, Error>;

/// Why an operation failed. Variants are stable in meaning; the C ABI maps each to a
/// fixed status code (see `abi::status`).
#[derive(Debug, Clone, PartialEq)]
pub enum Error {
    /// A buffer's geometry (pointer, size, stride, channels) cannot describe an image.
    InvalidBuffer { buffer: String, reason: String },
    /// Two buffers that must cover the same pixels do not.
    SizeMismatch { buffer: String, expected: (usize, usize), found: (usize, usize) },
    /// A buffer has fewer channels than its role needs.
    TooFewChannels { buffer: String, needed: usize, found: usize },
    /// A buffer the operation needs was not given.
    MissingBuffer { buffer: String, hint: String },
    /// A value that must be finite is NaN or infinite and cannot be masked away.
    NonFinite { buffer: String, x: usize, y: usize, channel: usize },
    /// An option or parameter is out of its valid range.
    InvalidParameter { name: String, reason: String },
    /// The camera description is incomplete or inconsistent.
    Camera(String),
    /// A numerical solve failed (should not happen on finite input; reported, never hidden).
    Solver(String),
    /// Reading or writing a file failed.
    Io { path: String, reason: String },
    /// A file or channel layout does not match what was expected.
    Format(String),
}

impl Error {
    pub fn invalid_buffer(buffer: &str, reason: impl Into<String>) -> Self {
        Error::InvalidBuffer { buffer: buffer.to_string(), reason: reason.into() }
    }
    pub fn invalid_parameter(name: &str, reason: impl Into<String>) -> Self {
        Error::InvalidParameter { name: name.to_string(), reason: reason.into() }
    }
    pub fn missing(buffer: &str, hint: impl Into<String>) -> Self {
        Error::MissingBuffer { buffer: buffer.to_string(), hint: hint.into() }
    }
    pub fn io(path: impl fmt::Display, reason: impl fmt::Display) -> Self {
        Error::Io { path: path.to_string(), reason: reason.to_string() }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::InvalidBuffer { buffer, reason } => write!(f, "buffer '{buffer}': {reason}"),
            Error::SizeMismatch { buffer, expected, found } => {
                write!(f, "buffer '{buffer}' is {}x{} but the frame is {}x{}", found.0, found.1, expected.0, expected.1)
            }
            Error::TooFewChannels { buffer, needed, found } => {
                write!(f, "buffer '{buffer}' has {found} channel(s), needs at least {needed}")
            }
            Error::MissingBuffer { buffer, hint } => {
                write!(f, "missing buffer '{buffer}'")?;
                if !hint.is_empty() {
                    write!(f, ": {hint}")?;
                }
                Ok(())
            }
            Error::NonFinite { buffer, x, y, channel } => {
                write!(f, "buffer '{buffer}' holds a non-finite value at pixel ({x}, {y}), channel {channel}")
            }
            Error::InvalidParameter { name, reason } => write!(f, "parameter '{name}': {reason}"),
            Error::Camera(m) => write!(f, "camera: {m}"),
            Error::Solver(m) => write!(f, "solver: {m}"),
            Error::Io { path, reason } => write!(f, "{path}: {reason}"),
            Error::Format(m) => write!(f, "{m}"),
        }
    }
}

impl std::error::Error for Error {}
