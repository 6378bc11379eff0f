"""What the panel asks of cvp_rs, without bpy: loading (cached), the source match, feature
documents in the files' spaces, suggestion, completion and the transfer itself.

The target is handed to cvp_rs as a :class:`cvp_rs.Mesh` built from the Blender object's vertex
data taken to its file's coordinates (``file_from_local``), in Blender's vertex order: a target
vertex index in the panel *is* the Mesh's raw vertex index. The source is always the .glb file
(its skeleton, weights and clips); its Blender vertices are matched to the file's by
:class:`spaces.SourceMatch`.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import spaces
from .pairs import FORMAT, Pair, features_document

_rigs: dict[str, tuple[tuple[int, int], object]] = {}
_lock = threading.Lock()


def load_rig(path: str):
    """``cvp_rs.load_rig``, cached per file (reloaded when the file changes)."""
    import cvp_rs

    p = os.path.abspath(path)
    try:
        st = os.stat(p)
        key = (st.st_mtime_ns, st.st_size)
    except OSError:
        key = (0, 0)
    with _lock:
        hit = _rigs.get(p)
        if hit is not None and hit[0] == key:
            return hit[1]
    rig = cvp_rs.load_rig(p)
    with _lock:
        _rigs[p] = (key, rig)
    return rig


def source_poses(rig) -> list[spaces.Pose]:
    """The bind pose (the file's POSITION data in skin space) and the scene's default pose."""
    from cvp_rs.geometry import forward_kinematics, trs_to_matrix

    rest = (rig.rest_translation, rig.rest_rotation, rig.rest_scale)
    default_joints = forward_kinematics(trs_to_matrix(*rest), rig.joint_parents)[:, :3, 3]
    return [
        spaces.Pose("bind", np.asarray(rig.positions, dtype=np.float64), rig.bind_positions),
        spaces.Pose("default", np.asarray(rig.pose_from_local(*rest), dtype=np.float64), default_joints),
    ]


def default_pose_matrices(
    rig, bone_rest: Mapping[str, np.ndarray], armature_world: np.ndarray
) -> dict[str, np.ndarray]:
    """Per bone, the armature-space matrix (``PoseBone.matrix``) that shows the file's default pose
    (its nodes' stored TRS: what a viewer shows with no clip playing, the panel's *Rest pose*),
    for the armature `rig` as the glTF importer made it (`armature_world` its ``matrix_world``).

    The importer builds each bone's rest matrix (`bone_rest`, ``Bone.matrix_local``) from the bind
    pose (*Guess Original Bind Pose*): ``T · B_j · K_j``, with ``B_j`` the joint's bind transform
    in skin space, ``T`` a similarity and ``K_j`` its turn of the bone. A pose whose skinning
    matrices (skin space) are ``S_j`` shows in Blender as ``P · S_j · T⁻¹`` per bone, ``P`` the
    similarity that puts skin space where the file's scene has it (``inv(armature_world) ·
    Y-up→Z-up · skin_to_world``), so the bone's pose matrix is ``P · S_j · T⁻¹ · rest_j``. ``T``
    is fitted to the bind joint positions and the bones' rest heads. Empty when fewer than 3
    bones match by name."""
    from cvp_rs.geometry import forward_kinematics, trs_to_matrix

    names = [n for n in rig.joint_names if n in bone_rest]
    if len(names) < 3:
        return {}
    index = {n: j for j, n in enumerate(rig.joint_names)}
    heads = np.array([np.asarray(bone_rest[n], dtype=np.float64)[:3, 3] for n in names])
    try:
        t, _ = spaces.fit_similarity(rig.bind_positions[[index[n] for n in names]], heads)
    except ValueError:
        return {}
    p = np.linalg.inv(np.asarray(armature_world, dtype=np.float64)) @ spaces.Y_UP_TO_Z_UP @ rig.skin_to_world
    rest = (rig.rest_translation, rig.rest_rotation, rig.rest_scale)
    skin = forward_kinematics(trs_to_matrix(*rest), rig.joint_parents) @ rig.inverse_bind_matrices
    t_inv = np.linalg.inv(t)
    return {n: p @ skin[index[n]] @ t_inv @ np.asarray(bone_rest[n], dtype=np.float64) for n in names}


def source_match(rig, bone_heads: Mapping[str, Sequence[float]]) -> spaces.SourceMatch:
    try:
        return spaces.SourceMatch(bone_heads, list(rig.joint_names), source_poses(rig))
    except ValueError as e:
        from cvp_rs import ArgumentError

        raise ArgumentError(f"{rig.path}: {e}") from None


def position_space(rig, raw: np.ndarray) -> np.ndarray:
    """Raw source vertices in the file's POSITION space (what a feature file stores)."""
    m = np.linalg.inv(np.asarray(rig.mesh_to_skin, dtype=np.float64))
    return spaces.transform(m, np.asarray(rig.positions, dtype=np.float64)[np.asarray(raw, dtype=np.int64)])


def target_mesh(name: str, positions: np.ndarray, faces: np.ndarray):
    """A :class:`cvp_rs.Mesh` of the Blender target (positions already in the file's space)."""
    import cvp_rs

    positions = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 3)
    faces = np.ascontiguousarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        raise cvp_rs.MeshError(f"{name}: mesh: the object has no faces")
    return cvp_rs.Mesh(
        path=name,
        positions=positions,
        faces=faces,
        vertex_part=np.zeros(len(positions), dtype=np.int64),
        part_names=[name],
    )


@dataclass
class SourceVertices:
    """The Blender side of the source: per pair, the raw rig vertex it stands for."""

    raw: np.ndarray  # (U,) raw rig vertices
    distance: np.ndarray  # (U,) relative to the rig's bbox diagonal


def raw_source_vertices(
    match: spaces.SourceMatch, armature_points: np.ndarray, names: Sequence[str], rig
) -> np.ndarray:
    """Raw rig vertices of Blender source vertices given in armature space; refuses a vertex
    that lies off the file's mesh (an edited or different character)."""
    raw, dist = match.raw_vertices(armature_points)
    bad = np.flatnonzero(dist > spaces.MATCH_TOLERANCE)
    if len(bad):
        from cvp_rs import FeatureError

        i = int(bad[0])
        raise FeatureError(
            f"{rig.path}: pair '{names[i]}': the source vertex lies {dist[i]:.2g} × the bbox diagonal "
            "from every vertex of the file's mesh: the Blender character is not this file's (edited, "
            "or another file)"
        )
    return raw


def index_document(pairs: Sequence[Pair], source_raw: Sequence[int]) -> dict:
    """The pairs as cvp_rs reads them: raw vertex indices on both sides."""
    return {
        "format": FORMAT,
        "pairs": [
            {"name": p.name, "source": int(s), "target": int(p.target_vertex), "added": p.added}
            for p, s in zip(pairs, source_raw)
        ],
    }


def file_document(
    pairs: Sequence[Pair],
    rig,
    source_raw: Sequence[int],
    target_file_positions: np.ndarray,
    source_file: str,
    target_file: str,
    target_coordinates: str = "the file's own coordinates",
) -> dict:
    """The pairs as a ``cvp-features/1`` file: positions in each file's own stored space."""
    src = position_space(rig, np.asarray(source_raw, dtype=np.int64))
    tgt = np.asarray(target_file_positions, dtype=np.float64)[[p.target_vertex for p in pairs]]
    return features_document(
        pairs, src.tolist(), tgt.tolist(), source_file, target_file, target_coordinates=target_coordinates
    )


def write_document(doc: dict, path: str) -> Path:
    import json

    from cvp_rs.atomic import write_atomic

    return write_atomic(path, (json.dumps(doc, indent=1) + "\n").encode())


def read_document(path: str, rig, mesh):
    """A feature file snapped by cvp_rs onto the rig and the Blender target's mesh."""
    import cvp_rs

    return cvp_rs.load_features(path, rig, mesh)


@dataclass
class TransferInputs:
    source_path: str
    target_name: str
    target_positions: np.ndarray  # (N, 3) the target file's coordinates
    target_faces: np.ndarray  # (F, 3)
    document: dict  # index_document of the pairs
    output: str  # the .glb to write
    complete: bool = True
    max_influences: int = 4
    #: What the result shows when no action plays: "target" (as modelled) or "source" (the
    #: source's rest pose); clips play the same (``cvp_rs.transfer``'s ``rest``).
    rest: str = "target"
    #: Re-pose the target's vertices into the source's rest pose as the bind mesh.
    normalize_pose: bool = False
    #: Map a target in another pose a second time in the source's rest pose (``refine_pose``).
    refine_pose: bool = False


@dataclass
class TransferJob:
    """``cvp_rs.transfer`` in a worker thread (the Rust stages release the GIL): poll ``done``,
    read ``messages`` for progress; ``error`` is the one-line message of a failure."""

    inputs: TransferInputs
    messages: list[str] = field(default_factory=list)
    error: str | None = None
    report: dict | None = None
    thread: threading.Thread | None = None

    def start(self) -> TransferJob:
        self.thread = threading.Thread(target=self._run, name="cvp-rs transfer", daemon=True)
        self.thread.start()
        return self

    @property
    def done(self) -> bool:
        return self.thread is not None and not self.thread.is_alive()

    def wait(self, timeout: float | None = None) -> None:
        if self.thread is not None:
            self.thread.join(timeout)

    def _run(self) -> None:
        import cvp_rs

        inp = self.inputs
        try:
            rig = load_rig(inp.source_path)
            mesh = target_mesh(inp.target_name, inp.target_positions, inp.target_faces)
            pairs = cvp_rs.parse_features(inp.document, rig, mesh, f"{inp.target_name} pairs")
            tr = cvp_rs.transfer(
                rig,
                mesh,
                pairs,
                complete=inp.complete,
                max_influences=inp.max_influences,  # type: ignore[arg-type]
                rest=inp.rest,  # type: ignore[arg-type]
                normalize_pose=inp.normalize_pose,
                refine_pose="always" if inp.refine_pose else "never",
                progress=self.messages.append,
            )
            tr.save(inp.output)
            self.report = dict(tr.report)
        except cvp_rs.CvpError as e:
            self.error = str(e)
        except Exception as e:  # a bug: still one line, never a half-built scene
            self.error = f"internal error: {type(e).__name__}: {e}"


def rest_pose_messages(report: Mapping | None) -> tuple[str | None, list[str]]:
    """(the CLI's ``rest pose:`` line, the notes to warn about) of a transfer's report."""
    rp = (report or {}).get("rest_pose")
    if not rp:
        return None, []
    from cvp_rs.cli import rest_pose_line

    return rest_pose_line(rp), list(rp.get("notes", []))


#: The transfer's progress messages that start a stage (``cvp_rs.transfer``'s ``progress``).
STAGES = ("loaded", "completed", "surface map", "joints", "weights")


def progress(messages: Sequence[str]) -> tuple[float, str]:
    """(fraction done, status line) from the transfer's messages so far: 5 % for starting, then
    an equal share per stage seen; 100 % only when the result is in the scene."""
    seen = {st for m in messages for st in STAGES if m.startswith(st)}
    return min(
        0.95, 0.05 + 0.9 * len(seen) / len(STAGES)
    ), f"transfer: {messages[-1] if messages else 'loading'}"


def auto_pairs(
    kind: str, rig, mesh, given_doc: dict | None
) -> tuple[list[tuple[str, int, int, str]], list[str]]:
    """Pairs from ``cvp_rs.suggest_features`` (`kind` "suggest") or ``complete_features``
    ("complete"): (name, raw source vertex, target vertex, reason) of each new pair, and the
    warnings and notes to show."""
    import cvp_rs

    given = (
        cvp_rs.parse_features(given_doc, rig, mesh, f"{mesh.path} pairs")
        if given_doc and given_doc["pairs"]
        else None
    )
    if kind == "suggest":
        fp = (
            cvp_rs.suggest_features(rig, mesh, features=given)
            if given is not None
            else cvp_rs.suggest_features(rig, mesh)
        )
        start = len(given) if given is not None else 0
        reasons = list(fp.reasons) if fp.reasons else ["suggested"] * len(fp)
        why = [f"suggested: {r}" if r else "suggested" for r in reasons]
    elif kind == "complete":
        if given is None:
            raise cvp_rs.ArgumentError(f"{mesh.path}: no pairs to complete: add at least 4")
        fp = cvp_rs.complete_features(rig, mesh, given)
        start = len(given)
        why = list(fp.added) if fp.added else [""] * len(fp)
    else:
        raise ValueError(kind)
    new = [
        (fp.names[i], int(fp.source_vertex[i]), int(fp.target_vertex[i]), why[i] or kind)
        for i in range(start, len(fp))
    ]
    return new, list(fp.warnings) + list(fp.notes)
