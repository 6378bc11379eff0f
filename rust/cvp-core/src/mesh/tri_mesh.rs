//! Indexed triangle meshes and their basic checks.

use glam::DVec3;

use crate::error::{CvpError, Result};

/// An indexed triangle mesh: positions and faces as stored, nothing merged or reordered.
///
/// Invariants established by [`TriMesh::new`]: at least one face, every position finite, every
/// face index `< positions.len()`. Faces may still be degenerate (see [`TriMesh::degenerate_faces`]).
#[derive(Debug, Clone, PartialEq)]
pub struct TriMesh {
    /// A name for messages (usually the file name, or `file:part`).
    pub name: String,
    pub positions: Vec<DVec3>,
    pub faces: Vec<[u32; 3]>,
}

impl TriMesh {
    /// Builds a mesh after checking its invariants; the error names the first offending item.
    ///
    /// ```
    /// use cvp_core::mesh::TriMesh;
    /// use glam::DVec3;
    /// let positions = vec![DVec3::X, -DVec3::X, DVec3::Y, -DVec3::Y, DVec3::Z, -DVec3::Z];
    /// let faces = vec![
    ///     [0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4],
    ///     [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5],
    /// ];
    /// let mesh = TriMesh::new("octahedron", positions.clone(), faces)?;
    /// assert_eq!(mesh.faces.len(), 8);
    /// // A face index out of range is an error that names the mesh and the face.
    /// assert!(TriMesh::new("bad", positions, vec![[0, 1, 6]]).is_err());
    /// # Ok::<(), cvp_core::CvpError>(())
    /// ```
    pub fn new(
        name: impl Into<String>,
        positions: Vec<DVec3>,
        faces: Vec<[u32; 3]>,
    ) -> Result<Self> {
        let name = name.into();
        if positions.is_empty() {
            return Err(CvpError::mesh(
                &name,
                "vertices",
                "the mesh has no vertices",
            ));
        }
        if faces.is_empty() {
            return Err(CvpError::mesh(&name, "faces", "the mesh has no faces"));
        }
        if let Some(i) = positions.iter().position(|p| !p.is_finite()) {
            return Err(CvpError::mesh(
                &name,
                format!("vertex {i}"),
                format!("position {:?} is not finite", positions[i].to_array()),
            ));
        }
        let n = positions.len();
        for (f, face) in faces.iter().enumerate() {
            if let Some(&bad) = face.iter().find(|&&v| v as usize >= n) {
                return Err(CvpError::mesh(
                    &name,
                    format!("face {f}"),
                    format!("vertex index {bad} is out of range (the mesh has {n} vertices)"),
                ));
            }
        }
        Ok(TriMesh {
            name,
            positions,
            faces,
        })
    }

    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    pub fn face_count(&self) -> usize {
        self.faces.len()
    }

    /// Axis-aligned bounding box `(min, max)` of the referenced and unreferenced positions alike.
    pub fn bounding_box(&self) -> (DVec3, DVec3) {
        bounding_box(&self.positions)
    }

    /// Length of the bounding-box diagonal: the unit in which tolerances are expressed.
    pub fn bbox_diagonal(&self) -> f64 {
        let (lo, hi) = self.bounding_box();
        (hi - lo).length()
    }

    /// Area of face `f`.
    pub fn face_area(&self, f: usize) -> f64 {
        let [a, b, c] = self.faces[f].map(|v| self.positions[v as usize]);
        0.5 * (b - a).cross(c - a).length()
    }

    /// Faces that repeat a vertex index or whose area is below `area_tolerance`.
    pub fn degenerate_faces(&self, area_tolerance: f64) -> Vec<usize> {
        (0..self.faces.len())
            .filter(|&f| {
                let [a, b, c] = self.faces[f];
                a == b || b == c || a == c || self.face_area(f) <= area_tolerance
            })
            .collect()
    }
}

/// Axis-aligned bounding box of a point set; `(0, 0)` for an empty set.
pub fn bounding_box(points: &[DVec3]) -> (DVec3, DVec3) {
    if points.is_empty() {
        return (DVec3::ZERO, DVec3::ZERO);
    }
    points.iter().fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(*p), hi.max(*p)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_bad_meshes_with_named_items() {
        let p = vec![DVec3::ZERO, DVec3::X, DVec3::Y];
        assert!(TriMesh::new("m", p.clone(), vec![[0, 1, 2]]).is_ok());
        let e = TriMesh::new("m", p.clone(), vec![[0, 1, 3]]).unwrap_err();
        assert!(
            e.to_string().contains("face 0") && e.to_string().contains("index 3"),
            "{e}"
        );
        let e = TriMesh::new(
            "m",
            vec![DVec3::ZERO, DVec3::NAN, DVec3::Y],
            vec![[0, 1, 2]],
        )
        .unwrap_err();
        assert!(e.to_string().contains("vertex 1"), "{e}");
        assert!(TriMesh::new("m", p, vec![]).is_err());
    }

    #[test]
    fn finds_degenerate_faces() {
        let p = vec![DVec3::ZERO, DVec3::X, DVec3::Y, DVec3::X * 2.0];
        let m = TriMesh::new("m", p, vec![[0, 1, 2], [0, 0, 1], [0, 1, 3]]).unwrap();
        assert_eq!(m.degenerate_faces(0.0), vec![1, 2]);
    }
}
