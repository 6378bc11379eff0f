//! Wavefront OBJ and OFF readers that keep the file's vertex order exactly.
//!
//! Feature files name target vertices by file index, so nothing here merges, splits or reorders
//! vertices (UV and normal indices are ignored). Polygons are fan-triangulated. Errors name the
//! file and the line.

use std::path::Path;

use glam::DVec3;

use crate::error::{CvpError, Result};

/// Positions and triangles as read from a text mesh file.
#[derive(Debug, Clone, PartialEq)]
pub struct TextMesh {
    pub positions: Vec<DVec3>,
    pub faces: Vec<[u32; 3]>,
}

fn read_bytes(path: &Path) -> Result<(String, Vec<u8>)> {
    let shown = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| CvpError::Io {
        path: shown.clone(),
        message: e.to_string(),
    })?;
    Ok((shown, bytes))
}

fn as_text<'a>(shown: &str, bytes: &'a [u8]) -> Result<&'a str> {
    std::str::from_utf8(bytes).map_err(|e| {
        CvpError::format(
            shown,
            "file",
            format!(
                "not a text file (invalid UTF-8 at byte {})",
                e.valid_up_to()
            ),
        )
    })
}

fn parse_f64(shown: &str, line: usize, tok: Option<&str>, what: &str) -> Result<f64> {
    let tok = tok.ok_or_else(|| {
        CvpError::format(shown, format!("line {line}"), format!("missing {what}"))
    })?;
    let v: f64 = tok.parse().map_err(|_| {
        CvpError::format(
            shown,
            format!("line {line}"),
            format!("{what} '{tok}' is not a number"),
        )
    })?;
    if !v.is_finite() {
        return Err(CvpError::format(
            shown,
            format!("line {line}"),
            format!("{what} '{tok}' is not finite"),
        ));
    }
    Ok(v)
}

/// Reads a Wavefront OBJ file: `v` and `f` records (other records are ignored).
pub fn load_obj(path: &Path) -> Result<TextMesh> {
    let (shown, bytes) = read_bytes(path)?;
    load_obj_from_slice(&bytes, &shown)
}

/// [`load_obj`] of a file's bytes held in memory; `name` is what error messages call the file.
/// Any input gives `Ok` or a [`CvpError::Format`], never a panic (this is the fuzzed entry
/// point).
pub fn load_obj_from_slice(bytes: &[u8], name: &str) -> Result<TextMesh> {
    let (shown, text) = (name, as_text(name, bytes)?);
    let mut positions = Vec::new();
    let mut faces = Vec::new();
    let mut corners: Vec<u32> = Vec::new();
    for (i, raw_line) in text.lines().enumerate() {
        let line = i + 1;
        let content = raw_line.split('#').next().unwrap_or("");
        let mut toks = content.split_whitespace();
        match toks.next() {
            Some("v") => {
                let x = parse_f64(shown, line, toks.next(), "x")?;
                let y = parse_f64(shown, line, toks.next(), "y")?;
                let z = parse_f64(shown, line, toks.next(), "z")?;
                positions.push(DVec3::new(x, y, z));
            }
            Some("f") => {
                corners.clear();
                for tok in toks {
                    let first = tok.split('/').next().unwrap_or("");
                    let idx: i64 = first.parse().map_err(|_| {
                        CvpError::format(
                            shown,
                            format!("line {line}"),
                            format!("face corner '{tok}' is not a vertex index"),
                        )
                    })?;
                    let n = positions.len() as i64;
                    let resolved = if idx > 0 { idx - 1 } else { n + idx };
                    if idx == 0 || resolved < 0 || resolved >= n {
                        return Err(CvpError::format(
                            shown,
                            format!("line {line}"),
                            format!(
                                "face index {idx} is out of range ({n} vertices defined so far)"
                            ),
                        ));
                    }
                    corners.push(resolved as u32);
                }
                if corners.len() < 3 {
                    return Err(CvpError::format(
                        shown,
                        format!("line {line}"),
                        format!("a face needs at least 3 corners, found {}", corners.len()),
                    ));
                }
                for k in 1..corners.len() - 1 {
                    faces.push([corners[0], corners[k], corners[k + 1]]);
                }
            }
            _ => {}
        }
    }
    Ok(TextMesh { positions, faces })
}

/// Reads an OFF file (`OFF`, `COFF`, `NOFF` headers; colours and normals are ignored).
pub fn load_off(path: &Path) -> Result<TextMesh> {
    let (shown, bytes) = read_bytes(path)?;
    load_off_from_slice(&bytes, &shown)
}

/// [`load_off`] of a file's bytes held in memory; `name` is what error messages call the file.
/// Any input gives `Ok` or a [`CvpError::Format`], never a panic (this is the fuzzed entry
/// point).
pub fn load_off_from_slice(bytes: &[u8], name: &str) -> Result<TextMesh> {
    let (shown, text) = (name, as_text(name, bytes)?);
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.split('#').next().unwrap_or("").trim()))
        .filter(|(_, l)| !l.is_empty());
    let (hl, header) = lines
        .next()
        .ok_or_else(|| CvpError::format(shown, "header", "the file is empty"))?;
    let mut head_toks: Vec<&str> = header.split_whitespace().collect();
    let keyword = head_toks.remove(0);
    if !keyword.ends_with("OFF") {
        return Err(CvpError::format(
            shown,
            format!("line {hl}"),
            format!("expected an OFF header, found '{keyword}'"),
        ));
    }
    let counts_toks: Vec<String> = if head_toks.is_empty() {
        let (_, l) = lines
            .next()
            .ok_or_else(|| CvpError::format(shown, "header", "missing vertex/face counts"))?;
        l.split_whitespace().map(str::to_owned).collect()
    } else {
        head_toks.iter().map(|s| s.to_string()).collect()
    };
    let count = |k: usize, what: &str| -> Result<usize> {
        counts_toks
            .get(k)
            .and_then(|t| t.parse().ok())
            .ok_or_else(|| {
                CvpError::format(shown, "header", format!("missing or bad {what} count"))
            })
    };
    let (nv, nf) = (count(0, "vertex")?, count(1, "face")?);
    if nv > 1 << 28 || nf > 1 << 28 {
        return Err(CvpError::format(
            shown,
            "header",
            "implausibly large counts",
        ));
    }
    // The counts are the file's claim: reserve only what the rest of the text could hold (a
    // vertex record is at least 6 bytes, "0 0 0\n"), so that a header claiming 2^28 vertices
    // gives "file ends after k of n vertices", not a multi-gigabyte allocation.
    let mut positions = Vec::with_capacity(nv.min(text.len() / 6 + 1));
    for k in 0..nv {
        let (line, l) = lines.next().ok_or_else(|| {
            CvpError::format(
                shown,
                format!("vertex {k}"),
                format!("file ends after {k} of {nv} vertices"),
            )
        })?;
        let mut t = l.split_whitespace();
        let x = parse_f64(shown, line, t.next(), "x")?;
        let y = parse_f64(shown, line, t.next(), "y")?;
        let z = parse_f64(shown, line, t.next(), "z")?;
        positions.push(DVec3::new(x, y, z));
    }
    let mut faces = Vec::with_capacity(nf.min(text.len() / 8 + 1));
    for k in 0..nf {
        let (line, l) = lines.next().ok_or_else(|| {
            CvpError::format(
                shown,
                format!("face {k}"),
                format!("file ends after {k} of {nf} faces"),
            )
        })?;
        let toks: Vec<&str> = l.split_whitespace().collect();
        let bad = || CvpError::format(shown, format!("line {line}"), "malformed face record");
        let n: usize = toks.first().and_then(|t| t.parse().ok()).ok_or_else(bad)?;
        // `toks.len() <= n`, not `toks.len() < n + 1`: n may be usize::MAX.
        if n < 3 || toks.len() <= n {
            return Err(bad());
        }
        let mut idx = Vec::with_capacity(n);
        for t in &toks[1..=n] {
            let v: usize = t.parse().map_err(|_| bad())?;
            if v >= nv {
                return Err(CvpError::format(
                    shown,
                    format!("line {line}"),
                    format!("vertex index {v} is out of range ({nv} vertices)"),
                ));
            }
            idx.push(v as u32);
        }
        for j in 1..n - 1 {
            faces.push([idx[0], idx[j], idx[j + 1]]);
        }
    }
    Ok(TextMesh { positions, faces })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(name: &str, text: &str) -> std::path::PathBuf {
        let p = std::env::temp_dir().join(format!("cvp-core-test-{}-{name}", std::process::id()));
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn obj_keeps_order_triangulates_and_resolves_negative_indices() {
        let p = write(
            "a.obj",
            "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\nf 1/1/1 2/1/1 3/1/1 4/1/1\nf -4//1 -2//1 -1//1 # c\n",
        );
        let m = load_obj(&p).unwrap();
        assert_eq!(m.positions.len(), 4);
        assert_eq!(m.positions[2], DVec3::new(1.0, 1.0, 0.0));
        assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3], [0, 2, 3]]);
    }

    #[test]
    fn obj_errors_name_the_line() {
        let p = write("b.obj", "v 0 0 0\nv 1 0 0\nf 1 2 3\n");
        let e = load_obj(&p).unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains("out of range"), "{e}");
        let p = write("c.obj", "v 0 nan 0\n");
        assert!(load_obj(&p).unwrap_err().to_string().contains("line 1"));
    }

    #[test]
    fn off_reads_polygons() {
        let p = write(
            "d.off",
            "OFF\n# comment\n4 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n",
        );
        let m = load_off(&p).unwrap();
        assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3]]);
        let p = write("e.off", "OFF\n4 1 0\n0 0 0\n");
        assert!(load_off(&p).unwrap_err().to_string().contains("vertex 1"));
    }

    /// Fuzz regression (tests/fuzz/regressions/): a header's counts are not trusted with an allocation.
    #[test]
    fn off_header_counts_do_not_allocate() {
        let e = load_off_from_slice(b"OFF\n268435455 268435455 0\n", "big.off").unwrap_err();
        assert!(
            e.to_string()
                .contains("file ends after 0 of 268435455 vertices"),
            "{e}"
        );
    }

    /// Fuzz regression (tests/fuzz/regressions/): a face record claiming usize::MAX corners overflowed `n + 1`.
    #[test]
    fn off_face_corner_count_cannot_overflow() {
        let off = b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n18446744073709551615 0 1 2\n";
        let e = load_off_from_slice(off, "n.off").unwrap_err();
        assert_eq!(e.to_string(), "n.off: line 6: malformed face record");
    }
}
