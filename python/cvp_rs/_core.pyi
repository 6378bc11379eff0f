"""Typed stubs of the Rust binding ``cvp_rs._core`` (use the façade in ``cvp_rs`` instead).

Checked against the built module by ``python -m mypy.stubtest cvp_rs._core`` (in .ci/run). The
``_...`` TypedDicts exist only here: they name the keys of the plain dicts the binding returns.
Defaults the binding takes from Rust constants show as ``...`` (PyO3 cannot print them).
"""

from collections.abc import Sequence
from os import PathLike
from typing import Literal, TypedDict, final

import numpy as np
import numpy.typing as npt

from .results import CrossStats, ProposedPair, RegistrationStats

# In registration order (PyO3 builds the runtime __all__ as items are added).
__all__ = [
    "CvpError",
    "FileFormatError",
    "MeshError",
    "FeatureError",
    "ArgumentError",
    "InternalError",
    "load_rig",
    "load_gltf_mesh",
    "load_text_mesh",
    "prepare_surface",
    "PreparedSurface",
    "require_manifold",
    "cross_parameterize",
    "register",
    "complete_features",
    "mirror_check",
    "snap_feature_pairs",
    "transfer",
    "build_envelope",
    "closest_points",
    "decimate",
    "lowest_pass",
    "ClosestPointMesh",
    "smooth_over_edges",
    "reproject_map",
    "MvcCage",
    "local_closest_points",
    "mvc_weights",
    "mvc_interpolate",
    "volume_map",
    "surface_cage",
    "__version__",
]

__version__: str

class CvpError(Exception): ...
class FileFormatError(CvpError): ...
class MeshError(CvpError): ...
class FeatureError(CvpError): ...
class ArgumentError(CvpError): ...
class InternalError(CvpError): ...

_F64 = npt.NDArray[np.float64]
_F32 = npt.NDArray[np.float32]
_I64 = npt.NDArray[np.int64]
_U16 = npt.NDArray[np.uint16]
_Bool = npt.NDArray[np.bool_]

class _PartDict(TypedDict):
    name: str
    node: int
    mesh: int
    primitive: int
    material: int  # -1 without a material
    binding: Literal["skinned", "rigid"]
    skin: int  # -1 when rigid
    rigid_joint: int  # -1 when skinned
    vertex_start: int
    vertex_count: int
    face_start: int
    face_count: int
    has_normals: bool
    uv_sets: int
    morph_targets: int

class _ChannelDict(TypedDict):
    node: int
    joint: int  # -1 when the node is not a joint
    path: Literal["translation", "rotation", "scale", "weights"]
    interpolation: Literal["LINEAR", "STEP", "CUBICSPLINE"]
    times: _F32
    values: _F32  # (keys × (3 if CUBICSPLINE else 1), width)

class _ClipDict(TypedDict):
    name: str
    duration: float
    channels: list[_ChannelDict]

class _RigDict(TypedDict):
    path: str
    positions: _F64  # (N, 3)
    normals: _F32  # (N, 3)
    uv0: _F32  # (N, 2)
    uv1: _F32  # (N, 2)
    faces: _I64  # (F, 3)
    vertex_part: _I64  # (N,)
    face_part: _I64  # (F,)
    joints: _U16  # (N, 8)
    weights: _F32  # (N, 8)
    influence_sets: int
    parts: list[_PartDict]
    joint_names: list[str]
    joint_nodes: _I64  # (J,)
    joint_parents: _I64  # (J,), -1 for roots
    rest_translation: _F64  # (J, 3)
    rest_rotation: _F64  # (J, 4) x, y, z, w
    rest_scale: _F64  # (J, 3)
    inverse_bind_matrices: _F64  # (J, 4, 4) row-major
    skin_to_world: _F64  # (4, 4)
    mesh_to_skin: _F64  # (4, 4)
    material_names: list[str]
    clips: list[_ClipDict]

class _GltfMeshDict(TypedDict):
    positions: _F64  # (N, 3)
    faces: _I64  # (F, 3)
    vertex_part: _I64  # (N,)
    part_names: list[str]

class _TextMeshDict(TypedDict):
    positions: _F64  # (N, 3)
    faces: _I64  # (F, 3)

class _ComponentDict(TypedDict):
    faces: int
    vertices: int
    edges: int
    boundary_loops: int
    euler_characteristic: int
    genus: int | None
    area: float
    closed: bool
    manifold: bool
    consistently_oriented: bool

class _PreparedSurfaceDict(TypedDict):
    prepared: PreparedSurface
    welded_of_raw: _I64
    raw_of_welded: _I64
    degenerate_faces: _I64
    duplicate_faces: _I64
    components: list[_ComponentDict]
    component_of_face: _I64
    boundary_loops: list[list[int]]
    non_manifold_edges: _I64  # (E, 2)
    non_manifold_vertices: _I64
    misoriented_edges: _I64  # (E, 2)
    main_component: int
    main_positions: _F64
    main_faces: _I64
    main_vertex_of_raw: _I64
    raw_of_main_vertex: _I64
    main_face_of_raw: _I64
    raw_face_of_main_face: _I64
    closed_positions: _F64 | None  # None when the main surface cannot be closed
    closed_faces: _I64 | None

class _VolumeMapDict(TypedDict):
    positions: _F64  # (P, 3)
    inside: _Bool  # (P,)
    distance: _F64  # (P,)

class _SurfacePointsDict(TypedDict):
    face: _I64  # (N,), -1 off the main surface
    bary: _F64  # (N, 3)

class _CrossParamDict(TypedDict):
    base_triangles: _I64  # (T, 3) feature indices
    path_ends: _I64  # (P, 2) feature indices
    source_paths: list[_F64]  # (k, 3) polylines
    target_paths: list[_F64]
    source_patch: _I64  # (F_source,)
    target_patch: _I64  # (F_target,)
    target_to_source: _SurfacePointsDict
    source_to_target: _SurfacePointsDict
    stats: CrossStats

class _FeatureSnapDict(TypedDict):
    source_vertex: _I64
    source_main: _I64
    source_snap_distance: _F64
    target_vertex: _I64
    target_main: _I64
    target_snap_distance: _F64

class _TransferDict(TypedDict):
    armature: _F64  # (4, 4) row-major
    joints: _F64  # (J, 3)
    joint_inside: _Bool  # (J,)
    joint_distance: _F64  # (J,)
    joints_moved_inside: _I64  # joints moved back inside the target, ascending
    bind: _F64  # (J, 4, 4) row-major
    rest_correction: _F64  # (J, 4) xyzw quaternions, armature frame
    rest_correction_kind: list[str]  # (J,) bone | bone_no_ring | ring | parent
    rest_correction_ring: _I64  # (J,) ring vertices read
    weight_joints: _U16  # (N + S, max_influences)
    weights: _F32  # (N + S, max_influences)
    uv: _F32 | None  # (N + S, 2)
    faces: _I64  # (F, 3)
    vertex_of_output: _I64  # (N + S,)
    uv_seam_vertices_split: int
    vertices_off_main_surface: int

class _EnvelopeDict(TypedDict):
    positions: _F64  # (V, 3)
    faces: _I64  # (F, 3)
    voxel_size: float
    max_distance_to_parts: float
    mean_distance_to_parts: float
    max_distance_from_parts: float
    voxels_inside: int
    voxels_left_out: int

def build_envelope(
    positions: _F64,
    faces: _I64,
    resolution: int = 96,
    closing_voxels: float = 1.0,
    smoothing_iterations: int = 12,
) -> _EnvelopeDict:
    """One closed, manifold genus-0 envelope around every face (cvp_core::mesh::envelope)."""

def decimate(
    positions: _F64, faces: _I64, target_vertices: int, locked: _I64, mesh: str
) -> tuple[_I64, _I64]:
    """(kept input vertices, faces over them): half-edge-collapse decimation (cvp_core::mesh::decimate)."""

def lowest_pass(height: _F64, faces: _I64, a: int, b: int, mesh: str) -> int:
    """The vertex at which `a` and `b` first connect in the sublevel sets of `height`, -1 if
    never (cvp_core::mesh::sublevel::lowest_pass)."""

def closest_points(points: _F64, positions: _F64, faces: _I64) -> tuple[_I64, _F64, _F64]:
    """(face, bary (N, 3), distance) of the closest point of the mesh to every point."""

@final
class ClosestPointMesh:
    """A mesh kept for many closest-point queries (its BVH built once)."""

    def __new__(cls, positions: _F64, faces: _I64) -> ClosestPointMesh: ...
    def query(self, points: _F64) -> tuple[_I64, _F64, _F64]:
        """(face, bary (N, 3), distance) of the closest point to every point."""

def load_rig(path: str | PathLike[str]) -> _RigDict:
    """Rig arrays (see ``cvp_rs.Rig``)."""

def load_gltf_mesh(path: str | PathLike[str]) -> _GltfMeshDict:
    """Every triangle mesh of a glTF file as one static mesh."""

def load_text_mesh(path: str | PathLike[str], kind: Literal["obj", "off"]) -> _TextMeshDict:
    """OBJ or OFF in file order (any other ``kind`` reads OFF)."""

@final
class PreparedSurface:
    """A surface welded and analysed by :func:`prepare_surface` (its ``"prepared"`` entry),
    kept on the Rust side for :func:`cross_parameterize`, :func:`snap_feature_pairs` and
    :func:`transfer`. Not constructible from Python."""

def prepare_surface(
    name: str,
    positions: _F64,
    faces: _I64,
    weld_tolerance: float = ...,  # cvp_core::mesh::DEFAULT_WELD_TOLERANCE (1e-6)
    main_component: int | None = None,
) -> _PreparedSurfaceDict:
    """Weld maps, components, boundary loops, non-manifold items and the main surface."""

def require_manifold(
    name: str,
    positions: _F64,
    faces: _I64,
    allow_holes: bool,
    weld_tolerance: float = ...,  # cvp_core::mesh::DEFAULT_WELD_TOLERANCE (1e-6)
    main_component: int | None = None,
) -> None:
    """Raises MeshError unless the main surface is an oriented 2-manifold (closed unless allow_holes)."""

def cross_parameterize(
    source: PreparedSurface,
    target: PreparedSurface,
    source_features: _I64,
    target_features: _I64,
    names: list[str],
    min_working_vertices: int = 1500,
    max_subdivisions: int = 3,
    migration_smoothing_sweeps: int = 0,
    base_shape: Literal["equilateral", "path_lengths"] = "equilateral",
    split_rounds: int = ...,  # cvp_core::cross::path_network::SPLIT_ROUNDS (4)
    reproject_rounds: int = 6,
    reproject_lowpass_steps: int = 5,
    reproject_radius: float = 0.03,
    guide: _F64 | None = None,
) -> _CrossParamDict:
    """Cross-parameterizes two prepared surfaces given matching main-surface feature vertices."""

class _CompletionDict(TypedDict):
    added: list[ProposedPair]
    skipped: list[ProposedPair]
    registered: _F64
    registration_stats: dict[str, float | bool]

def complete_features(
    source: PreparedSurface,
    target: PreparedSurface,
    source_features: _I64,
    target_features: _I64,
    names: list[str],
    joint_names: list[str],
    parents: list[int],
    joint_positions: _F64,
    joints: npt.NDArray[np.uint16],
    weights: npt.NDArray[np.float32],
    spacing: float = 0.05,
    max_distance: float = 0.03,
    min_bone: float = 0.03,
) -> _CompletionDict:
    """Registers the source onto the target through the given pairs (default options), then
    completes the pairs from the source's skeleton (`cvp_core::complete::register_and_complete`;
    the skeleton from `SourceSkeleton::from_skinning`: raw `joints`/`weights` (N, 8)).
    Returns `added` and `skipped` (dicts: name, kind, joint, source and target main vertices,
    reason), `registered` (the source's main vertices on the target) and `registration_stats`."""

def mirror_check(source: _F64, target: _F64) -> tuple[bool, float]:
    """`cvp_core::complete::mirror_check`: (mirrored, ratio) of matching source and target points."""

def snap_feature_pairs(
    file: str,
    names: list[str],
    source: PreparedSurface,
    source_endpoints: Sequence[int | Sequence[float]],
    source_to_surface: _F64,
    target: PreparedSurface,
    target_endpoints: Sequence[int | Sequence[float]],
    target_to_surface: _F64,
) -> _FeatureSnapDict:
    """Checks the pairs and snaps them onto the two main surfaces. An endpoint is a raw vertex
    index or an (x, y, z) position (source positions through the (4, 4) `source_to_surface`)."""

def transfer(
    source_positions: _F64,
    source_faces: _I64,
    joints: _U16,
    weights: _F32,
    inverse_bind_matrices: _F64,
    uv0: _F32 | None,
    source_surface: PreparedSurface,
    target_positions: _F64,
    target_faces: _I64,
    target_surface: PreparedSurface,
    source_features: _I64,
    target_features: _I64,
    t2s_face: _I64,
    t2s_bary: _F64,
    s2t_face: _I64,
    s2t_bary: _F64,
    max_influences: int = 4,
    *,
    joint_parents: _I64,
    rest_correction: bool = True,
) -> _TransferDict:
    """Transfers joints, weights and UVs, with each joint's rest-pose correction; plain arrays in
    and out."""

def mvc_weights(vertices: _F64, faces: _I64, points: _F64) -> _F64:
    """(P, V) mean value coordinates of points (P,3) w.r.t. the closed cage (V,3)/(F,3)."""

def mvc_interpolate(vertices: _F64, faces: _I64, points: _F64, values: _F64) -> _F64:
    """(P, D) Σ λ_i(x) values_i for values (V, D), without forming the weight matrix."""

@final
class MvcCage:
    """A checked closed cage kept across calls (cvp_core::volume::Cage)."""

    def __new__(cls, vertices: _F64, faces: _I64) -> MvcCage: ...
    @property
    def vertex_count(self) -> int: ...
    @property
    def face_count(self) -> int: ...
    def weights(self, points: _F64) -> _F64:
        """(P, V) mean value coordinates of points (P,3)."""
    def interpolate(self, points: _F64, values: _F64) -> _F64:
        """(P, D) Σ λ_i(x) values_i for values (V, D)."""
    def map_points(
        self, cage_images: _F64, points: _F64, target_vertices: _F64, target_faces: _I64
    ) -> _VolumeMapDict:
        """The volume map through this cage."""

def volume_map(
    cage_vertices: _F64,
    cage_faces: _I64,
    cage_images: _F64,
    points: _F64,
    target_vertices: _F64,
    target_faces: _I64,
) -> _VolumeMapDict:
    """Points mapped through the cage and located on the target."""

def surface_cage(surface: PreparedSurface, main_images: _F64) -> tuple[_F64, _I64, _F64]:
    """(vertices, faces, images) of the surface's closed main surface: main vertex m goes to
    main_images[m], each cap centre to the mean image of its hole's rim."""

def smooth_over_edges(values: _F64, edges: _I64, iterations: int) -> _F64:
    """(N, D) values after `iterations` low-pass steps over the undirected edges (E, 2)."""

def local_closest_points(
    positions: _F64,
    faces: _I64,
    start_face: _I64,
    start_point: _F64,
    queries: _F64,
    radius: float,
) -> tuple[_I64, _F64]:
    """(face (N,), bary (N,3)): per query, the closest point found by a best-first walk from
    start_face over faces within `radius` of start_point (see cvp_core::cross::reproject)."""

def reproject_map(
    frm: _F64,
    frm_faces: _I64,
    onto: _F64,
    onto_faces: _I64,
    face: _I64,
    bary: _F64,
    fixed: _Bool,
    rounds: int,
    smoothing: int,
    radius: float,
) -> tuple[_I64, _F64, _F64]:
    """(face (N,), bary (N,3), largest move per round (rounds,)): the images of frm's vertices
    on onto after `rounds` rounds of affine fit, smoothed residual and local re-projection
    within `radius` (absolute); `fixed` vertices keep their images (see cvp_core::cross::reproject)."""

# --- register (cvp_core::register): landmark-constrained non-rigid registration ---------------

class _RegistrationDict(TypedDict):
    positions: _F64
    target_face: _I64
    bary: _F64
    stats: RegistrationStats

def register(
    source: PreparedSurface,
    target: PreparedSurface,
    source_features: _I64,
    target_features: _I64,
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
) -> _RegistrationDict:
    """positions (N_main, 3): the source's main vertices registered onto the target (target
    coordinates); target_face (N_main,) / bary (N_main, 3): their closest points on the target's
    main surface (main faces); stats. Options left at None take RegistrationOptions::default()."""
