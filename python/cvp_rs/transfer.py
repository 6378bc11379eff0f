"""Animation transfer end to end (METHOD.md §6): skeleton, binding weights, UVs, clips, glTF out.

The output skeleton lives under one *armature* node: the similarity (rotation, uniform scale,
translation) that best aligns the source's feature points with the target's. Inside it, every
joint keeps the source's bind orientation and gets its bind position from the volume map, so
rotation keys copy unchanged and the character still stands the way the target stands (Z-up
sources land in Y-up targets, centimetre sources in metre targets). The skinned mesh node sits at
the scene root without a transform of its own.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .cross import CrossMap, cross_parameterize
from .errors import ArgumentError, FileFormatError
from .features import FeaturePairs, load_features
from .geometry import matrix_to_trs
from .rig import Mesh, Rig, load_mesh, load_rig

Progress = Callable[[str], None]


def similarity_fit(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """4×4 similarity (rotation, uniform scale, translation) mapping `src` points onto `dst` in
    the least-squares sense (Umeyama 1991); a proper rotation (det +1)."""
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    u, s, vt = np.linalg.svd(b.T @ a / len(src))
    d = np.eye(3)
    d[2, 2] = np.sign(np.linalg.det(u @ vt)) or 1.0
    r = u @ d @ vt
    var = (a**2).sum() / len(src)
    scale = float((s * np.diag(d)).sum() / var) if var > 0 else 1.0
    m = np.eye(4)
    m[:3, :3] = scale * r
    m[:3, 3] = md - scale * r @ ms
    return m


def top_k_weights(dense: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Strongest `k` influences per row of a (N, J) weight matrix, renormalized to sum 1 in
    float32; unused slots are joint 0 with weight 0; ties keep the lower joint index."""
    order = np.argsort(-dense, axis=1, kind="stable")[:, :k]
    w = np.take_along_axis(dense, order, axis=1).clip(min=0)
    w[w < 1e-6] = 0.0
    s = w.sum(axis=1, keepdims=True)
    w = np.where(s > 0, w / np.where(s > 0, s, 1), 0.0).astype(np.float32)
    # Renormalize in the stored precision: put the float32 rounding residue on the largest slot.
    w[:, 0] += np.float32(1.0) - w.sum(axis=1, dtype=np.float32)
    joints = np.where(w > 0, order, 0).astype(np.uint16)
    return joints, w


@dataclass(eq=False)
class Transfer:
    """A transferred rig: inspect the pieces, then :meth:`save` a glTF."""

    source: Rig
    target: Mesh
    pairs: FeaturePairs
    cross_map: CrossMap
    armature: np.ndarray  # (4, 4) target space ← armature space
    joints: np.ndarray  # (J, 3) joint bind positions in target space
    joint_inside: np.ndarray  # (J,) bool
    joint_distance: np.ndarray  # (J,) distance to the target surface
    bind: np.ndarray  # (J, 4, 4) joint bind matrices in armature space
    weight_joints: np.ndarray  # (N, k) uint16
    weights: np.ndarray  # (N, k) float32
    uv: np.ndarray | None  # (N + S, 2) float32, S = vertices split along UV seams
    clips: list[str]
    # Output faces and, per output vertex, the target vertex it copies (identity for the first N).
    faces: np.ndarray = None  # type: ignore[assignment]
    vertex_of_output: np.ndarray = None  # type: ignore[assignment]
    report: dict = field(default_factory=dict)

    def save(self, path: str | os.PathLike) -> Path:
        """Writes a binary glTF atomically (temporary file + rename): a failure leaves nothing."""
        from .gltf_writer import write_transfer

        _check_output_path(path)
        return write_atomic(path, write_transfer(self))


def _dense_source_weights(rig: Rig) -> np.ndarray:
    dense = np.zeros((len(rig.positions), rig.joint_count))
    rows = np.repeat(np.arange(len(rig.positions)), rig.joints.shape[1])
    np.add.at(dense, (rows, rig.joints.ravel().astype(np.int64)), rig.weights.ravel().astype(np.float64))
    s = dense.sum(axis=1, keepdims=True)
    return dense / np.where(s > 0, s, 1)


#: A base triangle whose patch share of the surface differs by this factor between the two meshes
#: is reported (the report's ``patch_area_mismatch``, a CLI note).
LOOSE_PATCH_RATIO = 5.0


def transfer(
    source: str | os.PathLike | Rig,
    target: str | os.PathLike | Mesh,
    features: str | os.PathLike | FeaturePairs,
    *,
    max_influences: int = 4,
    clips: list[str] | None = None,
    progress: Progress | None = None,
) -> Transfer:
    """Gives `target` the skeleton, weights, UVs and clips of `source` (see the module docs)."""
    if max_influences not in (4, 8):
        raise ArgumentError(f"max_influences: must be 4 or 8, not {max_influences}")
    log = progress or (lambda _msg: None)
    times: dict[str, float] = {}
    t0 = time.perf_counter()
    src = source if isinstance(source, Rig) else load_rig(source)
    tgt = target if isinstance(target, Mesh) else load_mesh(target)
    pairs = features if isinstance(features, FeaturePairs) else load_features(features, src, tgt)
    names = [c.name for c in src.clips]
    if clips is not None:
        missing = [c for c in clips if c not in names]
        if missing:
            raise ArgumentError(
                f"clips: {', '.join(repr(c) for c in missing)} not in {src.path} (has {names})"
            )
    times["load"] = time.perf_counter() - t0
    log(
        f"loaded {os.path.basename(src.path)} ({src.joint_count} joints, {len(names)} clips), "
        f"{os.path.basename(tgt.path)} ({len(tgt.positions)} vertices), {len(pairs)} feature pairs"
    )

    t = time.perf_counter()
    cm = cross_parameterize(src, tgt, pairs)
    times["cross_parameterize"] = time.perf_counter() - t
    log(f"surface map: {cm.stats['paths_traced']} paths, {len(cm.base_triangles)} patches")

    t = time.perf_counter()
    vm = cm.map_points(src.bind_positions)
    joints = vm.positions
    times["volume_map"] = time.perf_counter() - t
    outside = int((~vm.inside).sum())
    log(f"joints: {src.joint_count} mapped, {outside} outside the target")

    t = time.perf_counter()
    s_feat = src.positions[pairs.source_vertex]
    t_feat = tgt.positions[pairs.target_vertex]
    armature = similarity_fit(s_feat, t_feat)
    inv_arm = np.linalg.inv(armature)
    bind = src.bind_matrices.copy()  # source skin space: keep rotation and scale
    bind[:, :3, 3] = (inv_arm[:3, :3] @ joints.T).T + inv_arm[:3, 3]

    # Weights through the surface map; vertices off the main surface take their nearest
    # main-surface vertex's weights (nothing is dropped).
    dense_src = _dense_source_weights(src)
    t2s = cm.target_to_source
    on = t2s.face >= 0
    dense = np.zeros((len(tgt.positions), src.joint_count))
    dense[on] = t2s.interpolate(dense_src)[on]
    if (~on).any():
        main_idx = np.flatnonzero(on)
        for v in np.flatnonzero(~on):
            nearest = main_idx[np.argmin(((tgt.positions[main_idx] - tgt.positions[v]) ** 2).sum(1))]
            dense[v] = dense[nearest]
    wj, ww = top_k_weights(dense, max_influences)
    uv = None
    out_faces, vertex_of_output = tgt.faces.copy(), np.arange(len(tgt.positions))
    seams = 0
    if any(p.uv_sets > 0 for p in src.parts):
        uv = t2s.interpolate(src.uv0.astype(np.float64))
        uv[~on] = 0
        out_faces, vertex_of_output, uv, seams = split_uv_seams(src, tgt.faces, t2s, uv)
        uv = uv.astype(np.float32)
    times["weights_uv"] = time.perf_counter() - t
    log(
        f"weights: up to {max_influences} influences per vertex; UVs {'copied' if uv is not None else 'none'}"
    )

    report = {
        "source": src.path,
        "target": tgt.path,
        "features": pairs.path,
        "feature_pairs": len(pairs),
        "joints": src.joint_count,
        "joints_outside_target": [src.joint_names[j] for j in np.flatnonzero(~vm.inside)],
        "joint_distance_to_surface_max": float(vm.distance.max()),
        # Where the correspondence is least pinned down: see CrossMap.patch_area_mismatch.
        "patch_area_mismatch": cm.patch_area_mismatch(min_ratio=LOOSE_PATCH_RATIO),
        "vertices_off_main_surface": int((~on).sum()),
        "uv_seam_vertices_split": seams,
        "max_influences": max_influences,
        "clips": clips if clips is not None else names,
        "cross_parameterization": cm.stats,
        "times": times,
    }
    return Transfer(
        source=src,
        target=tgt,
        pairs=pairs,
        cross_map=cm,
        armature=armature,
        joints=joints,
        joint_inside=vm.inside,
        joint_distance=vm.distance,
        bind=bind,
        weight_joints=wj,
        weights=ww,
        uv=uv,
        clips=clips if clips is not None else names,
        report=report,
        faces=out_faces,
        vertex_of_output=vertex_of_output,
    )


def uv_charts(rig: Rig) -> np.ndarray:
    """UV chart of every source face: faces sharing a file vertex are in the same chart (render
    meshes duplicate vertices along UV seams, so charts are the raw-vertex components). The id is
    the smallest raw vertex index of the chart."""
    faces = rig.faces
    label = np.arange(len(rig.positions))
    while True:
        # Every corner takes its face's smallest label, then labels jump to their label's label.
        low = label[faces].min(axis=1)
        new = label.copy()
        for k in range(3):
            np.minimum.at(new, faces[:, k], low)
        new = new[new]
        if np.array_equal(new, label):
            return label[faces[:, 0]]
        label = new


def split_uv_seams(
    rig: Rig, faces: np.ndarray, t2s, uv: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Splits target vertices where a target face's corners land in different UV charts.

    Each such face takes the chart most of its corners are in; a corner from another chart gets
    a copy whose UV is that chart's UV at the same surface point, extrapolated linearly from the
    image face of a corner that lies in the chart. Returns (faces, source vertex of each output
    vertex, UVs, number of copies). The first N output vertices are the target's own, in order.
    """
    chart = uv_charts(rig)
    pos = t2s.positions()
    out_faces = faces.copy()
    n = len(uv)
    fs_all = t2s.face[faces]
    ch_all = chart[np.maximum(fs_all, 0)]
    straddle = np.flatnonzero(
        (fs_all >= 0).all(1) & ~((ch_all[:, 0] == ch_all[:, 1]) & (ch_all[:, 1] == ch_all[:, 2]))
    )
    if not len(straddle):
        return out_faces, np.arange(n), uv, 0
    fs, ch = fs_all[straddle], ch_all[straddle]
    # The chart two corners share, else corner 0's; g = the first corner's image face in it.
    best = np.where((ch[:, 1] == ch[:, 2]) & (ch[:, 0] != ch[:, 1]), ch[:, 1], ch[:, 0])
    g_face = fs[np.arange(len(fs)), np.argmax(ch == best[:, None], axis=1)]
    # Corners in another chart, face by face and corner by corner: one copy per (vertex, chart),
    # numbered in order of first appearance.
    rows, ks = np.nonzero(ch != best[:, None])
    verts_all = faces[straddle[rows], ks].astype(np.int64)
    keys = verts_all * (len(rig.positions) + 1) + best[rows]
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    by_first = np.argsort(first, kind="stable")
    copy_id = np.empty(len(first), dtype=np.int64)
    copy_id[by_first] = n + np.arange(len(first))
    out_faces[straddle[rows], ks] = copy_id[inverse.ravel()]
    jobs = list(zip(verts_all[first[by_first]].tolist(), g_face[rows[first[by_first]]].tolist()))
    verts = np.array([v for v, _ in jobs])
    tri = rig.positions[rig.faces[np.array([g for _, g in jobs])]]  # (m, 3, 3)
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    nrm = np.cross(b - a, c - a)
    area2 = np.einsum("ij,ij->i", nrm, nrm)
    area2 = np.where(area2 > 0, area2, np.inf)  # a degenerate source face extrapolates to its corner 3
    p = pos[verts]
    q = p - (np.einsum("ij,ij->i", p - a, nrm) / area2)[:, None] * nrm
    w1 = np.einsum("ij,ij->i", np.cross(c - b, q - b), nrm) / area2
    w2 = np.einsum("ij,ij->i", np.cross(a - c, q - c), nrm) / area2
    w = np.stack([w1, w2, 1 - w1 - w2], axis=1)
    corner_uv = rig.uv0[rig.faces[np.array([g for _, g in jobs])]].astype(np.float64)  # (m, 3, 2)
    new_uv = np.einsum("mk,mkd->md", w, corner_uv)
    return out_faces, np.concatenate([np.arange(n), verts]), np.concatenate([uv, new_uv]), len(jobs)


def local_bind_trs(bind: np.ndarray, parents: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local TRS of each joint from bind matrices (parents' frames; roots relative to identity)."""
    local = np.empty_like(bind)
    for j, p in enumerate(parents):
        local[j] = bind[j] if p < 0 else np.linalg.inv(bind[p]) @ bind[j]
    return matrix_to_trs(local)


def report_json(tr: Transfer) -> str:
    return json.dumps(tr.report, indent=2, sort_keys=True, default=float)


def write_atomic(path: str | os.PathLike, data: bytes) -> Path:
    """Writes `data` to a temporary file beside `path`, then renames it into place."""
    out = Path(path)
    if not out.parent.exists():
        raise FileFormatError(f"{out}: cannot write: directory {out.parent} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; outputs are ordinary files
        os.replace(tmp, out)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return out


def _check_output_path(path: str | os.PathLike) -> None:
    p = Path(path)
    if p.suffix.lower() != ".glb":
        raise FileFormatError(f"{p}: the output must be a .glb file")
