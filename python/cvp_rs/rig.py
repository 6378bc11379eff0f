"""Rigged characters (glTF) and static meshes (OBJ, PLY, STL, OFF, glTF)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from . import _core
from .errors import FileFormatError, MeshError
from .geometry import forward_kinematics, linear_blend_skinning, matrix_to_trs, trs_to_matrix
from .surface import DEFAULT_WELD_TOLERANCE, Surface

if TYPE_CHECKING:
    from ._core import _RigDict

GLTF_SUFFIXES = {".glb", ".gltf"}
MESH_SUFFIXES = {".obj", ".ply", ".stl", ".off"}


@dataclass(frozen=True)
class Channel:
    node: int
    joint: int  # -1 when the node is not a joint
    path: Literal["translation", "rotation", "scale", "weights"]
    interpolation: Literal["LINEAR", "STEP", "CUBICSPLINE"]
    times: np.ndarray
    values: np.ndarray  # (keys × (3 if CUBICSPLINE else 1), width)


@dataclass(frozen=True)
class Clip:
    name: str
    duration: float
    channels: list[Channel]


@dataclass(frozen=True)
class Part:
    name: str
    node: int
    mesh: int
    primitive: int
    material: int
    binding: Literal["skinned", "rigid"]
    skin: int
    rigid_joint: int
    vertex_start: int
    vertex_count: int
    face_start: int
    face_count: int
    has_normals: bool
    uv_sets: int
    morph_targets: int


class _HasSurface:
    path: str
    positions: np.ndarray
    faces: np.ndarray

    def surface(
        self, weld_tolerance: float = DEFAULT_WELD_TOLERANCE, main_component: int | None = None
    ) -> Surface:
        """The welded, analysed main surface (computed once per arguments, then cached; again
        after unpickling, which drops the Rust-side half)."""
        cache = self.__dict__.setdefault("_surfaces", {})  # frozen dataclass: no setattr
        key = (float(weld_tolerance), main_component)
        if key not in cache or cache[key].prepared is None:
            cache[key] = Surface.from_arrays(
                os.path.basename(self.path), self.positions, self.faces, weld_tolerance, main_component
            )
        return cache[key]


@dataclass(frozen=True, eq=False)
class Rig(_HasSurface):
    """A rigged, animated character loaded by :func:`load_rig`.

    Geometry is in *skin space*: the frame of the skinned meshes' POSITION data, where joint j's
    bind transform is ``inv(inverse_bind_matrices[j])``. Vertices of all skinned primitives (and of
    rigid meshes parented to joints) are concatenated in node order; ``vertex_part`` says which
    part each came from. ``joints``/``weights`` hold up to 8 influences (sets 0 and 1).
    """

    path: str
    positions: np.ndarray
    normals: np.ndarray
    uv0: np.ndarray
    uv1: np.ndarray
    faces: np.ndarray
    vertex_part: np.ndarray
    face_part: np.ndarray
    parts: list[Part]
    joints: np.ndarray
    weights: np.ndarray
    influence_sets: int
    joint_names: list[str]
    joint_nodes: np.ndarray
    joint_parents: np.ndarray
    rest_translation: np.ndarray
    rest_rotation: np.ndarray
    rest_scale: np.ndarray
    inverse_bind_matrices: np.ndarray
    skin_to_world: np.ndarray
    # The file's POSITION space → skin space (identity unless the IBMs were written against the
    # skinned mesh node's own world frame; feature files give source positions in POSITION space).
    mesh_to_skin: np.ndarray
    material_names: list[str]
    clips: list[Clip] = field(repr=False)

    @property
    def joint_count(self) -> int:
        return len(self.joint_names)

    @property
    def bind_matrices(self) -> np.ndarray:
        """(J, 4, 4) joint bind transforms in skin space: the inverses of the IBMs."""
        return np.linalg.inv(self.inverse_bind_matrices)

    @property
    def bind_positions(self) -> np.ndarray:
        """(J, 3) joint positions at bind, in skin space."""
        return self.bind_matrices[:, :3, 3]

    def to_world(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) skin-space points (positions, bind or posed) in scene world coordinates."""
        m = self.skin_to_world
        return np.asarray(points, dtype=np.float64) @ m[:3, :3].T + m[:3, 3]

    def bind_local_trs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Local TRS of every joint at the bind pose, derived from the IBMs.

        For a joint with joint parent p: ``IBM_p · IBM_j⁻¹``; for a root: ``IBM_j⁻¹`` (relative to
        skin space). These differ from ``rest_*`` (the scene's stored pose) in most real files.
        """
        bind = self.bind_matrices
        local = np.empty_like(bind)
        for j, p in enumerate(self.joint_parents):
            local[j] = bind[j] if p < 0 else self.inverse_bind_matrices[p] @ bind[j]
        return matrix_to_trs(local)

    def skin(self, joint_matrices: np.ndarray) -> np.ndarray:
        """Linear blend skinning of ``positions`` with (J, 4, 4) joint matrices in skin space."""
        return linear_blend_skinning(
            self.positions, self.joints, self.weights, joint_matrices, self.inverse_bind_matrices
        )

    def pose_from_local(self, t: np.ndarray, r: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Skinned positions for local joint TRS (roots relative to skin space)."""
        return self.skin(forward_kinematics(trs_to_matrix(t, r, s), self.joint_parents))

    @classmethod
    def _from_dict(cls, d: _RigDict) -> Rig:
        # Field by field (not **d) so that mypy checks the binding's keys against the fields.
        return cls(
            path=d["path"],
            positions=d["positions"],
            normals=d["normals"],
            uv0=d["uv0"],
            uv1=d["uv1"],
            faces=d["faces"],
            vertex_part=d["vertex_part"],
            face_part=d["face_part"],
            parts=[Part(**p) for p in d["parts"]],
            joints=d["joints"],
            weights=d["weights"],
            influence_sets=d["influence_sets"],
            joint_names=d["joint_names"],
            joint_nodes=d["joint_nodes"],
            joint_parents=d["joint_parents"],
            rest_translation=d["rest_translation"],
            rest_rotation=d["rest_rotation"],
            rest_scale=d["rest_scale"],
            inverse_bind_matrices=d["inverse_bind_matrices"],
            skin_to_world=d["skin_to_world"],
            mesh_to_skin=d["mesh_to_skin"],
            material_names=d["material_names"],
            clips=[
                Clip(c["name"], float(c["duration"]), [Channel(**ch) for ch in c["channels"]])
                for c in d["clips"]
            ],
        )


@dataclass(frozen=True, eq=False)
class Mesh(_HasSurface):
    """A static triangle mesh in its file's own coordinates and vertex order (nothing merged)."""

    path: str
    positions: np.ndarray
    faces: np.ndarray
    vertex_part: np.ndarray
    part_names: list[str]


def _check_path(path: str | os.PathLike[str]) -> Path:
    p = Path(path)
    if not p.is_file():
        raise FileFormatError(
            f"{p}: cannot read: no such file" if not p.exists() else f"{p}: cannot read: not a file"
        )
    return p


def load_rig(path: str | os.PathLike[str]) -> Rig:
    """Loads a rigged glTF 2.0 character (.glb, or .gltf with external or data-URI buffers).

    Raises :class:`FileFormatError` naming the file and item for unreadable or malformed input.
    """
    p = _check_path(path)
    if p.suffix.lower() not in GLTF_SUFFIXES:
        raise FileFormatError(f"{p}: a rig must be a glTF 2.0 file (.glb or .gltf), not '{p.suffix}'")
    return Rig._from_dict(_core.load_rig(str(p)))


def load_mesh(path: str | os.PathLike[str]) -> Mesh:
    """Loads a static target mesh from OBJ, PLY, STL, OFF or glTF, vertex order as in the file.

    glTF meshes come in their scene's world coordinates; a rigged glTF gives its bind-pose surface
    (skin space, as :func:`load_rig`).
    """
    p = _check_path(path)
    suffix = p.suffix.lower()
    if suffix in GLTF_SUFFIXES:
        g = _core.load_gltf_mesh(str(p))
        return Mesh(path=str(p), **g)
    if suffix not in MESH_SUFFIXES:
        raise FileFormatError(
            f"{p}: unsupported mesh format '{suffix}' (supported: .obj .ply .stl .off .glb .gltf)"
        )
    if suffix in {".obj", ".off"}:
        t = _core.load_text_mesh(str(p), "obj" if suffix == ".obj" else "off")
        vertices, faces = t["positions"], t["faces"]
    else:
        vertices, faces = _load_with_trimesh(p, suffix)
    if len(vertices) == 0 or len(faces) == 0:
        raise MeshError(f"{p}: mesh: the file has no triangle faces")
    bad = np.flatnonzero(~np.isfinite(vertices).all(axis=1))
    if len(bad):
        raise MeshError(f"{p}: vertex {bad[0]}: position {vertices[bad[0]].tolist()} is not finite")
    out = np.flatnonzero((faces < 0).any(axis=1) | (faces >= len(vertices)).any(axis=1))
    if len(out):
        raise MeshError(f"{p}: face {out[0]}: vertex index out of range ({len(vertices)} vertices)")
    return Mesh(
        path=str(p),
        positions=vertices,
        faces=faces,
        vertex_part=np.zeros(len(vertices), dtype=np.int64),
        part_names=[p.stem],
    )


def _load_with_trimesh(p: Path, suffix: str) -> tuple[np.ndarray, np.ndarray]:
    """PLY and STL through trimesh, without processing (no merging, no reordering)."""
    import trimesh

    try:
        m = trimesh.load(str(p), process=False, maintain_order=True, force="mesh", skip_materials=True)
    except Exception as e:  # trimesh raises many types for malformed files
        raise FileFormatError(f"{p}: cannot parse as {suffix[1:].upper()}: {type(e).__name__}: {e}") from None
    vertices = np.asarray(getattr(m, "vertices", np.zeros((0, 3))), dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(getattr(m, "faces", np.zeros((0, 3))), dtype=np.int64)
    if faces.size and (faces.ndim != 2 or faces.shape[1] != 3):
        raise MeshError(f"{p}: faces: expected triangles, got array of shape {faces.shape}")
    return vertices, faces.reshape(-1, 3)


def load_any(path_or_obj: str | os.PathLike[str] | Rig | Mesh, prefer_rig: bool) -> Rig | Mesh:
    """A loaded object as is; a path as a Rig (glTF with a skin, when ``prefer_rig``) or a Mesh."""
    if isinstance(path_or_obj, (Rig, Mesh)):
        return path_or_obj
    p = Path(path_or_obj)
    if prefer_rig and p.suffix.lower() in GLTF_SUFFIXES:
        return load_rig(p)
    return load_mesh(p)
