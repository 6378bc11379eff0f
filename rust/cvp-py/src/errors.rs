//! The one place where core errors become Python exceptions.
//!
//! Hierarchy (all importable from `cvp_rs`):
//! `CvpError` ─┬─ `FileFormatError` (unreadable or malformed files)
//!             ├─ `MeshError` (a mesh unusable for the operation)
//!             ├─ `FeatureError` (feature-point files and pairs)
//!             ├─ `ArgumentError` (bad arguments: shapes, ranges)
//!             └─ `InternalError` (a bug: a caught Rust panic)

use std::panic::{catch_unwind, AssertUnwindSafe};

use cvp_core::CvpError as CoreError;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;

pyo3::create_exception!(
    cvp_rs,
    CvpError,
    PyException,
    "Base class of every error cvp_rs raises."
);
pyo3::create_exception!(
    cvp_rs,
    FileFormatError,
    CvpError,
    "A file could not be read or is malformed."
);
pyo3::create_exception!(
    cvp_rs,
    MeshError,
    CvpError,
    "A mesh cannot be used for the requested operation."
);
pyo3::create_exception!(
    cvp_rs,
    FeatureError,
    CvpError,
    "A feature-point file or pair is invalid."
);
pyo3::create_exception!(
    cvp_rs,
    ArgumentError,
    CvpError,
    "An argument is invalid (shape, range, type)."
);
pyo3::create_exception!(
    cvp_rs,
    InternalError,
    CvpError,
    "A bug in cvp_rs; please report it."
);

pub fn to_py(err: CoreError) -> PyErr {
    let msg = err.to_string();
    match err {
        CoreError::Io { .. } | CoreError::Format { .. } => FileFormatError::new_err(msg),
        CoreError::Mesh { .. } => MeshError::new_err(msg),
        CoreError::Argument { .. } => ArgumentError::new_err(msg),
        CoreError::Feature { .. } => FeatureError::new_err(msg),
    }
}

/// Runs core work with the GIL released, mapping errors and turning any panic into
/// `InternalError` so that nothing unwinds across the FFI boundary.
pub fn run<T: Send>(
    py: Python<'_>,
    what: &str,
    f: impl FnOnce() -> Result<T, CoreError> + Send,
) -> PyResult<T> {
    let out = py.detach(|| catch_unwind(AssertUnwindSafe(f)));
    match out {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(to_py(e)),
        Err(panic) => {
            let detail = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            Err(InternalError::new_err(format!(
                "{what}: internal error (please report): {detail}"
            )))
        }
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("CvpError", py.get_type::<CvpError>())?;
    m.add("FileFormatError", py.get_type::<FileFormatError>())?;
    m.add("MeshError", py.get_type::<MeshError>())?;
    m.add("FeatureError", py.get_type::<FeatureError>())?;
    m.add("ArgumentError", py.get_type::<ArgumentError>())?;
    m.add("InternalError", py.get_type::<InternalError>())?;
    Ok(())
}
