"""Coordinate spaces between Blender and the files (pure logic: numpy only, no bpy).

Blender is Z-up; glTF and OBJ are Y-up, and Blender's importers turn them by ``Y_UP_TO_Z_UP``:
the glTF importer into the vertex data and object transforms, the OBJ importer into the object's
rotation (the vertex data stays as the file has it). A *file-from-local* matrix ``K`` takes an
object's vertex data (``Mesh.vertices[i].co``) to its file's coordinates. Right after an import,
``K = inv(A) @ matrix_world``, with ``A`` the importer's axis turn (``Y_UP_TO_Z_UP`` for glTF and
OBJ, the identity for PLY and STL): the add-on records it on the object when it imports, so that
moving, rotating or scaling the object later (unapplied transforms) changes nothing.

A rigged source is different: the glTF importer skins its vertices into the armature's rest pose,
so no matrix takes them back to the file's POSITION space. :class:`SourceMatch` fits the
similarity that takes the armature's bone heads onto the rig's joints (by name) and then matches
vertices by position, which also survives the importer's dropping of unused vertices.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

#: glTF / OBJ (Y-up) → Blender (Z-up): (x, y, z) → (x, −z, y).
Y_UP_TO_Z_UP = np.array(
    [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)
#: File suffixes whose Blender importers turn Y-up into Z-up by default.
Y_UP_SUFFIXES = {".glb", ".gltf", ".obj"}


def import_axes(suffix: str) -> np.ndarray:
    """The axis turn Blender's default importer for a file of this suffix applies."""
    return Y_UP_TO_Z_UP.copy() if suffix.lower() in Y_UP_SUFFIXES else np.eye(4)


def file_from_local(matrix_world: np.ndarray, suffix: str) -> np.ndarray:
    """``K`` for an object as its importer left it: ``inv(axes) @ matrix_world``."""
    return np.linalg.inv(import_axes(suffix)) @ np.asarray(matrix_world, dtype=np.float64)


def transform(m: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, 3) points through a 4×4 affine matrix."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    m = np.asarray(m, dtype=np.float64)
    return p @ m[:3, :3].T + m[:3, 3]


def result_placement(target_world: np.ndarray, target_file_from_local: np.ndarray) -> np.ndarray:
    """The matrix to put in front of every root object imported from a transfer's glTF.

    The glTF holds the target in its file's coordinates and the importer turns them Z-up:
    ``world = Y_UP_TO_Z_UP @ file``; the user's target sits at ``target_world @ inv(K) @ file``.
    The identity for a target that was imported and left alone.
    """
    return (
        np.asarray(target_world, dtype=np.float64)
        @ np.linalg.inv(np.asarray(target_file_from_local, dtype=np.float64))
        @ np.linalg.inv(Y_UP_TO_Z_UP)
    )


def fit_similarity(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, float]:
    """The similarity ``S`` (rotation, uniform scale, translation; no mirror) that best takes the
    points `a` onto `b` in the least-squares sense (Umeyama), and its RMS residual."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 3)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 3)
    if len(a) != len(b) or len(a) < 3:
        raise ValueError(f"a similarity fit needs at least 3 point pairs, got {len(a)} and {len(b)}")
    ca, cb = a.mean(0), b.mean(0)
    da, db = a - ca, b - cb
    var_a = float((da**2).sum()) / len(a)
    if var_a <= 0.0:
        raise ValueError("a similarity fit needs points that are not all at one place")
    u, s, vt = np.linalg.svd(db.T @ da / len(a))
    d = np.ones(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        d[2] = -1.0
    r = u @ np.diag(d) @ vt
    scale = float((s * d).sum()) / var_a
    m = np.eye(4)
    m[:3, :3] = scale * r
    m[:3, 3] = cb - scale * r @ ca
    rms = float(np.sqrt(((transform(m, a) - b) ** 2).sum(1).mean()))
    return m, rms


def nearest(points: np.ndarray, queries: np.ndarray, chunk: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """Index of the nearest of `points` to each query (ties: the lowest index), and the distance."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    q = np.asarray(queries, dtype=np.float64).reshape(-1, 3)
    if len(p) == 0:
        raise ValueError("no points to search")
    idx = np.empty(len(q), dtype=np.int64)
    dist = np.empty(len(q))
    for i in range(0, len(q), chunk):
        d2 = ((q[i : i + chunk, None, :] - p[None, :, :]) ** 2).sum(-1)
        k = np.argmin(d2, axis=1)
        idx[i : i + chunk] = k
        dist[i : i + chunk] = np.sqrt(d2[np.arange(len(k)), k])
    return idx, dist


def bbox_diagonal(points: np.ndarray) -> float:
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return float(np.linalg.norm(p.max(0) - p.min(0))) if len(p) else 0.0


#: A Blender vertex matches a file vertex when they lie this close (× the mesh's bbox diagonal).
MATCH_TOLERANCE = 1e-4


@dataclass(frozen=True)
class Pose:
    """One candidate shape of the rig's vertices and joints, in the rig's skin space."""

    name: str
    vertices: np.ndarray  # (N, 3) raw vertices
    joints: np.ndarray  # (J, 3)


class SourceMatch:
    """Blender's imported source ↔ the rig file's raw vertices.

    ``bone_heads``: each bone's rest head in the armature object's space (``Bone.head_local``);
    ``joint_names``: the rig's joints; ``poses``: the shapes Blender's rest pose may be (the bind
    pose and the scene's default pose: which one depends on the importer's options). The pose
    whose joints the bone heads fit best is used.
    """

    def __init__(
        self, bone_heads: Mapping[str, Sequence[float]], joint_names: Sequence[str], poses: Sequence[Pose]
    ):
        common = [j for j, n in enumerate(joint_names) if n in bone_heads]
        if len(common) < 3:
            raise ValueError(
                f"the armature has {len(common)} bones named like the file's joints; "
                "at least 3 are needed to place it (was it imported from this file?)"
            )
        heads = np.array([bone_heads[joint_names[j]] for j in common], dtype=np.float64)
        best: tuple[float, np.ndarray, Pose] | None = None
        for pose in poses:
            m, rms = fit_similarity(heads, pose.joints[common])
            diag = bbox_diagonal(pose.vertices) or 1.0
            if best is None or rms / diag < best[0]:
                best = (rms / diag, m, pose)
        assert best is not None
        self.fit_residual, self.skin_from_armature, self.pose = best
        self.armature_from_skin = np.linalg.inv(self.skin_from_armature)
        self.diagonal = bbox_diagonal(self.pose.vertices)

    def raw_vertices(self, armature_points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Raw rig vertex nearest to each point (armature space), and the distance relative to
        the rig's bbox diagonal."""
        idx, dist = nearest(self.pose.vertices, transform(self.skin_from_armature, armature_points))
        return idx, dist / (self.diagonal or 1.0)

    def armature_points(self, raw: np.ndarray) -> np.ndarray:
        """Raw rig vertices in the armature object's space (where Blender has them at rest)."""
        return transform(self.armature_from_skin, self.pose.vertices[np.asarray(raw, dtype=np.int64)])


def nearest_corner(corners: np.ndarray, indices: Sequence[int], hit: Sequence[float]) -> int:
    """The vertex of a clicked face nearest to the click: `corners` are the face's vertex
    positions, `indices` their vertex indices, `hit` where the ray met the face."""
    c = np.asarray(corners, dtype=np.float64).reshape(-1, 3)
    if len(c) == 0 or len(c) != len(indices):
        raise ValueError("one position per face vertex")
    return int(indices[int(np.argmin(((c - np.asarray(hit, dtype=np.float64)) ** 2).sum(1)))])
