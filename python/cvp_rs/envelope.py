"""Characters made of pieces: one envelope for the maps, and rules for the parts off it.

When no single component stands for the character (GDQuest's mannequin is 59 pieces, the robot
63), the maps run on an *envelope*: one closed, manifold genus-0 surface wrapped around all the
pieces (``cvp_core::mesh::envelope``: a voxel closing grown as a ball, then smoothed). A pieced
source gives the envelope its weights and UVs from the closest point of its pieces; a pieced
target takes weights and UVs back from the closest point of its envelope, each piece by its rule.

Parts rules (:data:`PARTS_RULES`) for every target vertex off the surface the maps ran on:

- ``"nearest"``: the weights of the closest point of that surface (smooth skinning; a sleeve,
  a limb segment);
- ``"rigid"``: the whole part follows one joint, the dominant one of the weights its vertices
  would get by ``nearest`` (summed), so it never stretches (eyes, teeth, a robot's plates);
- ``"auto"`` (the default) picks per part: ``rigid`` for a part whose bounding-box diagonal is
  under :data:`RIGID_PART_SIZE` of the character's or whose centre lies inside the main surface
  (enclosed: eyes, teeth, a tongue), else ``nearest``.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, overload

import numpy as np

from . import _core
from .errors import ArgumentError, FeatureError
from .results import EnvelopeSummary, PartRule
from .rig import Mesh, Part, Rig

#: When the largest component's bounding box spans less than this share of the whole character's
#: along some axis, or holds less than :data:`MIN_MAIN_AREA` of its area, an envelope is used.
MIN_MAIN_EXTENT = 0.8
MIN_MAIN_AREA = 0.35
#: ``auto`` parts rule: parts smaller than this share of the character's bbox diagonal are rigid.
RIGID_PART_SIZE = 0.12
#: Feature positions must lie this close (share of the bbox diagonal) to a vertex of some piece.
SNAP_TOLERANCE = 0.01

EnvelopeMode = Literal["auto", "always", "never"]
PartsMode = Literal["auto", "nearest", "rigid"]
PARTS_RULES: tuple[PartsMode, ...] = ("auto", "nearest", "rigid")
ENVELOPE_MODES: tuple[EnvelopeMode, ...] = ("auto", "always", "never")


@dataclass(frozen=True)
class EnvelopeOf:
    """What an enveloped stand-in keeps of the object it wraps."""

    original: Rig | Mesh
    #: Per raw vertex of the original, the envelope vertex nearest to it.
    envelope_vertex_of_raw: np.ndarray
    summary: EnvelopeSummary


def envelope_reason(obj: Rig | Mesh) -> str | None:
    """Why `obj` needs an envelope, or None: its main surface cannot carry the maps (non-manifold,
    inconsistently oriented, a handle), or no single component covers the character: the largest
    (by area) must span at least :data:`MIN_MAIN_EXTENT` of the whole mesh's bounding box along
    every axis and hold at least :data:`MIN_MAIN_AREA` of its area.
    """
    s = obj.surface()
    m = s.main
    if not m.manifold or not m.consistently_oriented or m.genus != 0:
        what = (
            "non-manifold"
            if not m.manifold
            else "not consistently oriented"
            if not m.consistently_oriented
            else f"of genus {m.genus}"
        )
        return f"its main surface is {what}; the envelope around it is a genus-0 manifold"
    if len(s.components) == 1:
        return None
    used = np.unique(obj.faces[s.component_of_face >= 0])
    whole = np.ptp(obj.positions[used], axis=0)
    main = np.ptp(s.main_positions, axis=0)
    share = np.where(whole > 0, main / np.where(whole > 0, whole, 1.0), 1.0)
    area = s.main.area / max(sum(c.area for c in s.components), 1e-300)
    if share.min() >= MIN_MAIN_EXTENT and area >= MIN_MAIN_AREA:
        return None
    return (
        f"the largest of its {len(s.components)} parts spans {share.min():.0%} of the character "
        f"along its shortest-covered axis and holds {area:.0%} of the area"
    )


@overload
def envelope_of(obj: Rig, *, resolution: int = ..., closing_voxels: float = ...) -> Rig: ...
@overload
def envelope_of(obj: Mesh, *, resolution: int = ..., closing_voxels: float = ...) -> Mesh: ...
@overload
def envelope_of(obj: Rig | Mesh, *, resolution: int = ..., closing_voxels: float = ...) -> Rig | Mesh: ...
def envelope_of(obj: Rig | Mesh, *, resolution: int = 96, closing_voxels: float = 1.0) -> Rig | Mesh:
    """A stand-in for `obj` whose mesh is one envelope around all its parts (see the module docs).

    For a :class:`Rig`, the stand-in's joints, weights and first UV set are those of the closest
    point of the pieces (its skeleton and clips are the rig's); for a :class:`Mesh`, the
    envelope alone. The stand-in's ``envelope`` attribute (:class:`EnvelopeOf`) keeps the
    original and the envelope's fit.
    """
    p = np.ascontiguousarray(obj.positions, dtype=np.float64)
    f = np.ascontiguousarray(obj.faces, dtype=np.int64)
    s = obj.surface()
    keep = s.component_of_face >= 0
    # Pieces farther apart than the closing bridges are left out of the ball: widen it (up to
    # 4 voxels) until at most 5 % of the solid is.
    closing = closing_voxels
    while True:
        env = _core.build_envelope(p, f[keep], resolution=resolution, closing_voxels=closing)
        if env["voxels_left_out"] <= 0.05 * env["voxels_inside"] or closing >= 4.0:
            break
        closing = min(2.0 * closing, 4.0)
    ep, ef = env["positions"], env["faces"]
    used = np.unique(f[keep])
    diag = float(np.linalg.norm(np.ptp(p[used], axis=0)))
    summary: EnvelopeSummary = {
        "reason": envelope_reason(obj) or "requested",
        "vertices": int(len(ep)),
        "faces": int(len(ef)),
        "voxel_size": float(env["voxel_size"]) / diag,
        "max_distance_to_parts": float(env["max_distance_to_parts"]) / diag,
        "mean_distance_to_parts": float(env["mean_distance_to_parts"]) / diag,
        "max_distance_from_parts": float(env["max_distance_from_parts"]) / diag,
        "voxels_left_out": int(env["voxels_left_out"]),
        "closing_voxels": float(closing),
    }
    nearest = _nearest_vertex(ep, ef, p)
    meta = EnvelopeOf(original=obj, envelope_vertex_of_raw=nearest, summary=summary)
    out: Rig | Mesh
    if isinstance(obj, Rig):
        face, bary, _ = _core.closest_points(ep, p, f[keep])
        corners = f[keep][face]
        joints, weights = _interpolate_influences(obj.joints, obj.weights, corners, bary, 8)
        uv0 = np.einsum("nk,nkc->nc", bary, obj.uv0[corners].astype(np.float64)).astype(np.float32)
        out = stand_in_rig(obj, ep, ef, joints, weights, uv0, np.zeros((len(ep), 3), np.float32), "envelope")
    else:
        out = stand_in_mesh(obj, ep, ef, np.zeros(len(ep), np.int64), "envelope")
    out.__dict__["envelope"] = meta  # frozen dataclass: no setattr
    return out


def stand_in_rig(
    obj: Rig,
    positions: np.ndarray,
    faces: np.ndarray,
    joints: np.ndarray,
    weights: np.ndarray,
    uv0: np.ndarray,
    normals: np.ndarray,
    name: str,
) -> Rig:
    """`obj` with its mesh replaced by one skinned part `name` (the maps' stand-in: an envelope
    or a proxy): the given per-vertex arrays, the material and node of the part with the most
    faces, and the rig's skeleton and clips."""
    n, nf = len(positions), len(faces)
    uv_sets = max((q.uv_sets for q in obj.parts), default=0)
    big = obj.parts[int(np.argmax([q.face_count for q in obj.parts]))]
    part = Part(
        name=name, node=big.node, mesh=big.mesh, primitive=0,
        material=big.material, binding="skinned", skin=big.skin,
        rigid_joint=-1, vertex_start=0, vertex_count=n, face_start=0, face_count=nf,
        has_normals=False, uv_sets=min(uv_sets, 1), morph_targets=0,
    )  # fmt: skip
    return dataclasses.replace(
        obj,
        positions=positions,
        normals=normals,
        uv0=uv0,
        uv1=np.zeros((n, 2), np.float32),
        faces=faces,
        vertex_part=np.zeros(n, np.int64),
        face_part=np.zeros(nf, np.int64),
        parts=[part],
        joints=joints,
        weights=weights,
        influence_sets=2,
    )


def stand_in_mesh(
    obj: Mesh, positions: np.ndarray, faces: np.ndarray, vertex_part: np.ndarray, name: str
) -> Mesh:
    """`obj` with its mesh replaced by `positions`/`faces` (an envelope or a proxy)."""
    names = obj.part_names if vertex_part.any() else [name]
    return dataclasses.replace(
        obj, positions=positions, faces=faces, vertex_part=vertex_part, part_names=names
    )


def with_envelopes(
    source: Rig, target: Mesh, mode: EnvelopeMode, log: Callable[[str], None]
) -> tuple[Rig, Mesh, dict[str, EnvelopeSummary]]:
    """The source and target as the maps take them: each replaced by its envelope stand-in when
    `mode` says so (``auto``: when :func:`envelope_reason` gives a reason), with the summaries
    of those used by side (``"source"``, ``"target"``)."""
    out: list[Rig | Mesh] = []
    summaries: dict[str, EnvelopeSummary] = {}
    for side, obj in (("source", source), ("target", target)):
        why = envelope_reason(obj) if mode == "auto" else ("requested" if mode == "always" else None)
        if why is None or enveloped(obj) is not None:
            out.append(obj)
            continue
        stand_in = envelope_of(obj)
        e = enveloped(stand_in)
        assert e is not None
        require_usable(e.summary, os.path.basename(obj.path))
        summaries[side] = e.summary
        log(
            f"{side} {os.path.basename(obj.path)}: {why}: mapped through an envelope of "
            f"{e.summary['vertices']} vertices (parts within "
            f"{e.summary['max_distance_from_parts']:.1%} of the diagonal)"
        )
        out.append(stand_in)
    src, tgt = out
    assert isinstance(src, Rig) and isinstance(tgt, Mesh)
    return src, tgt, summaries


def original_vertices(obj: Rig | Mesh, vertices: np.ndarray) -> tuple[Rig | Mesh, np.ndarray]:
    """(the object a file's endpoints refer to, the vertices there): for an envelope stand-in,
    its original and, per envelope vertex, the nearest vertex of the original's closest face."""
    e = enveloped(obj)
    if e is None:
        return obj, np.asarray(vertices)
    orig = e.original
    pts = np.ascontiguousarray(obj.positions[np.asarray(vertices, dtype=np.int64)], dtype=np.float64)
    used = orig.surface().component_of_face >= 0
    faces = np.ascontiguousarray(orig.faces[used], dtype=np.int64)
    return orig, _nearest_vertex(np.ascontiguousarray(orig.positions, dtype=np.float64), faces, pts)


def enveloped(obj: Rig | Mesh) -> EnvelopeOf | None:
    """The :class:`EnvelopeOf` of a stand-in made by :func:`envelope_of`, else None."""
    e = obj.__dict__.get("envelope")
    return e if isinstance(e, EnvelopeOf) else None


def envelope_endpoints(
    obj: Rig | Mesh, ends: list[int | list[float]], path: str, names: list[str], side: str
) -> list[int | list[float]]:
    """Feature endpoints given on `obj`'s original pieces, as envelope vertex indices.

    A position (in the original's file space) must lie within :data:`SNAP_TOLERANCE` of the
    bbox diagonal of a vertex of some piece; an index is a raw vertex of the original. Either
    goes to the envelope vertex nearest that piece vertex.
    """
    e = enveloped(obj)
    if e is None:
        return ends
    orig = e.original
    n = len(orig.positions)
    diag = float(np.linalg.norm(np.ptp(orig.positions, axis=0)))
    m = orig.mesh_to_skin if isinstance(orig, Rig) else np.eye(4)
    out: list[int | list[float]] = []
    for name, end in zip(names, ends):
        if isinstance(end, int):
            if not 0 <= end < n:
                raise FeatureError(
                    f"{path}: pair '{name}' {side}: vertex index {end} is out of range ({n} vertices)"
                )
            raw = end
        else:
            x = np.asarray(end, dtype=np.float64) @ m[:3, :3].T + m[:3, 3]
            d = np.linalg.norm(orig.positions - x, axis=1)
            raw = int(np.argmin(d))
            if d[raw] > SNAP_TOLERANCE * diag:
                raise FeatureError(
                    f"{path}: pair '{name}' {side}: position {list(end)} is {d[raw] / diag:.1%} of "
                    f"the bbox diagonal from the nearest vertex of any part (at most "
                    f"{SNAP_TOLERANCE:.0%})"
                )
        out.append(int(e.envelope_vertex_of_raw[raw]))
    return out


def _nearest_vertex(positions: np.ndarray, faces: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """Per query, the vertex nearest to it of the mesh's closest face (its largest barycentric
    coordinate; the lower corner among equals)."""
    face, bary, _ = _core.closest_points(np.ascontiguousarray(queries, dtype=np.float64), positions, faces)
    return faces[face, np.argmax(bary, axis=1)]


def _interpolate_influences(
    joints: np.ndarray, weights: np.ndarray, corners: np.ndarray, bary: np.ndarray, k: int
) -> tuple[np.ndarray, np.ndarray]:
    """Top-`k` influences of the barycentric blend of three vertices' influences per point
    (ties: the lower joint index), renormalized."""
    n = len(corners)
    nj = int(joints.max()) + 1 if joints.size else 1
    dense = np.zeros((n, nj))
    rows = np.repeat(np.arange(n), joints.shape[1])
    for c in range(3):
        w = weights[corners[:, c]].astype(np.float64) * bary[:, c : c + 1]
        np.add.at(dense, (rows, joints[corners[:, c]].reshape(-1)), w.reshape(-1))
    return top_influences(dense, k)


def top_influences(dense: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The `k` largest weights per row of a dense (N, J) matrix (ties: lower joint), renormalized;
    as (N, k) uint16 joints and float32 weights."""
    order = np.argsort(-dense, axis=1, kind="stable")[:, :k]
    w = np.take_along_axis(dense, order, axis=1)
    w = np.where(w > 0, w, 0.0)
    total = w.sum(axis=1, keepdims=True)
    w = np.divide(w, total, out=np.zeros_like(w), where=total > 0)
    order = np.where(w > 0, order, 0)
    if order.shape[1] < k:
        pad = k - order.shape[1]
        order = np.pad(order, ((0, 0), (0, pad)))
        w = np.pad(w, ((0, 0), (0, pad)))
    return order.astype(np.uint16), w.astype(np.float32)


def check_modes(envelope: str, parts: str) -> None:
    if envelope not in ENVELOPE_MODES:
        raise ArgumentError(f"envelope: must be one of {', '.join(ENVELOPE_MODES)}, not {envelope!r}")
    if parts not in PARTS_RULES:
        raise ArgumentError(f"parts: must be one of {', '.join(PARTS_RULES)}, not {parts!r}")


def part_rules(
    mesh: Mesh, mode: PartsMode, main_faces: np.ndarray | None
) -> tuple[np.ndarray, list[PartRule]]:
    """Per raw vertex of `mesh` its component (−1 when in no face), and the rule of every part off
    the mapped surface. `main_faces` are the raw faces of the mapped surface (None: none is, all
    parts are off it: an enveloped target)."""
    s = mesh.surface()
    comp_of_vertex = np.full(len(mesh.positions), -1, dtype=np.int64)
    ok = s.component_of_face >= 0
    comp_of_vertex[mesh.faces[ok].reshape(-1)] = np.repeat(s.component_of_face[ok], 3)
    main = -1 if main_faces is not None and len(main_faces) == 0 else None
    if main_faces is not None and len(main_faces):
        main = int(s.component_of_face[main_faces[0]])
    used = comp_of_vertex >= 0
    diag = float(np.linalg.norm(np.ptp(mesh.positions[used], axis=0)))
    closed = None
    rules: list[PartRule] = []
    for c in range(len(s.components)):
        if c == main:
            continue
        vs = np.flatnonzero(comp_of_vertex == c)
        size = float(np.linalg.norm(np.ptp(mesh.positions[vs], axis=0))) / diag
        rule: str = mode
        why = "as asked"
        if mode == "auto":
            enclosed = False
            if main is not None and main >= 0:
                if closed is None:
                    closed = (s.closed_positions, s.closed_faces)
                enclosed = _inside(mesh.positions[vs].mean(axis=0), *closed)
            if size < RIGID_PART_SIZE:
                rule, why = "rigid", f"small ({size:.1%} of the character)"
            elif enclosed:
                rule, why = "rigid", "enclosed by the main surface"
            else:
                rule, why = "nearest", f"large ({size:.1%} of the character)"
        rules.append({"part": c, "vertices": int(len(vs)), "size": size, "rule": rule, "why": why})
    return comp_of_vertex, rules


def _inside(x: np.ndarray, positions: np.ndarray | None, faces: np.ndarray | None) -> bool:
    """Whether `x` is inside the closed surface (generalized winding number > 1/2)."""
    if positions is None or faces is None:
        return False
    a, b, c = (positions[faces[:, k]] - x for k in range(3))
    la, lb, lc = (np.linalg.norm(v, axis=1) for v in (a, b, c))
    det = np.einsum("ij,ij->i", a, np.cross(b, c))
    den = la * lb * lc + (a * b).sum(1) * lc + (b * c).sum(1) * la + (c * a).sum(1) * lb
    w = np.arctan2(det, den).sum() / (2.0 * np.pi)
    return bool(w > 0.5)


def apply_part_rules(
    joints: np.ndarray,
    weights: np.ndarray,
    comp_of_vertex: np.ndarray,
    rules: list[PartRule],
) -> tuple[np.ndarray, np.ndarray]:
    """Weights with every ``rigid`` part bound wholly to its dominant joint (``nearest`` parts
    keep the weights they came with)."""
    joints, weights = joints.copy(), weights.copy()
    for r in rules:
        if r["rule"] != "rigid":
            continue
        vs = np.flatnonzero(comp_of_vertex == r["part"])
        totals = np.bincount(
            joints[vs].reshape(-1).astype(np.int64), weights[vs].reshape(-1).astype(np.float64)
        )
        dominant = int(np.argmax(totals))
        joints[vs] = 0
        weights[vs] = 0.0
        joints[vs, 0] = dominant
        weights[vs, 0] = 1.0
        r["joint"] = dominant
    return joints, weights


def weights_from_envelope(
    raw_positions: np.ndarray,
    env_positions: np.ndarray,
    env_faces: np.ndarray,
    env_joints: np.ndarray,
    env_weights: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Per raw vertex, the influences of its closest point on the envelope (top k, renormalized)."""
    face, bary, _ = _core.closest_points(
        np.ascontiguousarray(raw_positions, dtype=np.float64),
        np.ascontiguousarray(env_positions, dtype=np.float64),
        np.ascontiguousarray(env_faces, dtype=np.int64),
    )
    return _interpolate_influences(env_joints, env_weights, env_faces[face], bary, env_joints.shape[1])


def uv_from_envelope(
    raw_positions: np.ndarray,
    raw_faces: np.ndarray,
    out_positions: np.ndarray,
    out_faces: np.ndarray,
    out_uv: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """UVs for a raw mesh from the envelope's output (its faces with UV seams split): each raw face
    takes the UV chart of the envelope face closest to its centre, its corners projected onto
    that face; a raw vertex whose faces disagree is copied. Returns (uv per output vertex,
    output faces, raw vertex of each output vertex)."""
    tri = raw_positions[raw_faces]
    face, _, _ = _core.closest_points(
        np.ascontiguousarray(tri.mean(axis=1)),
        np.ascontiguousarray(out_positions, dtype=np.float64),
        np.ascontiguousarray(out_faces, dtype=np.int64),
    )
    corners = out_faces[face]  # (F, 3) output vertices of each raw face's chart face
    a, b, c = (out_positions[corners[:, k]] for k in range(3))
    e1, e2 = b - a, c - a
    d11, d12, d22 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
    den = np.where(np.abs(d11 * d22 - d12 * d12) > 1e-300, d11 * d22 - d12 * d12, 1.0)
    uv_of_corner = np.empty((len(raw_faces), 3, 2))
    for k in range(3):
        r = tri[:, k] - a
        r1, r2 = (r * e1).sum(1), (r * e2).sum(1)
        v = (d22 * r1 - d12 * r2) / den
        w = (d11 * r2 - d12 * r1) / den
        bary = np.stack([1.0 - v - w, v, w], axis=1)
        uv_of_corner[:, k] = np.einsum("nk,nkc->nc", bary, out_uv[corners].astype(np.float64))
    uv_of_corner = uv_of_corner.astype(np.float32)
    n = len(raw_positions)
    corner_vertex = raw_faces.reshape(-1).astype(np.int64)
    corner_uv = uv_of_corner.reshape(-1, 2)
    # Distinct (vertex, uv) per corner, in corner order: a vertex's first one keeps its index,
    # the others become copies appended in the order they first appear.
    bits = np.ascontiguousarray(corner_uv).view(np.int32).astype(np.int64)
    key = np.column_stack([corner_vertex, bits])
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    order = np.argsort(first, kind="stable")  # distinct keys by first appearance
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    key_vertex = corner_vertex[first[order]]
    is_first = np.zeros(len(order), bool)
    _, first_of_vertex = np.unique(key_vertex, return_index=True)
    is_first[first_of_vertex] = True
    out_index = np.empty(len(order), np.int64)
    out_index[is_first] = key_vertex[is_first]
    out_index[~is_first] = n + np.arange(int((~is_first).sum()))
    faces = out_index[rank[inverse]].reshape(-1, 3)
    uv = np.zeros((n + int((~is_first).sum()), 2), np.float32)  # vertices in no face: (0, 0)
    uv[out_index] = corner_uv[first[order]]
    vertex_of_output = np.concatenate([np.arange(n), key_vertex[~is_first]])
    return uv, faces, vertex_of_output


def require_usable(summary: EnvelopeSummary, name: str) -> None:
    """The envelope must lie near its pieces: more than 10 % of the diagonal away means the
    closing or the resolution did not fit this character."""
    if summary["max_distance_from_parts"] > 0.1:
        raise ArgumentError(
            f"{name}: envelope: some part lies {summary['max_distance_from_parts']:.1%} of the "
            "bbox diagonal from the envelope (at most 10 %): a piece far from the others?"
        )
