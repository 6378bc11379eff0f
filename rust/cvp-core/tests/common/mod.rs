//! What the integration tests share: where the test data is.

use std::path::PathBuf;

/// The data folder; panics when it is missing, so that a run without the data fails instead of
/// passing without having loaded anything.
pub fn data_dir() -> PathBuf {
    let (d, from) = match std::env::var_os("CVP_TEST_DATA").filter(|v| !v.is_empty()) {
        Some(v) => {
            let from = format!("CVP_TEST_DATA={}", v.to_string_lossy());
            (PathBuf::from(v), from)
        }
        None => (
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/data"),
            "the default (CVP_TEST_DATA unset)".to_string(),
        ),
    };
    assert!(
        d.join("sources").is_dir(),
        "test data not found: {} lacks sources/ ({from}). The models are in the repository at \
         tests/data; set CVP_TEST_DATA to a folder holding sources/, targets/ and features/, or \
         unset it.",
        d.display()
    );
    d
}
