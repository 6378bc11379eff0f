//! Argument checks shared by the volume functions.

use glam::DVec3;

use crate::error::{CvpError, Result};
use crate::mesh::topology::Topology;

/// Non-empty vertices and faces, finite positions, face indices in range (`CvpError::Mesh`).
pub(super) fn check_triangle_mesh(
    name: &str,
    vertices: &[DVec3],
    faces: &[[u32; 3]],
) -> Result<()> {
    if vertices.is_empty() {
        return Err(CvpError::mesh(name, "vertices", "the mesh has no vertices"));
    }
    if faces.is_empty() {
        return Err(CvpError::mesh(name, "faces", "the mesh has no faces"));
    }
    if let Some(i) = vertices.iter().position(|p| !p.is_finite()) {
        return Err(CvpError::mesh(
            name,
            format!("vertex {i}"),
            format!("position {:?} is not finite", vertices[i].to_array()),
        ));
    }
    let n = vertices.len();
    for (f, face) in faces.iter().enumerate() {
        if let Some(&bad) = face.iter().find(|&&v| v as usize >= n) {
            return Err(CvpError::mesh(
                name,
                format!("face {f}"),
                format!("vertex index {bad} is out of range (the mesh has {n} vertices)"),
            ));
        }
    }
    Ok(())
}

/// One closed, consistently oriented 2-manifold component; the error names the first problem.
/// Contract: faces are valid and repeat no vertex (checked by the caller).
pub(super) fn require_closed_manifold(
    name: &str,
    vertices: &[DVec3],
    faces: &[[u32; 3]],
) -> Result<()> {
    let t = Topology::build(vertices, faces);
    if t.is_closed_manifold() {
        return Ok(());
    }
    if let Some(e) = t.non_manifold_edges.first() {
        return Err(CvpError::mesh(
            name,
            format!("edge ({}, {})", e[0], e[1]),
            "non-manifold: more than two faces share this edge",
        ));
    }
    if let Some(v) = t.non_manifold_vertices.first() {
        return Err(CvpError::mesh(
            name,
            format!("vertex {v}"),
            "non-manifold: the faces around this vertex form more than one fan",
        ));
    }
    if let Some(lp) = t.boundary_loops.first() {
        let shown: Vec<String> = lp.iter().take(6).map(|v| v.to_string()).collect();
        return Err(CvpError::mesh(
            name,
            "boundary",
            format!(
                "not closed: {} boundary loop(s), the first through vertices {}{} (mean value coordinates need a closed cage)",
                t.boundary_loops.len(),
                shown.join(", "),
                if lp.len() > 6 { ", ..." } else { "" }
            ),
        ));
    }
    if let Some(e) = t.misoriented_edges.first() {
        return Err(CvpError::mesh(
            name,
            format!("edge ({}, {})", e[0], e[1]),
            "faces are not consistently oriented across this edge",
        ));
    }
    Err(CvpError::mesh(
        name,
        "faces",
        format!(
            "{} connected components; the cage must be one closed surface",
            t.components.len()
        ),
    ))
}

/// At least one point, all finite (`CvpError::Argument` named `what`).
pub(super) fn check_points(what: &str, points: &[DVec3]) -> Result<()> {
    if points.is_empty() {
        return Err(CvpError::argument(what, "no points given"));
    }
    if let Some(i) = points.iter().position(|p| !p.is_finite()) {
        return Err(CvpError::argument(
            what,
            format!("point {i} {:?} is not finite", points[i].to_array()),
        ));
    }
    Ok(())
}

/// `dims` ≥ 1 finite values per cage vertex (`CvpError::Argument` "values").
pub(super) fn check_values(values: &[f64], dims: usize, n_vertices: usize) -> Result<()> {
    if dims == 0 {
        return Err(CvpError::argument("values", "zero columns"));
    }
    if values.len() != n_vertices * dims {
        return Err(CvpError::argument(
            "values",
            format!(
                "{} rows for {n_vertices} cage vertices (one row per vertex is needed)",
                values.len() / dims
            ),
        ));
    }
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(CvpError::argument(
            "values",
            format!(
                "row {} column {} is not finite ({})",
                i / dims,
                i % dims,
                values[i]
            ),
        ));
    }
    Ok(())
}

/// Σ w must be a finite non-zero number for a point off a closed cage; anything else means the
/// point could not be evaluated (reported, never returned as NaN).
pub(super) fn check_total(point: usize, total: f64) -> Result<()> {
    if total.is_finite() && total != 0.0 {
        Ok(())
    } else {
        Err(CvpError::argument(
            "points",
            format!("point {point}: the mean value weights sum to {total}; cannot normalize"),
        ))
    }
}
