//! Preparing a character's surface for the maps: weld, pick the main component, check it.
//!
//! The result keeps every correspondence back to the file's own vertices and faces, because all
//! user-facing results are reported on those.

use glam::DVec3;

use crate::error::{CvpError, Result};
use crate::mesh::topology::{fill_holes, ComponentInfo, Topology};
use crate::mesh::weld::{weld_by_position, Weld};
use crate::mesh::TriMesh;

/// Default weld tolerance, relative to the bounding-box diagonal.
pub const DEFAULT_WELD_TOLERANCE: f64 = 1e-6;

/// How to choose the main surface.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MainComponent {
    /// The component with the largest area (ties: the one met first).
    #[default]
    LargestArea,
    /// A component by its index in [`Topology::components`].
    Index(usize),
}

/// A mesh analysed for the maps: welded, its topology, and its main component extracted.
#[derive(Debug, Clone)]
pub struct PreparedSurface {
    pub name: String,
    pub raw_vertex_count: usize,
    pub raw_face_count: usize,
    pub weld: Weld,
    /// Raw faces that are degenerate after welding (repeated welded vertex); excluded from topology.
    pub degenerate_faces: Vec<u32>,
    /// Raw faces that repeat a welded vertex triple of an earlier face (same three vertices).
    pub duplicate_faces: Vec<u32>,
    /// Topology of the welded, non-degenerate faces.
    pub topology: Topology,
    /// For each topology face, its raw face.
    pub raw_face_of_topology_face: Vec<u32>,
    /// Index of the main component in `topology.components`.
    pub main_component: usize,
    /// The main surface: compact vertex and face arrays.
    pub main_positions: Vec<DVec3>,
    pub main_faces: Vec<[u32; 3]>,
    /// Main-surface vertex → welded vertex.
    pub welded_of_main_vertex: Vec<u32>,
    /// Welded vertex → main-surface vertex, `-1` outside it.
    pub main_vertex_of_welded: Vec<i32>,
    /// Main-surface face → raw face.
    pub raw_face_of_main_face: Vec<u32>,
    /// Raw face → main-surface face, `-1` outside it.
    pub main_face_of_raw: Vec<i32>,
    /// Boundary loops of the main surface in main-vertex indices.
    pub main_boundary_loops: Vec<Vec<u32>>,
}

impl PreparedSurface {
    /// Welds `mesh` (tolerance relative to its bbox diagonal), analyses it and extracts the main
    /// component. Never fails for a valid [`TriMesh`] except when no non-degenerate face is left or
    /// `main` names a component that does not exist.
    ///
    /// ```
    /// use cvp_core::mesh::{MainComponent, PreparedSurface, TriMesh, DEFAULT_WELD_TOLERANCE};
    /// use glam::DVec3;
    /// let positions = vec![DVec3::X, -DVec3::X, DVec3::Y, -DVec3::Y, DVec3::Z, -DVec3::Z];
    /// let faces = vec![
    ///     [0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4],
    ///     [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5],
    /// ];
    /// let mesh = TriMesh::new("octahedron", positions, faces)?;
    /// let surface = PreparedSurface::new(&mesh, DEFAULT_WELD_TOLERANCE, MainComponent::LargestArea)?;
    /// assert_eq!(surface.main_positions.len(), 6);
    /// assert_eq!(surface.main_faces.len(), 8);
    /// # Ok::<(), cvp_core::CvpError>(())
    /// ```
    pub fn new(mesh: &TriMesh, relative_weld_tolerance: f64, main: MainComponent) -> Result<Self> {
        let tol = relative_weld_tolerance.max(0.0) * mesh.bbox_diagonal();
        let weld = weld_by_position(&mesh.positions, tol);
        let welded_faces = weld.remap_faces(&mesh.faces);
        let mut degenerate_faces = Vec::new();
        let mut duplicate_faces = Vec::new();
        let mut faces = Vec::with_capacity(welded_faces.len());
        let mut raw_face_of_topology_face = Vec::with_capacity(welded_faces.len());
        let mut seen = rustc_hash::FxHashSet::default();
        seen.reserve(welded_faces.len());
        for (f, face) in welded_faces.iter().enumerate() {
            let [a, b, c] = *face;
            if a == b || b == c || a == c {
                degenerate_faces.push(f as u32);
                continue;
            }
            let mut key = [a, b, c];
            key.sort_unstable();
            if !seen.insert(key) {
                duplicate_faces.push(f as u32);
                continue;
            }
            faces.push(*face);
            raw_face_of_topology_face.push(f as u32);
        }
        if faces.is_empty() {
            return Err(CvpError::mesh(
                &mesh.name,
                "faces",
                format!(
                    "all {} faces are degenerate after welding",
                    mesh.faces.len()
                ),
            ));
        }
        let topology = Topology::build(&weld.positions, &faces);
        let main_component = match main {
            MainComponent::LargestArea => {
                let mut best = 0;
                for (c, info) in topology.components.iter().enumerate() {
                    if info.area > topology.components[best].area {
                        best = c;
                    }
                }
                best
            }
            MainComponent::Index(c) if c < topology.components.len() => c,
            MainComponent::Index(c) => {
                return Err(CvpError::argument(
                    format!("{}: main component", mesh.name),
                    format!(
                        "component {c} does not exist (the mesh has {})",
                        topology.components.len()
                    ),
                ))
            }
        };

        let mut main_vertex_of_welded = vec![-1i32; weld.welded_count()];
        let mut welded_of_main_vertex = Vec::new();
        let mut main_faces = Vec::new();
        let mut raw_face_of_main_face = Vec::new();
        let mut main_face_of_raw = vec![-1i32; mesh.faces.len()];
        for (tf, face) in faces.iter().enumerate() {
            if topology.component_of_face[tf] as usize != main_component {
                continue;
            }
            let mapped = face.map(|w| {
                if main_vertex_of_welded[w as usize] < 0 {
                    main_vertex_of_welded[w as usize] = welded_of_main_vertex.len() as i32;
                    welded_of_main_vertex.push(w);
                }
                main_vertex_of_welded[w as usize] as u32
            });
            let raw = raw_face_of_topology_face[tf];
            main_face_of_raw[raw as usize] = main_faces.len() as i32;
            main_faces.push(mapped);
            raw_face_of_main_face.push(raw);
        }
        let main_positions = welded_of_main_vertex
            .iter()
            .map(|&w| weld.positions[w as usize])
            .collect();
        let main_boundary_loops = topology
            .boundary_loops
            .iter()
            .zip(&topology.boundary_loop_component)
            .filter(|(_, &c)| c as usize == main_component)
            .map(|(lp, _)| {
                lp.iter()
                    .map(|&w| main_vertex_of_welded[w as usize] as u32)
                    .collect()
            })
            .collect();
        Ok(PreparedSurface {
            name: mesh.name.clone(),
            raw_vertex_count: mesh.positions.len(),
            raw_face_count: mesh.faces.len(),
            weld,
            degenerate_faces,
            duplicate_faces,
            topology,
            raw_face_of_topology_face,
            main_component,
            main_positions,
            main_faces,
            welded_of_main_vertex,
            main_vertex_of_welded,
            raw_face_of_main_face,
            main_face_of_raw,
            main_boundary_loops,
        })
    }

    pub fn main_info(&self) -> &ComponentInfo {
        &self.topology.components[self.main_component]
    }

    /// Per main-surface vertex, the first raw vertex (file order) welded into it.
    pub fn raw_of_main_vertex(&self) -> Vec<u32> {
        self.welded_of_main_vertex
            .iter()
            .map(|&w| self.weld.raw_of_welded[w as usize])
            .collect()
    }

    /// The diagonal of the main surface's bounding box: the scale of every relative tolerance.
    pub fn main_bbox_diagonal(&self) -> f64 {
        let (lo, hi) = crate::mesh::bounding_box(&self.main_positions);
        let d = hi - lo;
        (d.x * d.x + d.y * d.y + d.z * d.z).sqrt()
    }

    /// Main-surface vertex of each raw vertex (`-1` outside the main surface).
    pub fn main_vertex_of_raw(&self) -> Vec<i32> {
        self.weld
            .welded_of_raw
            .iter()
            .map(|&w| self.main_vertex_of_welded[w as usize])
            .collect()
    }

    /// Checks that the main surface can carry the maps: a 2-manifold, consistently oriented,
    /// of known genus; `allow_holes` accepts boundary loops (they are filled for the volume map).
    pub fn require_manifold(&self, allow_holes: bool) -> Result<()> {
        let info = self.main_info();
        let t = &self.topology;
        let in_main = |v: u32| self.main_vertex_of_welded[v as usize] >= 0;
        if let Some(e) = t.non_manifold_edges.iter().find(|e| in_main(e[0])) {
            return Err(CvpError::mesh(
                &self.name,
                format!(
                    "edge ({}, {})",
                    self.weld.raw_of_welded[e[0] as usize], self.weld.raw_of_welded[e[1] as usize]
                ),
                "non-manifold: more than two faces share this edge (file vertex indices)",
            ));
        }
        if let Some(&v) = t.non_manifold_vertices.iter().find(|&&v| in_main(v)) {
            return Err(CvpError::mesh(
                &self.name,
                format!("vertex {}", self.weld.raw_of_welded[v as usize]),
                "non-manifold: the faces around this vertex form more than one fan",
            ));
        }
        if let Some(e) = t.misoriented_edges.iter().find(|e| in_main(e[0])) {
            return Err(CvpError::mesh(
                &self.name,
                format!(
                    "edge ({}, {})",
                    self.weld.raw_of_welded[e[0] as usize], self.weld.raw_of_welded[e[1] as usize]
                ),
                "faces are not consistently oriented across this edge",
            ));
        }
        if !allow_holes && !info.closed {
            return Err(CvpError::mesh(
                &self.name,
                "main surface",
                format!("not closed: {} boundary loop(s)", info.boundary_loops),
            ));
        }
        Ok(())
    }

    /// A closed copy of the main surface: every boundary loop capped (see [`fill_holes`]).
    /// Vertices and faces of the main surface keep their indices; caps come after them.
    pub fn closed_main(&self) -> Result<(Vec<DVec3>, Vec<[u32; 3]>)> {
        self.require_manifold(true)?;
        Ok(fill_holes(
            &self.main_positions,
            &self.main_faces,
            &self.main_boundary_loops,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn welds_a_split_cube_into_a_closed_sphere() {
        // A cube whose faces each own their 4 vertices (24 raw vertices), like a render mesh.
        let corners: Vec<DVec3> = (0..8)
            .map(|i| DVec3::new((i & 1) as f64, ((i >> 1) & 1) as f64, ((i >> 2) & 1) as f64))
            .collect();
        let quads = [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ];
        let mut p = Vec::new();
        let mut f = Vec::new();
        for q in quads {
            let base = p.len() as u32;
            p.extend(q.iter().map(|&c| corners[c]));
            f.push([base, base + 1, base + 2]);
            f.push([base, base + 2, base + 3]);
        }
        let mesh = TriMesh::new("cube", p, f).unwrap();
        let s = PreparedSurface::new(&mesh, DEFAULT_WELD_TOLERANCE, MainComponent::LargestArea)
            .unwrap();
        assert_eq!(s.weld.welded_count(), 8);
        assert_eq!(s.main_faces.len(), 12);
        assert_eq!(s.main_info().genus, Some(0));
        s.require_manifold(false).unwrap();
        // Every raw vertex maps to a main vertex at the same position.
        for (raw, m) in s.main_vertex_of_raw().iter().enumerate() {
            assert_eq!(s.main_positions[*m as usize], mesh.positions[raw]);
        }
    }
}
