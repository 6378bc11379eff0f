//! Matching path networks: consistent base domains on two surfaces.
//!
//! Both surfaces get the same network of paths between corresponding features, with the same
//! cyclic order of paths around every feature, so that the two networks cut the surfaces into the
//! same triangles (patches). The construction follows `shared/docs/METHOD.md` §2 and satisfies
//! the Kraevoy–Sheffer rules by design:
//!
//! 1. **Tree phase.** A spanning tree of the features, grown by shortest combined length. Each new
//!    path joins a feature outside the tree to one inside; it enters the tree feature in the same
//!    *sector* (between the same two tree paths) on both meshes. The complement of a tree on a
//!    sphere is one disk, so nothing else can go wrong yet.
//! 2. **Split phase.** Regions with more than three corners are split by diagonals between two
//!    corner occurrences, traced strictly inside the corresponding region on each mesh and entering
//!    each endpoint in the corresponding sector, until every region is a triangle.
//!
//! Which candidate is traced next (the same rules in both phases):
//!
//! - **Geodesic Delaunay first.** Each mesh's geodesic Voronoi cells of the features give its
//!   Delaunay graph. Pairs adjacent on both meshes come before pairs adjacent on one, before the
//!   rest; within a class, by combined geodesic distance. A Delaunay pair's path does not pass by
//!   a third feature, so it cannot end up on different sides of one on the two meshes.
//! - **Stay in the two cells.** A search pays `CELL_PENALTY` (3) times the length of every vertex
//!   outside the Voronoi cells of the path's two features: the path runs where the Delaunay edge
//!   does, on both meshes, whatever their poses.
//! - **Straight, not merely short.** Candidates are traced in batches of `CANDIDATES` (3); the
//!   first (in order) whose paths are at most `STRAIGHT` (1.25) times the features' geodesic distance
//!   on both meshes is taken. A path that must detour to stay consistent is a sign that the pair
//!   sits differently on the two meshes; it is taken only when no straight one is found within
//!   `MAX_BATCHES` (4) batches, and then the least detouring one.
//! - **The target follows the source.** The target's search is guided by the source's path,
//!   carried over by an affine map fitted to the feature pairs near that path (see
//!   `Frames::local_align`), or by a dense first guess of the correspondence when the caller
//!   has one (`SourceImage`: a registration, see `cross_parameterize_guided`).
//!
//! What keeps it fast without changing any choice (each checked to give byte-identical maps):
//! a search stops once the best end slot of every sector its caller wants is settled; traces are
//! kept between steps while nothing they depend on has changed (split phase: the region's
//! corners; tree phase: no new path takes a vertex the trace's searches reached; both dropped
//! after a local split); a tree candidate skips a sector's target search when the source path plus
//! the target's geodesic distance cannot beat the best pair found.
//!
//! Paths run along mesh edges; they own their interior vertices, so two paths never cross or
//! touch, and no path passes through a feature. When a trace finds no way through, the mesh is
//! split locally (a face split where a feature's sector has no edge, spoke splits where the
//! sector's neighbours are taken, and splits of every *chord*: a non-path edge between two taken
//! vertices). After one such round every region's free vertices are connected (a chord-free disk
//! triangulation has a connected free subgraph), so the local split budget is a guard, not a hope.
//!
//! The combinatorial structure ([`Combinatorics`]) is shared; each mesh has its own
//! [`NetworkMesh`] with the geometric realisation.

mod build;
mod candidates;
mod combinatorics;
mod guide;
mod local_splits;
mod network_mesh;
mod trace;

#[cfg(test)]
mod tests;

pub use build::{build_networks, NetworkStats};
pub use combinatorics::{Combinatorics, Corner, Region};
pub use guide::{affine_fit, affine_fit_weighted, Frames, Guide, SourceImage};
pub use local_splits::SPLIT_ROUNDS;
pub use network_mesh::{path_polyline, NetworkMesh};
