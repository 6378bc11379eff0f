//! Checks of a glTF document before anything reads it, and of attribute counts.

use super::file::GltfFile;
use crate::error::{CvpError, Result};

/// Runs `gltf`'s validation, guarded: its hooks index arrays that it has not checked yet, and
/// it skips animation targets that its wrappers later `unwrap()` (both found by fuzzing).
pub(super) fn validate_document(shown: &str, doc: &gltf::Document) -> Result<()> {
    use gltf::json::validation::{Checked, Validate};
    let root = doc.as_json();
    let n_acc = root.accessors.len();
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            for (sem, acc) in &prim.attributes {
                if acc.value() >= n_acc {
                    let name = match sem {
                        Checked::Valid(s) => s.to_string(),
                        Checked::Invalid => "attribute".into(),
                    };
                    return Err(CvpError::format(
                        shown,
                        format!("mesh {m} primitive {p} {name}"),
                        format!(
                            "accessor {} does not exist ({n_acc} accessors)",
                            acc.value()
                        ),
                    ));
                }
            }
        }
    }
    let mut first: Option<String> = None;
    let ran = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        root.validate(root, gltf::json::Path::new, &mut |path, err| {
            if first.is_none() {
                first = Some(format!("{}: {err}", path()));
            }
        })
    }));
    if ran.is_err() {
        return Err(CvpError::format(
            shown,
            "glTF",
            "not a valid glTF 2.0 file: inconsistent references",
        ));
    }
    if let Some(msg) = first {
        return Err(CvpError::format(
            shown,
            "glTF",
            format!("not a valid glTF 2.0 file: {msg}"),
        ));
    }
    for (a, anim) in root.animations.iter().enumerate() {
        for (c, ch) in anim.channels.iter().enumerate() {
            let item = || format!("animation {a} channel {c} target");
            if ch.target.node.value() >= root.nodes.len() {
                return Err(CvpError::format(
                    shown,
                    item(),
                    format!(
                        "node {} does not exist ({} nodes)",
                        ch.target.node.value(),
                        root.nodes.len()
                    ),
                ));
            }
            if !matches!(ch.target.path, Checked::Valid(_)) {
                return Err(CvpError::format(
                    shown,
                    item(),
                    "path is not translation, rotation, scale or weights",
                ));
            }
        }
    }
    Ok(())
}

pub(super) fn check_count(
    file: &GltfFile,
    item: &str,
    what: &str,
    got: usize,
    want: usize,
) -> Result<()> {
    if got != want {
        return Err(file.err(
            item,
            format!("{what} has {got} elements but POSITION has {want}"),
        ));
    }
    Ok(())
}
