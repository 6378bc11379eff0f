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

Run: ``python benches/quality.py [--sources NAME,...] [--out benches/results/quality.md]``.
Needs ``pip install ".[bench]"`` (fast-simplification).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import heapq
import io
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import cvp_rs
import numpy as np
from cvp_rs.pose import posed_positions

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


#: Keyword arguments every ``cvp_rs.transfer`` of the run gets (``--transfer-options``).
TRANSFER_OPTIONS: dict = {}
#: Feature pairs per case (``--features``; FEATURE_COUNT by default, 8 for the sparse column).
FEATURES: dict[str, int | str] = {"count": FEATURE_COUNT}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sources", default=",".join(SINGLE_PART_SOURCES))
    ap.add_argument("--warps", default=",".join(WARPS))
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "quality.md"))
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
