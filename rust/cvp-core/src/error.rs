//! The one error type of the core crate.
//!
//! Every variant names *where* the problem is (a file or a mesh) and *which item* (an accessor, a
//! node, a face, a feature) so that the message alone tells a user what to fix. The Python binding
//! maps each variant to one exception class, in one place (`cvp-py/src/errors.rs`).

use std::fmt;

/// Result alias used throughout the core crate.
pub type Result<T, E = CvpError> = std::result::Result<T, E>;

/// Everything that can go wrong in cvp-core.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CvpError {
    /// A file could not be opened or read at all.
    #[error("{path}: cannot read: {message}")]
    Io { path: String, message: String },
    /// A file was read but its content is malformed (bad glTF, out-of-range accessor, ...).
    #[error("{path}: {item}: {message}")]
    Format {
        path: String,
        item: String,
        message: String,
    },
    /// A mesh is unusable for the requested operation (non-finite positions, non-manifold, ...).
    #[error("{mesh}: {item}: {message}")]
    Mesh {
        mesh: String,
        item: String,
        message: String,
    },
    /// An argument passed by the caller is invalid (shape mismatch, index out of range, ...).
    #[error("{item}: {message}")]
    Argument { item: String, message: String },
    /// A feature pair is invalid: `file` is where the pairs came from, `item` the pair (by name)
    /// and side.
    #[error("{file}: {item}: {message}")]
    Feature {
        file: String,
        item: String,
        message: String,
    },
}

impl CvpError {
    pub fn format(
        path: impl fmt::Display,
        item: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        CvpError::Format {
            path: path.to_string(),
            item: item.into(),
            message: message.into(),
        }
    }

    pub fn mesh(
        mesh: impl Into<String>,
        item: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        CvpError::Mesh {
            mesh: mesh.into(),
            item: item.into(),
            message: message.into(),
        }
    }

    pub fn feature(
        file: impl Into<String>,
        item: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        CvpError::Feature {
            file: file.into(),
            item: item.into(),
            message: message.into(),
        }
    }

    pub fn argument(item: impl Into<String>, message: impl Into<String>) -> Self {
        CvpError::Argument {
            item: item.into(),
            message: message.into(),
        }
    }
}
