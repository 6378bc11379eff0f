"""Ground-truth quality benchmark (issue 6; METHOD.md §7): cvp-rs against the everyday baseline.

For each single-part test-data source S, a case builds a target with a known answer:

1. a real remesh of S's main surface (midpoint subdivision ×2, then quadric decimation by
   fast-simplification to 1.3× the face count: different vertices, density and connectivity);
2. a known smooth space warp Φ (limbs out, legs, belly, head, bend, and a mixture; mild and
   strong), then a random similarity R (rotation, scale 0.5–2, translation), seeded per case.

Ground truth: joints R(Φ(j)); for each target vertex, the weights of the source surface point its
remeshed vertex came from (closest point on S), kept to the same 4 influences as the output; the
ground-truth rig is the transferred rig with those joints and weights. Feature pairs: 20 geodesic
farthest-point samples of S, paired with the target vertex nearest their image R(Φ(p)), as a user
would click them.

The baseline is what a DCC user does: the least-squares affine map of the feature pairs aligns
the source with the target; joints go through that map; each target vertex takes the weights of
its closest point on the aligned source surface.

Metrics, distances over the target's bbox diagonal: joint error (median, max), weight L1 per
vertex (mean), and posed-vertex RMS over every clip's frames (the target posed by the rig under
test vs. by the ground-truth rig; each rig is written as glb and read back by cvp_rs.load_rig).

Posed targets (issue 25; ``--warps posed``, not run by default): Φ = the source's own skinning at a
frame of one of its clips (picked by a rule, ``pick_poses``), then the remesh and a similarity; the
truth at every frame of every clip is the source posed there at the surface point each target
vertex came from. Reported beside cvp-rs: ``rest_correction=False`` (today), the baseline, the
``rest``/``normalize_pose``/``refine_pose`` modes, a bind-pose control per source, the linear-blend
floor and ablations that replace one ingredient (armature, bind frames, joints, weights) by its
truth; results in ``benches/results/quality_posed.{md,csv,json}``.

Run: ``python benches/quality.py [--sources NAME,...] [--warps W,...|posed] [--out PATH]``.
Needs ``pip install ".[bench]"`` (fast-simplification).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import heapq
import inspect
import io
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import cvp_rs
import numpy as np
from cvp_rs.geometry import (
    forward_kinematics,
    linear_blend_skinning,
    matrix_to_quat,
    quat_to_matrix,
    trs_to_matrix,
)
from cvp_rs.pose import local_pose, posed_positions
from cvp_rs.rest_pose import root_translation_scale
from cvp_rs.rig import Channel, Clip

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from data_paths import SOURCES, require_data  # noqa: E402
from mesh_ops import midpoint_subdivide  # noqa: E402

SINGLE_PART_SOURCES = ["CesiumMan.glb", "Fox.glb", "Quaternius_KnightCharacter.glb", "Quaternius_Husky.glb"]
FEATURE_COUNT = 20
FRAMES_PER_CLIP = 20
GOALS = {"joint_median": 0.003, "joint_max": 0.01, "weight_l1": 0.03, "posed_rms": 0.002}


# --- geometry helpers ---------------------------------------------------------------------------


def top_k_weights(dense: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The baseline's strongest `k` influences per row, renormalized in float32 (the same rule as
    ``cvp_core::transfer::top_k``: ties keep the lower joint, weights below 1e-6 dropped)."""
    order = np.argsort(-dense, axis=1, kind="stable")[:, :k]
    w = np.take_along_axis(dense, order, axis=1).clip(min=0)
    w[w < 1e-6] = 0.0
    s = w.sum(axis=1, keepdims=True)
    w = np.where(s > 0, w / np.where(s > 0, s, 1), 0.0).astype(np.float32)
    w[:, 0] += np.float32(1.0) - w.sum(axis=1, dtype=np.float32)
    return np.where(w > 0, order, 0).astype(np.uint16), w


def remesh(v: np.ndarray, f: np.ndarray, factor: float = 1.3) -> tuple[np.ndarray, np.ndarray]:
    """A real remesh: midpoint subdivision, a small random jitter of the new vertices (2 % of an
    edge per attempt; flat midpoint grids otherwise make the quadric decimator fold), then quadric
    decimation (fast-simplification) to `factor` × the original face count. Attempts are
    deterministic; the first that cvp_rs's own analysis finds a closed genus-0 2-manifold without
    degenerate faces is returned."""
    import fast_simplification

    for levels in (1, 2):
        sv, sf = v, f
        for _ in range(levels):
            sv, sf = midpoint_subdivide(sv, sf)
        e = np.concatenate([sf[:, [0, 1]], sf[:, [1, 2]], sf[:, [2, 0]]])
        edge = float(np.linalg.norm(sv[e[:, 0]] - sv[e[:, 1]], axis=1).mean())
        for attempt in range(1, 6):
            jv = sv.copy()
            jv[len(v) :] += (
                np.random.default_rng(attempt).normal(size=(len(sv) - len(v), 3)) * 0.02 * attempt * edge
            )
            for agg in (7.0, 5.0, 3.0):
                rv, rf = fast_simplification.simplify(
                    jv, sf.astype(np.int32), target_count=int(factor * len(f)), agg=agg
                )
                rf = rf.astype(np.int64)
                s = cvp_rs.Surface.from_arrays("remesh", rv, rf)
                m = s.main
                if (
                    len(s.components) == 1
                    and m.closed
                    and m.manifold
                    and m.genus == 0
                    and len(s.degenerate_faces) == 0
                    and s.welded_count == len(rv)
                ):
                    return rv, rf
    raise RuntimeError("remesh: quadric decimation did not give a closed genus-0 manifold")


def _closest_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray):
    """Closest point of each p[i] on triangle (a[i], b[i], c[i]): (barycentrics, squared distance)."""
    ab, ac, w = b - a, c - a, p - a
    n = np.cross(ab, ac)
    nn = np.einsum("ij,ij->i", n, n)
    nn_safe = np.where(nn > 0, nn, 1.0)
    u = np.einsum("ij,ij->i", np.cross(w, ac), n) / nn_safe
    v = np.einsum("ij,ij->i", np.cross(ab, w), n) / nn_safe
    inside = (u >= 0) & (v >= 0) & (u + v <= 1) & (nn > 0)
    cand_b = [np.stack([1 - u - v, u, v], 1)]
    cand_d = [np.where(inside, np.einsum("ij,ij->i", w, n) ** 2 / nn_safe, np.inf)]
    for i0, s0, s1 in ((0, a, b), (1, b, c), (2, c, a)):
        d = s1 - s0
        dd = np.einsum("ij,ij->i", d, d)
        t = np.clip(np.einsum("ij,ij->i", p - s0, d) / np.where(dd > 0, dd, 1.0), 0, 1)
        bb = np.zeros((len(p), 3))
        bb[:, i0], bb[:, (i0 + 1) % 3] = 1 - t, t
        cand_b.append(bb)
        cand_d.append(((p - s0 - t[:, None] * d) ** 2).sum(1))
    d2 = np.stack(cand_d)
    k = d2.argmin(0)
    rows = np.arange(len(p))
    return np.stack(cand_b)[k, rows], d2[k, rows]


def closest_points(points: np.ndarray, verts: np.ndarray, faces: np.ndarray, chunk: int = 256):
    """Closest point on a triangle mesh for every point, exact: (face, barycentrics, distance).

    Only faces whose bounding sphere comes within the nearest vertex's distance can hold the
    closest point; those are evaluated exactly."""
    tri = verts[faces]
    centre = tri.mean(1)
    radius = np.sqrt(((tri - centre[:, None]) ** 2).sum(2).max(1))
    best_f = np.empty(len(points), dtype=np.int64)
    best_b = np.empty((len(points), 3))
    best_d = np.empty(len(points))
    for lo in range(0, len(points), chunk):
        p = points[lo : lo + chunk]
        upper = np.sqrt(((p[:, None] - verts[None]) ** 2).sum(2).min(1))
        lower = np.sqrt(((p[:, None] - centre[None]) ** 2).sum(2)) - radius[None]
        pi, fi = np.nonzero(lower <= upper[:, None] * (1 + 1e-9) + 1e-15)
        bary, d2 = _closest_on_triangles(p[pi], *(tri[fi, k] for k in range(3)))
        order = np.lexsort((fi, d2, pi))  # per point: smallest distance, then lowest face
        first = order[np.r_[0, np.flatnonzero(np.diff(pi[order])) + 1]]
        best_f[lo + pi[first]] = fi[first]
        best_b[lo + pi[first]] = bary[first]
        best_d[lo + pi[first]] = np.sqrt(d2[first])
    return best_f, best_b, best_d


def geodesic_fps(v: np.ndarray, f: np.ndarray, count: int) -> np.ndarray:
    """Farthest-point samples by edge-graph geodesic distance (Dijkstra), from the top vertex."""
    e = np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1), axis=0)
    length = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    adj: list[list[tuple[int, float]]] = [[] for _ in range(len(v))]
    for (i, j), w in zip(e.tolist(), length.tolist()):
        adj[i].append((j, w))
        adj[j].append((i, w))
    dist = np.full(len(v), np.inf)
    picks = [int(np.argmax(v[:, 1]))]
    while True:
        d = np.full(len(v), np.inf)
        d[picks[-1]] = 0.0
        heap = [(0.0, picks[-1])]
        while heap:
            dv, x = heapq.heappop(heap)
            if dv > d[x]:
                continue
            for y, w in adj[x]:
                if dv + w < d[y]:
                    d[y] = dv + w
                    heapq.heappush(heap, (dv + w, y))
        dist = np.minimum(dist, d)
        if len(picks) == count:
            return np.array(picks)
        picks.append(int(np.argmax(dist)))


def random_similarity(rng: np.random.Generator, size: float) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    m = np.eye(4)
    m[:3, :3] = float(np.exp(rng.uniform(np.log(0.5), np.log(2.0)))) * r
    m[:3, 3] = rng.uniform(-1, 1, size=3) * size
    return m


def apply(m: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ m[:3, :3].T + m[:3, 3]


# --- warps: smooth, injective space maps in the character's own frame (Y up, facing +Z) ---------


def _softplus(z: np.ndarray, k: float) -> np.ndarray:
    return np.logaddexp(0, k * z) / k


class Frame:
    """Normalized coordinates of a character: centre of its bbox floor, height H."""

    def __init__(self, v: np.ndarray):
        lo, hi = v.min(0), v.max(0)
        self.lo, self.hi = lo, hi
        self.h = float(hi[1] - lo[1])
        self.cx, self.cz = float((lo[0] + hi[0]) / 2), float((lo[2] + hi[2]) / 2)
        self.lo, self.hi = lo, hi
        top = v[v[:, 1] > hi[1] - 0.12 * self.h]
        self.head = top.mean(0)
        mid = v[np.abs(v[:, 1] - (lo[1] + 0.55 * self.h)) < 0.08 * self.h]
        self.belly = mid.mean(0) if len(mid) else (lo + hi) / 2


def warp_limbs(fr: Frame, s: float):
    """Stretch (s > 0) or shrink (s < 0) everything beyond |x| > 0.12 H sideways (arms, wide parts).

    x' = x + s·g(x) with g odd and smooth, ≈ sign(x)·max(0, |x| − a); g' ∈ (0, 1], so the map is
    injective for s > −1."""
    a, k = 0.12 * fr.h, 12 / fr.h

    def phi(p):
        x = p[:, 0] - fr.cx
        out = p.copy()
        out[:, 0] = fr.cx + x + s * (_softplus(x - a, k) - _softplus(-x - a, k))
        return out

    return phi


def warp_legs(fr: Frame, s: float):
    """Shorter (s > 0) or longer (s < 0) parts below 45 % of the height (legs)."""
    y0 = fr.lo[1] + 0.45 * fr.h

    def phi(p):
        out = p.copy()
        out[:, 1] = p[:, 1] + s * _softplus(y0 - p[:, 1], 12 / fr.h)
        return out

    return phi


def _bulge(centre: np.ndarray, r: float, a: float, axes: np.ndarray):
    def phi(p):
        d = (p - centre) * axes
        g = np.exp(-(d**2).sum(1) / (2 * r * r))
        return p + a * g[:, None] * d

    return phi


def warp_belly(fr: Frame, s: float):
    """A fatter belly: radial bulge in the horizontal plane around the torso's centre."""
    return _bulge(fr.belly, 0.15 * fr.h, s, np.array([1.0, 0.0, 1.0]))


def warp_head(fr: Frame, s: float):
    """A bigger head: 3D bulge around the top 12 % of the character."""
    return _bulge(fr.head, 0.12 * fr.h, s, np.ones(3))


def warp_bend(fr: Frame, degrees: float):
    """A forward bend: rotation about the x axis through the hips, growing smoothly with height.

    The angle changes with height, so points far in front or behind the pivot get sheared; long
    characters (quadrupeds) get a proportionally smaller angle so that the map stays injective
    (Jacobian determinant > 0 over the bbox grown by 10 %)."""
    pivot = np.array([fr.cx, fr.lo[1] + 0.45 * fr.h, fr.cz])
    reach = max(fr.hi[2] - fr.cz, fr.cz - fr.lo[2]) + 0.1 * fr.h
    degrees = degrees * min(1.0, 0.5 * fr.h / reach)

    def phi(p):
        u = np.clip((p[:, 1] - pivot[1]) / (0.55 * fr.h), 0, 1)
        th = np.radians(degrees) * u * u * (3 - 2 * u)
        d = p - pivot
        c, s_ = np.cos(th), np.sin(th)
        out = p.copy()
        out[:, 1] = pivot[1] + c * d[:, 1] - s_ * d[:, 2]
        out[:, 2] = pivot[2] + s_ * d[:, 1] + c * d[:, 2]
        return out

    return phi


def warp_mix(fr: Frame, s: float):
    parts = [warp_limbs(fr, 0.5 * s), warp_legs(fr, 0.4 * s), warp_belly(fr, s), warp_head(fr, s)]

    def phi(p):
        for w in parts:
            p = w(p)
        return warp_bend(fr, 30 * s)(p)

    return phi


WARPS = {
    # name: (builder, {strength label: parameter})
    "identity": (lambda fr, s: lambda p: p.copy(), {"-": 0.0}),
    "limbs_longer": (warp_limbs, {"mild": 0.25, "strong": 0.6}),
    "limbs_shorter": (warp_limbs, {"strong": -0.4}),
    "legs_shorter": (warp_legs, {"mild": 0.2, "strong": 0.4}),
    "belly": (warp_belly, {"mild": 0.3, "strong": 0.7}),
    "head": (warp_head, {"mild": 0.3, "strong": 0.7}),
    "bend": (warp_bend, {"mild": 15.0, "strong": 30.0}),
    "mix": (warp_mix, {"mild": 0.5, "strong": 1.0}),
}


def jacobian_min_det(phi, points: np.ndarray, h: float) -> float:
    """Smallest Jacobian determinant of `phi` at `points` (central differences, step h)."""
    cols = []
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        cols.append((phi(points + e) - phi(points - e)) / (2 * h))
    jac = np.stack(cols, axis=2)
    return float(np.linalg.det(jac).min())


# --- one case -----------------------------------------------------------------------------------


@dataclasses.dataclass
class Case:
    source: str
    warp: str
    strength: str
    seed: int


def all_cases(sources: list[str]) -> list[Case]:
    out = []
    for si, s in enumerate(sources):
        for wi, (name, (_, levels)) in enumerate(WARPS.items()):
            for li, label in enumerate(levels):
                out.append(Case(s, name, label, 1000 * si + 10 * wi + li))
    return out


def _dense(joints: np.ndarray, weights: np.ndarray, count: int) -> np.ndarray:
    d = np.zeros((len(joints), count))
    rows = np.repeat(np.arange(len(joints)), joints.shape[1])
    np.add.at(d, (rows, joints.ravel().astype(np.int64)), weights.ravel().astype(np.float64))
    return d


def _source_dense(rig: cvp_rs.Rig) -> np.ndarray:
    d = _dense(rig.joints, rig.weights, rig.joint_count)
    return d / np.where(d.sum(1, keepdims=True) > 0, d.sum(1, keepdims=True), 1)


def _variant(tr: cvp_rs.Transfer, joints: np.ndarray, dense: np.ndarray) -> cvp_rs.Transfer:
    """The transferred rig with other joint positions and weights (bind orientations, clips and
    armature kept), as the ground truth and the baseline are defined."""
    inv_arm = np.linalg.inv(tr.armature)
    bind = tr.bind.copy()
    bind[:, :3, 3] = apply(inv_arm, joints)
    wj, ww = top_k_weights(dense, tr.weights.shape[1])
    return dataclasses.replace(tr, joints=joints, bind=bind, weight_joints=wj, weights=ww)


def _posed_frames(rig: cvp_rs.Rig, n: int) -> list[np.ndarray]:
    """The first `n` vertices posed at FRAMES_PER_CLIP times of every clip, in world coordinates."""
    out = []
    for clip in rig.clips:
        starts = [float(ch.times[0]) for ch in clip.channels if len(ch.times)]
        t0 = min(starts) if starts else 0.0
        for t in np.linspace(t0, t0 + clip.duration, FRAMES_PER_CLIP):
            out.append(rig.to_world(posed_positions(rig, clip, float(t))[:n]))
    return out


def run_case(case: Case, workdir: Path) -> dict:
    rig = cvp_rs.load_rig(SOURCES / case.source)
    surf = rig.surface()
    sw = rig.to_world(surf.main_positions)
    fr = Frame(sw)
    builder, levels = WARPS[case.warp]
    phi = builder(fr, levels[case.strength])
    rng = np.random.default_rng(case.seed)
    sim = random_similarity(rng, fr.h)

    rv, rf = remesh(sw, surf.main_faces)
    raw_world = rig.to_world(rig.positions)
    gt_face, gt_bary, gt_dist = closest_points(rv, raw_world, rig.faces)
    target_pos = apply(sim, phi(rv))
    target = cvp_rs.Mesh(
        f"{case.source}:{case.warp}:{case.strength}.obj", target_pos, rf, np.zeros(len(rv), int), ["t"]
    )
    diag = float(np.linalg.norm(target_pos.max(0) - target_pos.min(0)))

    if FEATURES["count"] == "suggest":
        # No pair from the ground truth: cvp_rs.suggest_features on the moved, warped target.
        pairs = cvp_rs.suggest_features(rig, target)
    else:
        picks = geodesic_fps(sw, surf.main_faces, int(FEATURES["count"]))
        images = apply(sim, phi(sw[picks]))
        tgt_vertex = [int(np.argmin(((target_pos - p) ** 2).sum(1))) for p in images]
        data = {
            "format": "cvp-features/1",
            "pairs": [
                {"name": f"fps{i}", "source": int(surf.raw_of_main_vertex[m]), "target": t}
                for i, (m, t) in enumerate(zip(picks, tgt_vertex))
            ],
        }
        pairs = cvp_rs.parse_features(data, rig, target, path=f"{case.source}:{case.warp}")

    src_dense = _source_dense(rig)
    gt_dense = np.einsum("nk,nkj->nj", gt_bary, src_dense[rig.faces[gt_face]])
    gt_joints = apply(sim, phi(rig.to_world(rig.bind_positions)))

    t = time.perf_counter()
    tr = cvp_rs.transfer(rig, target, pairs, **TRANSFER_OPTIONS)
    t_cvp = time.perf_counter() - t

    # Baseline: affine alignment by the features, joints through it, closest-point weights.
    t = time.perf_counter()
    fs = rig.to_world(rig.positions[pairs.source_vertex])
    ft = target_pos[pairs.target_vertex]
    sol, *_ = np.linalg.lstsq(np.hstack([fs, np.ones((len(fs), 1))]), ft, rcond=None)
    aff = np.eye(4)
    aff[:3, :] = sol.T
    b_joints = apply(aff, rig.to_world(rig.bind_positions))
    b_face, b_bary, _ = closest_points(target_pos, apply(aff, raw_world), rig.faces)
    b_dense = np.einsum("nk,nkj->nj", b_bary, src_dense[rig.faces[b_face]])
    t_base = time.perf_counter() - t

    n = len(target_pos)
    gt_tr = _variant(tr, gt_joints, gt_dense)
    base_tr = _variant(tr, b_joints, b_dense)
    gt_wj, gt_ww = gt_tr.weight_joints[:n], gt_tr.weights[:n]
    gt_w = _dense(gt_wj, gt_ww, rig.joint_count)
    posed = {}
    for label, variant in (("cvp", tr), ("gt", gt_tr), ("base", base_tr)):
        path = workdir / f"{label}.glb"
        variant.save(path)
        posed[label] = _posed_frames(cvp_rs.load_rig(path), n)

    def metrics(joints, wj, ww, frames) -> dict:
        je = np.linalg.norm(joints - gt_joints, axis=1) / diag
        wl1 = np.abs(_dense(wj[:n], ww[:n], rig.joint_count) - gt_w).sum(1)
        sq = [((a - b) ** 2).sum(1).mean() for a, b in zip(frames, posed["gt"])]
        return {
            "joint_median": float(np.median(je)),
            "joint_max": float(je.max()),
            "weight_l1": float(wl1.mean()),
            "posed_rms": float(np.sqrt(np.mean(sq)) / diag) if sq else float("nan"),
        }

    cvp = metrics(tr.joints, tr.weight_joints, tr.weights, posed["cvp"])
    base = metrics(b_joints, base_tr.weight_joints, base_tr.weights, posed["base"])
    return {
        "source": case.source.removesuffix(".glb"),
        "warp": case.warp,
        "strength": case.strength,
        "target_vertices": n,
        "source_vertices": len(sw),
        "min_jacobian": jacobian_min_det(phi, sw, 1e-4 * fr.h),
        "remesh_offset_max": float(gt_dist.max() / diag),
        "frames": len(posed["gt"]),
        "time_cvp_s": t_cvp,
        "time_baseline_s": t_base,
        **{f"cvp_{k}": v for k, v in cvp.items()},
        **{f"base_{k}": v for k, v in base.items()},
    }


# --- report -------------------------------------------------------------------------------------

COLUMNS = ["joint_median", "joint_max", "weight_l1", "posed_rms"]


def _pct(x: float) -> str:
    return f"{100 * x:.2f}%"


def markdown(rows: list[dict]) -> str:
    out = io.StringIO()
    out.write(
        "| source | warp | strength | target V | joint median cvp / base | joint max cvp / base "
        "| weight L1 cvp / base | posed RMS cvp / base | cvp time |\n"
    )
    out.write("|---|---|---|---|---|---|---|---|---|\n")
    for r in rows:
        if "error" in r:
            out.write(
                f"| {r['source']} | {r['warp']} | {r['strength']} | — | error: {r['error']} | | | | |\n"
            )
            continue
        cells = []
        for k in COLUMNS:
            c, b = r[f"cvp_{k}"], r[f"base_{k}"]
            f = (lambda x: f"{x:.3f}") if k == "weight_l1" else _pct
            cells.append(f"{f(c)} / {f(b)}")
        out.write(
            f"| {r['source']} | {r['warp']} | {r['strength']} | {r['target_vertices']} | "
            + " | ".join(cells)
            + f" | {r['time_cvp_s']:.2f} s |\n"
        )
    ok = [r for r in rows if "error" not in r]
    out.write("\nSummary over all cases; ratio = baseline ÷ cvp-rs, median over the strong warps:\n\n")
    out.write(
        "| metric | goal | cases meeting it | cvp-rs median [worst] | baseline median | ratio (strong) |\n"
    )
    out.write("|---|---|---|---|---|---|\n")
    strong = [r for r in ok if r["strength"] == "strong"]
    for k in COLUMNS:
        c = np.array([r[f"cvp_{k}"] for r in ok])
        b = np.array([r[f"base_{k}"] for r in ok])
        ratio = (
            np.median([r[f"base_{k}"] / max(r[f"cvp_{k}"], 1e-12) for r in strong])
            if strong
            else float("nan")
        )
        f = (lambda x: f"{x:.3f}") if k == "weight_l1" else _pct
        out.write(
            f"| {k} | ≤ {f(GOALS[k])} | {int((c <= GOALS[k]).sum())}/{len(c)} | {f(float(np.median(c)))} "
            f"[{f(float(c.max()))}] | {f(float(np.median(b)))} | {ratio:.1f}× |\n"
        )
    return out.getvalue()


# --- posed targets (issue 25; METHOD.md §7) -----------------------------------------------------
#
# Φ = the source's own skinning at one frame of one of its clips, then a remesh and a similarity.
# Truth for the output posed at time t by clip k: the source posed by clip k at t, at the surface
# point each target vertex came from (face, barycentrics on the posed surface), moved by the same
# similarity. The output is written, read back and posed by its own channels (cvp_rs.pose).

#: Posed targets per source, and the clip samples searched for them.
POSED_PER_SOURCE = 3
POSE_SEARCH_SAMPLES = 41
#: A frame whose posed main surface has more crossing face pairs than this share of its faces (or
#: than the bind pose has) is self-contact (rolled up, folded), not a pose one models a character
#: in; so is one whose height (world Y extent) leaves this range of the bind pose's (lying down).
SELF_CONTACT_SHARE = 0.02
UPRIGHT_HEIGHT = (0.8, 1.25)
#: Issue 25's goals: posed RMS (root drift removed) median and worst over the posed cases.
POSED_GOALS = {"median": 0.005, "worst": 0.015}
#: The transfers of one case: keyword arguments (the core's modes and today's behaviour).
POSED_TRANSFERS = {
    "cvp": {},
    "today": {"rest_correction": False},
    "rest_source": {"rest": "source"},
    "normalized": {"normalize_pose": True},
}
if "refine_pose" in inspect.signature(cvp_rs.transfer).parameters:
    POSED_TRANSFERS["refine"] = {"refine_pose": "always"}  # the second pass against the re-posed target
#: The control case per source: the target in the source's own bind pose (no pose to correct).
BIND_POSE = "(bind)"
#: Ablations of the cvp output: one ingredient replaced by its ground truth (see run_posed_case).
ABLATIONS = {
    "fix_armature": "the armature's rotation the true one (world bind frames and joints kept)",
    "fix_frames": "every joint's world bind rotation the true one (armature, joints, weights kept)",
    "fix_armature_frames": "both of the above",
    "fix_joints": "joint positions the true ones",
    "fix_weights": "weights the true ones",
    "level_trunk": "no ground truth: the trunk's correction folded into the armature (see _ablations)",
    "fix_all": "armature rotation and scale, bind frames, joints, weights all true (the writer's rules left)",
}


@dataclasses.dataclass
class PosedCase:
    source: str
    clip: str
    time: float
    score: float  # mean displacement from the bind pose after the best rigid fit, over the diagonal
    crossings: int  # crossing face pairs of the posed main surface
    seed: int


def clip_times(clip: cvp_rs.Clip, count: int) -> np.ndarray:
    starts = [float(ch.times[0]) for ch in clip.channels if len(ch.times)]
    t0 = min(starts) if starts else 0.0
    return np.linspace(t0, t0 + clip.duration, count)


def bind_clip(rig: cvp_rs.Rig) -> cvp_rs.Clip:
    """A one-key clip holding every joint at its bind pose (the IBMs' pose, not the nodes')."""
    t, q, s = rig.bind_local_trs()
    channels = [
        Channel(
            int(rig.joint_nodes[j]), j, path, "LINEAR", np.zeros(1, np.float32), v[j][None].astype(np.float32)
        )
        for j in range(rig.joint_count)
        for path, v in (("translation", t), ("rotation", q), ("scale", s))
    ]
    return Clip(BIND_POSE, 0.0, channels)


def rigid_residual(p: np.ndarray, q: np.ndarray) -> float:
    """Mean distance between corresponding points after the best rotation + translation of p onto q."""
    pc, qc = p - p.mean(0), q - q.mean(0)
    u, _, vt = np.linalg.svd(pc.T @ qc)
    d = np.sign(np.linalg.det(u @ vt))
    return float(np.linalg.norm(pc @ (u @ np.diag([1.0, 1.0, d]) @ vt) - qc, axis=1).mean())


def _segment_crosses(p, q, a, b, c) -> np.ndarray:
    """Does segment p→q cross the interior of triangle (a, b, c)? (Möller–Trumbore, row-wise)."""
    d, e1, e2 = q - p, b - a, c - a
    h = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, h)
    ok = np.abs(det) > 1e-300
    inv = 1 / np.where(ok, det, 1)
    s = p - a
    u = np.einsum("ij,ij->i", s, h) * inv
    qq = np.cross(s, e1)
    w = np.einsum("ij,ij->i", d, qq) * inv
    t = np.einsum("ij,ij->i", e2, qq) * inv
    return ok & (u > 0) & (w > 0) & (u + w < 1) & (t > 0) & (t < 1)


def self_crossings(v: np.ndarray, f: np.ndarray, chunk: int = 512) -> int:
    """Face pairs sharing no vertex that cross (an edge of one through the other's interior)."""
    tri = v[f]
    lo, hi = tri.min(1), tri.max(1)
    count = 0
    for a0 in range(0, len(f), chunk):
        a = np.arange(a0, min(a0 + chunk, len(f)))
        near = (lo[a, None] <= hi[None]).all(2) & (hi[a, None] >= lo[None]).all(2)
        near &= a[:, None] < np.arange(len(f))[None]
        ai, bi = np.nonzero(near)
        ai = a[ai]
        apart = ~(f[ai][:, :, None] == f[bi][:, None, :]).any((1, 2))
        ai, bi = ai[apart], bi[apart]
        hit = np.zeros(len(ai), bool)
        for x, y in ((ai, bi), (bi, ai)):
            for k in range(3):
                hit |= _segment_crosses(tri[x, k], tri[x, (k + 1) % 3], *(tri[y, m] for m in range(3)))
        count += int(hit.sum())
    return count


def pick_poses(rig: cvp_rs.Rig, count: int) -> list[tuple[str, float, float, int]]:
    """(clip, time, score, crossings) of `count` strongly and differently posed frames.

    Candidates: POSE_SEARCH_SAMPLES times of every clip, upright (UPRIGHT_HEIGHT). A frame's
    distance from a pose is the mean vertex displacement after the best rigid fit (whole-body
    motion does not count), over the bind diagonal; each pick maximizes min(distance from the bind
    pose, distance from every earlier pick) among the frames without self-contact
    (SELF_CONTACT_SHARE): the strongest pose first, then the most different strong ones.
    Deterministic."""
    surf = rig.surface()
    m, faces = surf.raw_of_main_vertex, surf.main_faces
    bind = rig.to_world(rig.positions)[m]
    diag = float(np.linalg.norm(bind.max(0) - bind.min(0)))
    height = float(np.ptp(bind[:, 1]))
    cand, poses = [], []
    for clip in rig.clips:
        for t in clip_times(clip, POSE_SEARCH_SAMPLES):
            p = rig.to_world(posed_positions(rig, clip, float(t)))[m]
            if UPRIGHT_HEIGHT[0] <= np.ptp(p[:, 1]) / height <= UPRIGHT_HEIGHT[1]:
                cand.append((clip.name, float(t)))
                poses.append(p)
    score = np.array([rigid_residual(p, bind) for p in poses]) / diag
    limit = max(self_crossings(bind, faces), int(SELF_CONTACT_SHARE * len(faces)))
    crossings: dict[int, int] = {}
    objective = score.copy()
    picks: list[tuple[str, float, float, int]] = []
    while len(picks) < count:
        for i in np.argsort(-objective, kind="stable"):
            if objective[i] <= 0:
                return picks
            if i not in crossings:
                crossings[i] = self_crossings(poses[i], faces)
            if crossings[i] <= limit:
                break
        else:
            return picks
        picks.append((cand[i][0], cand[i][1], float(score[i]), crossings[i]))
        apart = np.array([rigid_residual(p, poses[i]) for p in poses]) / diag
        objective = np.minimum(objective, apart)
    return picks


def posed_cases(sources: list[str], control: bool = True) -> list[PosedCase]:
    """POSED_PER_SOURCE picked poses per source, then (`control`) one bind-pose case per source."""
    out, controls = [], []
    for i, s in enumerate(sources):
        # Seeds by the source's place among the single-part sources: a subset run has the same cases.
        si = SINGLE_PART_SOURCES.index(s) if s in SINGLE_PART_SOURCES else len(SINGLE_PART_SOURCES) + i
        rig = cvp_rs.load_rig(SOURCES / s)
        for k, (clip, t, score, crossings) in enumerate(pick_poses(rig, POSED_PER_SOURCE)):
            out.append(PosedCase(s, clip, t, score, crossings, 25000 + 100 * si + k))
        if control:
            controls.append(PosedCase(s, BIND_POSE, 0.0, 0.0, 0, 25000 + 100 * si + 99))
    return out + controls


def _rotation(m: np.ndarray) -> np.ndarray:
    """The rotation part (polar factor) of the 3×3 block(s) of `m`."""
    u, _, vt = np.linalg.svd(m[..., :3, :3])
    return u @ vt


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angles in degrees between rotation matrices a and b (broadcast)."""
    c = (np.einsum("...ij,...ij->...", a, b) - 1) / 2
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def _global_pose(rig: cvp_rs.Rig, clip: cvp_rs.Clip, t: float) -> np.ndarray:
    """(J, 4, 4) joint globals in skin space at time t (the FK posed_positions skins with)."""
    return forward_kinematics(trs_to_matrix(*local_pose(rig, clip, t)), rig.joint_parents)


def _similarity(rotation: np.ndarray, scale: float, translation: np.ndarray) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = scale * rotation
    m[:3, 3] = translation
    return m


def _depth(parents: np.ndarray, j: int) -> int:
    d = 0
    while parents[j] >= 0:
        j, d = parents[j], d + 1
    return d


def _ablations(tr: cvp_rs.Transfer, world: np.ndarray, true_frames: np.ndarray, gt_joints, gt_wj, gt_ww):
    """The cvp output with one ingredient at a time replaced by its ground truth (ABLATIONS).

    World bind frames M_j = armature · bind_j; a true frame keeps M_j's own stretch (its polar
    factor) and takes the true rotation. A true armature rotation keeps the world bind frames, so
    only the frame the keys play in changes; ``fix_all`` also takes the true armature scale."""
    a = tr.armature
    sc = float(np.cbrt(np.linalg.det(a[:3, :3])))
    world_bind = a[None] @ tr.bind
    stretch = np.swapaxes(_rotation(world_bind), 1, 2) @ world_bind[:, :3, :3]
    fixed = world_bind.copy()
    fixed[:, :3, :3] = true_frames @ stretch
    true_arm = _similarity(_rotation(world), sc, a[:3, 3])
    sc_w = float(np.cbrt(np.linalg.det(world[:3, :3])))
    all_true = fixed.copy()
    all_true[:, :3, :3] *= sc_w / sc
    all_true[:, :3, 3] = gt_joints

    def rebind(armature, wb, **kw):
        return dataclasses.replace(tr, armature=armature, bind=np.linalg.inv(armature)[None] @ wb, **kw)

    wj, ww = gt_wj, gt_ww  # per target vertex, like Transfer.weights
    moved = world_bind.copy()
    moved[:, :3, 3] = gt_joints
    # A candidate the core could use (no ground truth): take the trunk as standing in the source's
    # rest orientation. From the root with the most descendants, follow the child with the most
    # descendants down to the first joint whose correction came off a ring of >= 20 vertices; fold
    # its correction into the armature's rotation (world bind frames kept).
    parents = tr.source.joint_parents
    size = np.ones(len(parents))
    for j in sorted(range(len(parents)), key=lambda j: -_depth(parents, j)):
        if parents[j] >= 0:
            size[parents[j]] += size[j]
    ring = {e["joint"]: e["ring_vertices"] for e in tr.report["rest_pose"]["corrections"]}
    j = max(np.flatnonzero(parents < 0), key=lambda r: size[r])
    while ring[tr.source.joint_names[j]] < 20 and (parents == j).any():
        j = max(np.flatnonzero(parents == j), key=lambda c: size[c])
    level = _similarity(_rotation(a) @ quat_to_matrix(tr.rest_correction[j]), sc, a[:3, 3])
    return {
        "level_trunk": rebind(level, world_bind),
        "fix_armature": rebind(true_arm, world_bind),
        "fix_frames": rebind(a, fixed),
        "fix_armature_frames": rebind(true_arm, fixed),
        "fix_joints": rebind(a, moved, joints=gt_joints),
        "fix_weights": dataclasses.replace(tr, weight_joints=wj, weights=ww),
        "fix_all": rebind(
            _similarity(_rotation(world), sc_w, world[:3, 3]),
            all_true,
            joints=gt_joints,
            weight_joints=wj,
            weights=ww,
        ),
    }


def _swing_twist(
    rig: cvp_rs.Rig, true_frames: np.ndarray, frames: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(swing, twist) in degrees of each joint's frame error (`frames` against `true_frames`),
    twist about the bone: towards the mean of the joint's children at bind (a leaf: away from its
    parent), as the true frame carries it."""
    bind = rig.bind_matrices
    q = matrix_to_quat(frames @ np.swapaxes(true_frames, 1, 2))  # world error rotations, xyzw
    swing, twist = np.zeros(len(q)), np.zeros(len(q))
    for j, p in enumerate(rig.joint_parents):
        kids = np.flatnonzero(rig.joint_parents == j)
        if len(kids):
            d = bind[kids, :3, 3].mean(0) - bind[j, :3, 3]
        else:
            d = bind[j, :3, 3] - (bind[p, :3, 3] if p >= 0 else 0)
        if np.linalg.norm(d) == 0:
            swing[j] = np.degrees(2 * np.arccos(min(1.0, abs(q[j, 3]))))
            continue
        a = true_frames[j] @ (_rotation(bind[j]).T @ d)
        a /= np.linalg.norm(a)
        along = float(q[j, :3] @ a)
        twist[j] = np.degrees(2 * abs(np.arctan2(along, q[j, 3])))
        twist[j] = min(twist[j], 360 - twist[j])
        swing[j] = np.degrees(2 * np.arccos(min(1.0, np.hypot(q[j, 3], along))))
    return swing, twist


def run_posed_case(case: PosedCase, workdir: Path) -> tuple[dict, dict]:
    """(table row, per-joint diagnosis) of one posed case."""
    rig = cvp_rs.load_rig(SOURCES / case.source)
    surf = rig.surface()
    m = surf.raw_of_main_vertex
    sw = rig.to_world(surf.main_positions)
    clip = bind_clip(rig) if case.clip == BIND_POSE else {c.name: c for c in rig.clips}[case.clip]
    posed_raw = rig.to_world(posed_positions(rig, clip, case.time))
    posed_main = posed_raw[m]
    sim = random_similarity(np.random.default_rng(case.seed), Frame(sw).h)

    rv, rf = remesh(posed_main, surf.main_faces)
    gt_face, gt_bary, gt_dist = closest_points(rv, posed_raw, rig.faces)
    target_pos = apply(sim, rv)
    n = len(target_pos)
    target = cvp_rs.Mesh(
        f"{case.source}:posed:{case.clip}@{case.time:.3f}.obj", target_pos, rf, np.zeros(n, int), ["t"]
    )
    diag = float(np.linalg.norm(target_pos.max(0) - target_pos.min(0)))

    picks = geodesic_fps(sw, surf.main_faces, int(FEATURES["count"]))
    images = apply(sim, posed_main[picks])
    tgt_vertex = [int(np.argmin(((target_pos - p) ** 2).sum(1))) for p in images]
    data = {
        "format": "cvp-features/1",
        "pairs": [
            {"name": f"fps{i}", "source": int(m[p]), "target": t}
            for i, (p, t) in enumerate(zip(picks, tgt_vertex))
        ],
    }
    pairs = cvp_rs.parse_features(data, rig, target, path=f"{case.source}:posed")

    # Truth: joints at the pose (the source's FK at t* applied to the bind joints), weights of the
    # surface points, every frame of every clip at the surface points.
    world = sim @ rig.skin_to_world
    g_star = _global_pose(rig, clip, case.time)
    true_frames = _rotation(world[None] @ g_star)
    gt_joints = apply(world, g_star[:, :3, 3])
    src_dense = _source_dense(rig)
    gt_dense = np.einsum("nk,nkj->nj", gt_bary, src_dense[rig.faces[gt_face]])
    frames = [(c, float(t)) for c in rig.clips for t in clip_times(c, FRAMES_PER_CLIP)]
    truth = np.stack(
        [
            apply(
                sim,
                np.einsum(
                    "nk,nkd->nd", gt_bary, rig.to_world(posed_positions(rig, c, t))[rig.faces[gt_face]]
                ),
            )
            for c, t in frames
        ]
    )

    trs, times = {}, {}
    for label, options in POSED_TRANSFERS.items():
        t = time.perf_counter()
        trs[label] = cvp_rs.transfer(rig, target, pairs, **{**TRANSFER_OPTIONS, **options})
        times[label] = time.perf_counter() - t
    # Baseline: affine alignment by the features, joints through it, closest-point weights, the
    # source's bind orientations (today's transfer's).
    fs = rig.to_world(rig.positions[pairs.source_vertex])
    sol, *_ = np.linalg.lstsq(
        np.hstack([fs, np.ones((len(fs), 1))]), target_pos[pairs.target_vertex], rcond=None
    )
    aff = np.eye(4)
    aff[:3, :] = sol.T
    b_joints = apply(aff, rig.to_world(rig.bind_positions))
    b_face, b_bary, _ = closest_points(target_pos, apply(aff, rig.to_world(rig.positions)), rig.faces)
    b_dense = np.einsum("nk,nkj->nj", b_bary, src_dense[rig.faces[b_face]])
    gt_wj, gt_ww = top_k_weights(gt_dense, trs["cvp"].weights.shape[1])
    variants = {
        **trs,
        "base": _variant(trs["today"], b_joints, b_dense),
        **_ablations(trs["cvp"], world, true_frames, gt_joints, gt_wj, gt_ww),
    }

    posed, self_rms = {}, {}
    for label, variant in variants.items():
        path = workdir / f"posed_{label}.glb"
        variant.save(path)
        out = cvp_rs.load_rig(path)
        by_name = {c.name: c for c in out.clips}
        if clip.name in by_name:  # the output at the target's own frame: the target itself?
            own = out.to_world(posed_positions(out, by_name[clip.name], case.time))[:n] - target_pos
            self_rms[label] = float(np.sqrt(((own - own.mean(0)) ** 2).sum(1).mean()) / diag)
            self_rms[f"{label}_raw"] = float(np.sqrt((own**2).sum(1).mean()) / diag)
        posed[label] = np.stack(
            [out.to_world(posed_positions(out, by_name[c.name], t))[:n] for c, t in frames]
        )
    # Floor: the ground-truth weights and the true bind frames (the source's globals at t*),
    # skinned here: what linear blend skinning itself leaves.
    to_star = np.linalg.inv(world[None] @ g_star)
    posed["floor"] = np.stack(
        [
            linear_blend_skinning(
                target_pos, gt_wj.astype(np.int64), gt_ww, world[None] @ _global_pose(rig, c, t), to_star
            )
            for c, t in frames
        ]
    )

    gt_w = _dense(gt_wj, gt_ww, rig.joint_count)
    row = {
        "source": case.source.removesuffix(".glb"),
        "clip": case.clip,
        "time": case.time,
        "pose_score": case.score,
        "crossings": case.crossings,
        "target_vertices": n,
        "frames": len(frames),
        "remesh_offset_max": float(gt_dist.max() / diag),
        **{f"time_{k}_s": v for k, v in times.items()},
    }
    row.update({f"{k}_self_rms": v for k, v in self_rms.items()})
    sq_vertex = {}
    for label, p in posed.items():
        d = p - truth  # (frames, n, 3)
        dr = d - d.mean(1, keepdims=True)  # root drift removed: the mean translation per frame
        sq_vertex[label] = (dr**2).sum(2).mean(0)
        row[f"{label}_posed_rms"] = float(np.sqrt((dr**2).sum(2).mean()) / diag)
        row[f"{label}_posed_rms_raw"] = float(np.sqrt((d**2).sum(2).mean()) / diag)
        row[f"{label}_posed_frame_worst"] = float(np.sqrt((dr**2).sum(2).mean(1).max()) / diag)
    for label in ("cvp", "today", "base"):
        v = variants[label]
        je = np.linalg.norm(v.joints - gt_joints, axis=1) / diag
        wl1 = np.abs(_dense(v.weight_joints[:n], v.weights[:n], rig.joint_count) - gt_w).sum(1)
        row[f"{label}_joint_median"] = float(np.median(je))
        row[f"{label}_joint_max"] = float(je.max())
        row[f"{label}_weight_l1"] = float(wl1.mean())
    # The surface map the corrections are read off: each target vertex's image on the source
    # (bind pose) against the point it came from, over the source's bind diagonal.
    raw_world = rig.to_world(rig.positions)
    src_diag = float(np.linalg.norm(sw.max(0) - sw.min(0)))
    true_point = np.einsum("nk,nkd->nd", gt_bary, raw_world[rig.faces[gt_face]])
    map_error = np.linalg.norm(
        trs["cvp"].cross_map.target_to_source.interpolate(raw_world) - true_point, axis=1
    )
    map_error = np.nan_to_num(map_error, nan=src_diag) / src_diag
    row["map_error_median"] = float(np.median(map_error))
    row["map_error_p90"] = float(np.quantile(map_error, 0.9))
    # The modes change the default pose / bind mesh, not the animation: the same frames?
    for label in ("rest_source", "normalized"):
        diff = np.linalg.norm(posed[label] - posed["cvp"], axis=2)
        row[f"{label}_vs_cvp_max"] = float(diff.max() / diag)
        row[f"{label}_vs_cvp_rms"] = float(np.sqrt((diff**2).mean()) / diag)

    # Diagnosis: per joint, the true rotation of its bone (posed global · inverse bind), the
    # correction, and the angle between the output's world bind frame and the true one.
    cvp = trs["cvp"]
    corr = {e["joint"]: e for e in cvp.report["rest_pose"]["corrections"]}
    dominant = gt_dense.argmax(1)
    share = np.bincount(dominant, weights=sq_vertex["cvp"], minlength=rig.joint_count)
    share = share / max(share.sum(), 1e-300)
    sc_true = float(np.cbrt(np.linalg.det(world[:3, :3])))
    sc_out = float(np.cbrt(np.linalg.det(cvp.armature[:3, :3]))) * root_translation_scale(cvp)
    row["armature_rotation_error_deg"] = float(_angle(_rotation(cvp.armature), _rotation(world)))
    row["root_translation_scale_ratio"] = sc_out / sc_true
    frame_error = {
        label: _angle(_rotation(trs[label].armature[None] @ trs[label].bind), true_frames)
        for label in ("cvp", "today")
    }
    row["frame_error_weighted_deg"] = float((gt_dense.mean(0) * frame_error["cvp"]).sum())
    row["today_frame_error_weighted_deg"] = float((gt_dense.mean(0) * frame_error["today"]).sum())
    swing, twist = _swing_twist(rig, true_frames, _rotation(cvp.armature[None] @ cvp.bind))
    joints = [
        {
            "joint": name,
            "parent": rig.joint_names[rig.joint_parents[j]] if rig.joint_parents[j] >= 0 else "",
            "weight_share": float(gt_dense[:, j].mean()),
            "error_share": float(share[j]),
            "true_rotation_deg": float(
                _angle(_rotation(g_star[j] @ rig.inverse_bind_matrices[j]), np.eye(3))
            ),
            "correction_deg": float(corr[name]["degrees"]),
            "kind": corr[name]["kind"],
            "ring_vertices": int(corr[name]["ring_vertices"]),
            "frame_error_deg": float(frame_error["cvp"][j]),
            "frame_error_today_deg": float(frame_error["today"][j]),
            "frame_error_swing_deg": float(swing[j]),
            "frame_error_twist_deg": float(twist[j]),
            "joint_error": float(np.linalg.norm(cvp.joints[j] - gt_joints[j]) / diag),
            "map_error": float(map_error[dominant == j].mean()) if (dominant == j).any() else 0.0,
        }
        for j, name in enumerate(rig.joint_names)
    ]
    diagnosis = {
        "case": f"{row['source']} {case.clip.split('|')[-1]} @ {case.time:.2f}",
        "control": case.clip == BIND_POSE,
        "armature_rotation_error_deg": row["armature_rotation_error_deg"],
        "root_translation_scale_ratio": row["root_translation_scale_ratio"],
        "joints": joints,
    }
    return row, diagnosis


def _posed_summary(out: io.StringIO, rows: list[dict], labels: list[str]) -> None:
    out.write(
        "| variant | posed RMS median [worst] | no drift removal median [worst] "
        "| today ÷ variant (median) | at the target's own frame median [worst] |\n"
    )
    out.write("|---|---|---|---|---|\n")
    for label in labels:
        c = np.array([r[f"{label}_posed_rms"] for r in rows])
        raw = np.array([r[f"{label}_posed_rms_raw"] for r in rows])
        own = np.array([r[f"{label}_self_rms"] for r in rows if f"{label}_self_rms" in r])
        ratio = np.median([r["today_posed_rms"] / max(r[f"{label}_posed_rms"], 1e-12) for r in rows])
        what = f" ({ABLATIONS[label]})" if label in ABLATIONS else ""
        out.write(
            f"| {label}{what} | {_pct(float(np.median(c)))} [{_pct(float(c.max()))}] | "
            f"{_pct(float(np.median(raw)))} [{_pct(float(raw.max()))}] | {ratio:.1f}× | "
            + (f"{_pct(float(np.median(own)))} [{_pct(float(own.max()))}]" if len(own) else "—")
            + " |\n"
        )


def posed_markdown(rows: list[dict], diagnoses: list[dict]) -> str:
    out = io.StringIO()
    out.write(
        "Posed RMS: every clip's frames (root drift removed: the mean translation between output and "
        "truth per frame), over the target's bbox diagonal. *today* = `rest_correction=False`; *base* "
        "= align + closest point (the source's bind orientations); *floor* = ground-truth weights "
        "with the true bind frames, skinned directly (what linear blend skinning leaves). *pose* = "
        "mean displacement of the picked frame from the bind pose after a rigid fit. *armature °* = "
        "rotation error of the output's armature against the true similarity; *root scale* = root "
        "translation keys' world scale over the true one. *at the target's own frame*: the output "
        "posed by the target's own clip and time against the target itself (no ground truth needed; "
        "drift removed). *map error*: each target vertex's image on "
        "the source (cvp's surface map) against the point it came from, over the source's diagonal. "
        "Last column: largest distance of "
        '`rest="source"` / `normalize_pose=True` from the default output, any vertex, any frame.\n\n'
    )
    out.write(
        "| source | clip @ t | pose | target V | posed RMS cvp / today / base / floor | no drift removal "
        "cvp / today | worst frame cvp | joint median cvp / base | joint max cvp / base | weight L1 "
        "cvp / base | map error median / p90 | armature ° | root scale | rest=source / normalized vs cvp |\n"
    )
    out.write("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n")
    for r in rows:
        clip = r["clip"].split("|")[-1]
        if "error" in r:
            out.write(
                f"| {r['source']} | {clip} @ {r['time']:.2f} | | | error: {r['error']} |" + " |" * 8 + "\n"
            )
            continue
        out.write(
            f"| {r['source']} | {clip} @ {r['time']:.2f} | {_pct(r['pose_score'])} "
            f"| {r['target_vertices']} | "
            + " / ".join(_pct(r[f"{k}_posed_rms"]) for k in ("cvp", "today", "base", "floor"))
            + f" | {_pct(r['cvp_posed_rms_raw'])} / {_pct(r['today_posed_rms_raw'])}"
            + f" | {_pct(r['cvp_posed_frame_worst'])}"
            + f" | {_pct(r['cvp_joint_median'])} / {_pct(r['base_joint_median'])}"
            + f" | {_pct(r['cvp_joint_max'])} / {_pct(r['base_joint_max'])}"
            + f" | {r['cvp_weight_l1']:.3f} / {r['base_weight_l1']:.3f}"
            + f" | {_pct(r['map_error_median'])} / {_pct(r['map_error_p90'])}"
            + f" | {r['armature_rotation_error_deg']:.1f} | {r['root_translation_scale_ratio']:.2f}"
            + f" | {r['rest_source_vs_cvp_max']:.1e} / {_pct(r['normalized_vs_cvp_max'])} |\n"
        )
    ok = [r for r in rows if "error" not in r and r["clip"] != BIND_POSE]
    control = [r for r in rows if "error" not in r and r["clip"] == BIND_POSE]
    labels = ["cvp", "today", "base", "floor", *[k for k in POSED_TRANSFERS if k not in ("cvp", "today")]]
    if ok:
        c = np.array([r["cvp_posed_rms"] for r in ok])
        verdict = {True: "met", False: "not met"}
        out.write(
            f"\nSummary over the {len(ok)} posed cases (goal: cvp posed RMS median ≤ "
            f"{_pct(POSED_GOALS['median'])}: {verdict[bool(np.median(c) <= POSED_GOALS['median'])]}; "
            f"worst ≤ {_pct(POSED_GOALS['worst'])}: {verdict[bool(c.max() <= POSED_GOALS['worst'])]}; "
            f"cases ≤ {_pct(POSED_GOALS['median'])}: {int((c <= POSED_GOALS['median']).sum())}/{len(c)}):\n\n"
        )
        _posed_summary(out, ok, labels + list(ABLATIONS))
        out.write(
            f'\nModes: `rest="source"` poses like the default within '
            f"{max(r['rest_source_vs_cvp_max'] for r in ok):.1e} of the diagonal (any vertex, any frame); "
            f"`normalize_pose=True` within {_pct(max(r['normalized_vs_cvp_max'] for r in ok))} (RMS up to "
            f"{_pct(max(r['normalized_vs_cvp_rms'] for r in ok))}).\n"
        )
    if control:
        out.write(f"\nControls: the target in the source's bind pose ({len(control)} cases):\n\n")
        _posed_summary(out, control, labels)
    posed_d = [d for d in diagnoses if not d["control"]]
    if posed_d:
        out.write(
            "\n### Rest-pose corrections by kind\n\nOver the posed cases, joints grouped by how the core "
            "found their correction (`kind`): their total weight and share of cvp's squared posed error "
            "(each case counts once), and the weight-weighted mean angle between the output's world bind "
            "frame and the true one (cvp / today), split into swing and twist about the bone for cvp.\n\n"
        )
        out.write(
            "| kind | joints | weight share | error share | frame error ° cvp / today | swing / twist ° |\n"
        )
        out.write("|---|---|---|---|---|---|\n")
        for kind in sorted({e["kind"] for d in posed_d for e in d["joints"]}):
            js = [e for d in posed_d for e in d["joints"] if e["kind"] == kind]
            w = np.array([e["weight_share"] for e in js])
            wsum = max(float(w.sum()), 1e-300)

            def mean(key, js=js, w=w, wsum=wsum):
                return float((w * np.array([e[key] for e in js])).sum() / wsum)

            out.write(
                f"| {kind} | {len(js)} | {100 * w.sum() / len(posed_d):.1f}% | "
                f"{100 * sum(e['error_share'] for e in js) / len(posed_d):.1f}% | "
                f"{mean('frame_error_deg'):.1f} / {mean('frame_error_today_deg'):.1f} | "
                f"{mean('frame_error_swing_deg'):.1f} / {mean('frame_error_twist_deg'):.1f} |\n"
            )
    out.write(
        "\n### Where the error is\n\nPer case, the joints carrying most of cvp's squared posed error "
        "(vertices grouped by their ground-truth dominant joint): share of the error and of the "
        "weight, true rotation of the bone at the pose (posed global · inverse bind), the correction "
        "found and how (`kind`), the angle between the output's world bind frame and the true one "
        "(cvp / today), split into swing and twist about the bone, the joint's position error and "
        "the mean surface-map error over the joint's vertices. Per-joint data for every joint: "
        "`quality_posed.json`.\n\n"
    )
    out.write(
        "| case | armature ° | joint | error share | weight share | true ° | correction ° (kind) "
        "| frame error ° cvp / today | cvp swing / twist ° | joint error | map error |\n"
    )
    out.write("|---|---|---|---|---|---|---|---|---|---|---|\n")
    for d in diagnoses:
        top = sorted(d["joints"], key=lambda e: -e["error_share"])[:5]
        for i, e in enumerate(top):
            head = f"{d['case']} | {d['armature_rotation_error_deg']:.1f}" if i == 0 else " | "
            out.write(
                f"| {head} | {e['joint']} | {100 * e['error_share']:.0f}% | {100 * e['weight_share']:.1f}% | "
                f"{e['true_rotation_deg']:.0f} | {e['correction_deg']:.0f} ({e['kind']}) | "
                f"{e['frame_error_deg']:.1f} / {e['frame_error_today_deg']:.1f} "
                f"| {e['frame_error_swing_deg']:.1f} / {e['frame_error_twist_deg']:.1f} "
                f"| {_pct(e['joint_error'])} | {_pct(e['map_error'])} |\n"
            )
    return out.getvalue()


def _git_head() -> str:
    import subprocess

    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=Path(__file__).parent
        )
        return out.stdout.strip() or "?"
    except OSError:
        return "?"


def run_posed(sources: list[str], out: Path, control: bool = True) -> list[dict]:
    t0 = time.perf_counter()
    cases = posed_cases(sources, control)
    print(f"{len(cases)} posed cases picked in {time.perf_counter() - t0:.1f} s", flush=True)
    rows, diagnoses = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for c in cases:
            t = time.perf_counter()
            try:
                r, d = run_posed_case(c, Path(tmp))
                diagnoses.append(d)
                summary = (
                    f"posed {_pct(r['cvp_posed_rms'])} / today {_pct(r['today_posed_rms'])} / "
                    f"base {_pct(r['base_posed_rms'])} / floor {_pct(r['floor_posed_rms'])}"
                )
            except cvp_rs.CvpError as e:
                r = {"source": c.source.removesuffix(".glb"), "clip": c.clip, "time": c.time, "error": str(e)}
                summary = "error"
            rows.append(r)
            print(
                f"{c.source} {c.clip} @ {c.time:.3f}: {summary} ({time.perf_counter() - t:.1f} s)", flush=True
            )
    load = os.getloadavg()
    text = posed_markdown(rows, diagnoses)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        f"# Posed-target quality (issue 25; generated by benches/quality.py --warps posed, "
        f"{time.strftime('%Y-%m-%d')})\n\n"
        f"cvp-rs {cvp_rs.__version__} at {_git_head()}; {len(rows)} cases, "
        f"{FEATURES['count']} feature pairs each; "
        f"{time.perf_counter() - t0:.0f} s on {os.cpu_count()} cores, load average "
        f"{load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} at the end.\n\n" + text
    )
    with open(out.with_suffix(".csv"), "w", newline="") as fh:
        keys = sorted({k for r in rows for k in r})
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    out.with_suffix(".json").write_text(json.dumps(diagnoses, indent=1) + "\n")
    print(text)
    return rows


#: Keyword arguments every ``cvp_rs.transfer`` of the run gets (``--transfer-options``).
TRANSFER_OPTIONS: dict = {}
#: Feature pairs per case (``--features``; FEATURE_COUNT by default, 8 for the sparse column).
FEATURES: dict[str, int | str] = {"count": FEATURE_COUNT}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sources", default=",".join(SINGLE_PART_SOURCES))
    ap.add_argument(
        "--warps",
        default=",".join(WARPS),
        help="warps to run (default: all but 'posed'); 'posed' runs the posed targets (issue 25)",
    )
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "quality.md"))
    ap.add_argument("--posed-out", default=str(Path(__file__).parent / "results" / "quality_posed.md"))
    ap.add_argument(
        "--cross-options",
        default="{}",
        help="JSON keyword arguments for cross_parameterize (ablations, e.g. '{\"reproject_rounds\": 0}')",
    )
    ap.add_argument(
        "--transfer-options",
        default="{}",
        help="JSON keyword arguments for every cvp_rs.transfer (e.g. '{\"complete\": false}')",
    )
    ap.add_argument(
        "--features",
        default=str(FEATURE_COUNT),
        help="feature pairs per case (FPS), or 'suggest' for cvp_rs.suggest_features' pairs",
    )
    args = ap.parse_args(argv)
    require_data()
    FEATURES["count"] = args.features if args.features == "suggest" else int(args.features)
    TRANSFER_OPTIONS.update(json.loads(args.transfer_options))
    options = json.loads(args.cross_options)
    if options:
        import functools

        transfer_module = sys.modules["cvp_rs.transfer"]  # `cvp_rs.transfer` is the function
        transfer_module.cross_parameterize = functools.partial(cvp_rs.cross_parameterize, **options)
    warps = args.warps.split(",")
    unknown = [w for w in warps if w not in WARPS and w != "posed"]
    if unknown:
        ap.error(f"--warps: unknown {', '.join(unknown)} (have {', '.join(WARPS)}, posed)")
    if "posed" in warps:
        run_posed(args.sources.split(","), Path(args.posed_out))
        if warps == ["posed"]:
            return 0
    cases = [c for c in all_cases(args.sources.split(",")) if c.warp in warps]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for c in cases:
            t = time.perf_counter()
            try:
                r = run_case(c, Path(tmp))
            except cvp_rs.CvpError as e:
                r = {
                    "source": c.source.removesuffix(".glb"),
                    "warp": c.warp,
                    "strength": c.strength,
                    "error": str(e),
                }
            rows.append(r)
            summary = (
                "error"
                if "error" in r
                else (
                    f"joint med {_pct(r['cvp_joint_median'])}/{_pct(r['base_joint_median'])} "
                    f"L1 {r['cvp_weight_l1']:.3f}/{r['base_weight_l1']:.3f} "
                    f"posed {_pct(r['cvp_posed_rms'])}/{_pct(r['base_posed_rms'])}"
                )
            )
            print(
                f"{c.source} {c.warp} {c.strength}: {summary} ({time.perf_counter() - t:.1f} s)", flush=True
            )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    text = markdown(rows)
    out.write_text(
        f"# Quality benchmark (generated by benches/quality.py, {time.strftime('%Y-%m-%d')})\n\n"
        f"cvp-rs {cvp_rs.__version__}; {len(rows)} cases; distances over the target's bbox diagonal.\n\n"
        + text
    )
    with open(out.with_suffix(".csv"), "w", newline="") as fh:
        keys = sorted({k for r in rows for k in r})
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    print(text)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("RAYON_NUM_THREADS", "2")
    sys.exit(main())
