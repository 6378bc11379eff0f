"""Typed stubs of the Rust binding ``cvp_rs._core`` (use the façade in ``cvp_rs`` instead)."""

from os import PathLike
from typing import Any, final

import numpy as np
import numpy.typing as npt

__version__: str

class CvpError(Exception): ...
class FileFormatError(CvpError): ...
class MeshError(CvpError): ...
class FeatureError(CvpError): ...
class ArgumentError(CvpError): ...
class InternalError(CvpError): ...

def load_rig(path: str | PathLike[str]) -> dict[str, Any]:
    """Rig arrays: positions (N,3) f64, normals (N,3) f32, uv0/uv1 (N,2) f32, faces (F,3) i64,
    vertex_part (N,) i64, face_part (F,) i64, joints (N,8) u16, weights (N,8) f32, parts, joint_*,
    rest_*, inverse_bind_matrices (J,4,4) f64 row-major, skin_to_world (4,4), mesh_to_skin (4,4),
    clips."""

def load_gltf_mesh(path: str | PathLike[str]) -> dict[str, Any]:
    """positions (N,3) f64, faces (F,3) i64, vertex_part (N,) i64, part_names list[str]."""

def load_text_mesh(path: str | PathLike[str], kind: str) -> dict[str, Any]:
    """OBJ (kind="obj") or OFF (kind="off"): positions (N,3) f64, faces (F,3) i64, file order."""

def prepare_surface(
    name: str,
    positions: npt.NDArray[np.float64],
    faces: npt.NDArray[np.int64],
    weld_tolerance: float = 1e-6,
    main_component: int | None = None,
) -> dict[str, Any]:
    """Weld maps, components, boundary loops, non-manifold items and the main surface."""

def require_manifold(
    name: str,
    positions: npt.NDArray[np.float64],
    faces: npt.NDArray[np.int64],
    allow_holes: bool,
    weld_tolerance: float = 1e-6,
    main_component: int | None = None,
) -> None:
    """Raises MeshError unless the main surface is an oriented 2-manifold (closed unless allow_holes)."""

def mvc_weights(
    vertices: npt.NDArray[np.float64],
    faces: npt.NDArray[np.int64],
    points: npt.NDArray[np.float64],
) -> npt.NDArray[np.float64]:
    """(P, V) mean value coordinates of points (P,3) w.r.t. the closed cage (V,3)/(F,3)."""

def mvc_interpolate(
    vertices: npt.NDArray[np.float64],
    faces: npt.NDArray[np.int64],
    points: npt.NDArray[np.float64],
    values: npt.NDArray[np.float64],
) -> npt.NDArray[np.float64]:
    """(P, D) Σ λ_i(x) values_i for values (V, D), without forming the weight matrix."""

class MvcCage:
    """A checked closed cage kept across calls (cvp_core::mvc::Cage)."""

    def __init__(self, vertices: npt.NDArray[np.float64], faces: npt.NDArray[np.int64]) -> None: ...
    @property
    def vertex_count(self) -> int: ...
    @property
    def face_count(self) -> int: ...
    def weights(self, points: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """(P, V) mean value coordinates of points (P,3)."""
    def interpolate(
        self, points: npt.NDArray[np.float64], values: npt.NDArray[np.float64]
    ) -> npt.NDArray[np.float64]:
        """(P, D) Σ λ_i(x) values_i for values (V, D)."""
    def map_points(
        self,
        cage_images: npt.NDArray[np.float64],
        points: npt.NDArray[np.float64],
        target_vertices: npt.NDArray[np.float64],
        target_faces: npt.NDArray[np.int64],
    ) -> dict[str, Any]:
        """positions (P,3), inside (P,) bool, distance (P,) through this cage."""

def volume_map(
    cage_vertices: npt.NDArray[np.float64],
    cage_faces: npt.NDArray[np.int64],
    cage_images: npt.NDArray[np.float64],
    points: npt.NDArray[np.float64],
    target_vertices: npt.NDArray[np.float64],
    target_faces: npt.NDArray[np.int64],
) -> dict[str, Any]:
    """positions (P,3) f64 mapped through the cage, inside (P,) bool, distance (P,) f64 to the target."""

def smooth_over_edges(
    values: npt.NDArray[np.float64], edges: npt.NDArray[np.int64], iterations: int
) -> npt.NDArray[np.float64]:
    """(N, D) values after `iterations` low-pass steps over the undirected edges (E, 2)."""

def local_closest_points(
    positions: npt.NDArray[np.float64],
    faces: npt.NDArray[np.int64],
    start_face: npt.NDArray[np.int64],
    start_point: npt.NDArray[np.float64],
    queries: npt.NDArray[np.float64],
    radius: float,
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
    """(face (N,), bary (N,3)): per query, the closest point found by a best-first walk from
    start_face over faces within `radius` of start_point (see cvp_core::refine)."""

def reproject_map(
    frm: npt.NDArray[np.float64],
    frm_faces: npt.NDArray[np.int64],
    onto: npt.NDArray[np.float64],
    onto_faces: npt.NDArray[np.int64],
    face: npt.NDArray[np.int64],
    bary: npt.NDArray[np.float64],
    fixed: npt.NDArray[np.bool_],
    rounds: int,
    smoothing: int,
    radius: float,
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """(face (N,), bary (N,3), largest move per round (rounds,)): the images of frm's vertices
    on onto after `rounds` rounds of affine fit, smoothed residual and local re-projection
    within `radius` (absolute); `fixed` vertices keep their images (see cvp_core::refine)."""

@final
class PreparedSurface:
    """A surface welded and analysed by :func:`prepare_surface` (its ``"prepared"`` entry),
    kept on the Rust side for :func:`cross_parameterize`."""

def cross_parameterize(
    source: PreparedSurface,
    target: PreparedSurface,
    source_features: npt.NDArray[np.int64],
    target_features: npt.NDArray[np.int64],
    names: list[str],
    min_working_vertices: int = 1500,
    max_subdivisions: int = 3,
    smoothing_iterations: int = 0,
    base_shape: str = "equilateral",
    refinement_rounds: int = 4,
) -> dict[str, Any]:
    """base_triangles, path_ends, source/target paths and patches, target_to_source and
    source_to_target ({face, bary}), stats."""

# --- register (cvp_core::register): landmark-constrained non-rigid registration ---------------

def register(
    source: PreparedSurface,
    target: PreparedSurface,
    source_features: npt.NDArray[np.int64],
    target_features: npt.NDArray[np.int64],
    stiffness: list[float] | None = None,
    steps_per_stage: int | None = None,
    landmark_weight: float | None = None,
    backward_weight: float | None = None,
    backward_samples: int | None = None,
    min_normal_cos: float | None = None,
    max_distance_start: float | None = None,
    max_distance_end: float | None = None,
    gamma: float | None = None,
    convergence: float | None = None,
    max_anisotropy: float | None = None,
) -> dict[str, Any]:
    """positions (N_main, 3): the source's main vertices registered onto the target (target
    coordinates); target_face (N_main,) / bary (N_main, 3): their closest points on the target's
    main surface (main faces); stats. Options left at None take RegistrationOptions::default()."""
