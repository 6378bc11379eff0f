"""Feature points for the answer-key pairs (Husky ↔ ShibaInu), placed by a geometric rule.

There are no hand-made feature files for these two pairs, and the answer key (each target's own
artist rig) must not leak into them, so the points come from each mesh's own vertices only:

Frame (from the geometry, no file axis assumed):

- *width* (left–right) axis: the file axis along which the mesh is most nearly mirror symmetric
  (smallest mean distance from each reflected vertex, across the bbox mid-plane, to the nearest
  vertex); the mid-plane is that bbox middle;
- *length* axis: the longer of the two other bbox extents; *up*: the remaining axis, pointing
  away from the end that stands on flat soles: the end whose 2 % slab holds more area of faces
  turned out of that end (outward normal within 30°; 1.9 % of the area at the paws of both dogs,
  under 0.1 % at the top). Weaker cues failed on the Husky: its area centroid sits at 50.0 % of
  the height, and its tail curls up into the top 5 % slab. (A flat-topped head with more top
  area than the four soles together would turn it upside down: not a Quaternius dog);
- *forward*: the sign of the length axis towards the highest vertex (the ears, for both dogs);
- *left* = up × forward (glTF's convention: a character facing +Z with +Y up has its left at +X).

Points, with u = height above the lowest vertex, f = forward coordinate, l = left coordinate
(0 on the mid-plane), H / Lf / W the extents, *mid strip* = |l| ≤ 0.15 W:

- ``nose``: the most forward vertex with u ≥ H/2; ``tail_tip``: the most backward vertex;
- ``head_top``: the highest mid-strip vertex in the front 35 % of the length;
- ``chin``: the lowest mid-strip vertex within 10 % of the length behind the nose;
- ``l_ear`` / ``r_ear``: the highest vertex with l > 0 / l < 0 in the front half;
- paws (``l_front_paw``, ``r_front_paw``, ``l_hind_paw``, ``r_hind_paw``): in each quadrant
  around the area centroid (sign of f and of l), the vertex nearest the mean of the quadrant's
  vertices within 2 % of H of its lowest one (the middle of the sole, not a corner of it);
- ``back_mid`` / ``belly_mid``: the highest / lowest mid-strip vertex within 3 % of the length of
  the middle between the front and hind paws;
- ``chest`` / ``rump``: the most forward / backward mid-strip vertex with u between belly_mid's
  and halfway to back_mid's (below the neck and the tail's root).

Ties (vertices within 0.5 % of the extent of the extreme one) go to the vertex nearest the
mid-plane for mid-line points, nearest the side's centre for ears, then the lowest index.

Run: ``python benches/place_features.py`` writes ``benches/features/SOURCE__TARGET.json`` for
both directions (source endpoints in the glb's POSITION space, target in the OBJ's coordinates).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cvp_rs
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from data_paths import SOURCES, TARGETS, require_data  # noqa: E402

OUT = Path(__file__).parent / "features"
#: (source glb, target obj) of the answer-key pairs.
ANSWER_KEY_PAIRS = [
    ("Quaternius_Husky.glb", "Quaternius_ShibaInu_static.obj"),
    ("Quaternius_ShibaInu.glb", "Quaternius_Husky_static.obj"),
]
SPARSE_QUADRUPED = ["nose", "tail_tip", "l_front_paw", "r_front_paw", "l_hind_paw", "r_hind_paw"]


def area_centroid(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    tri = v[f]
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    return (tri.mean(1) * area[:, None]).sum(0) / area.sum()


def sole_area(v: np.ndarray, f: np.ndarray, axis: int, sign: float) -> float:
    """Share of the surface area in faces within 2 % of the extent from the `sign`·axis-lowest
    end whose outward normal points out of that end within 30°."""
    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n = n * np.sign(np.einsum("ij,ij->", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])))  # outward
    area = np.linalg.norm(n, axis=1)
    h = sign * tri.mean(1)[:, axis]
    end = h <= h.min() + 0.02 * float(np.ptp(v[:, axis]))
    out = -sign * n[:, axis] > np.cos(np.radians(30)) * area
    return float(area[end & out].sum() / area.sum())


def quadruped_frame(v: np.ndarray, f: np.ndarray) -> dict:
    """Unit up, forward, left and the mid-plane point (see the module docs)."""
    lo, hi = v.min(0), v.max(0)
    mid, ext = (lo + hi) / 2, hi - lo
    resid = []
    for a in range(3):
        w = v.copy()
        w[:, a] = 2 * mid[a] - w[:, a]
        resid.append(float(np.sqrt(((w[:, None] - v[None]) ** 2).sum(2).min(1)).mean()))
    width = int(np.argmin(resid))
    rest = [a for a in range(3) if a != width]
    length, up_axis = sorted(rest, key=lambda a: -ext[a])
    c = area_centroid(v, f)
    up = np.zeros(3)
    up[up_axis] = 1.0 if sole_area(v, f, up_axis, 1.0) >= sole_area(v, f, up_axis, -1.0) else -1.0
    top = v[int(np.argmax(v @ up))]
    fwd = np.zeros(3)
    fwd[length] = 1.0 if top[length] >= mid[length] else -1.0
    return {"up": up, "forward": fwd, "left": np.cross(up, fwd), "mid": mid, "centroid": c}


def _pick(v: np.ndarray, mask: np.ndarray, score: np.ndarray, tol: float, tie: np.ndarray) -> int:
    """The vertex in `mask` with the largest `score`; within `tol` of it, the smallest `tie`."""
    idx = np.flatnonzero(mask)
    if not len(idx):
        raise ValueError("feature placement: empty region")
    best = score[idx].max()
    near = idx[score[idx] >= best - tol]
    return int(near[np.lexsort((near, tie[near]))[0]])


def place_quadruped(v: np.ndarray, f: np.ndarray, lenient: bool = False) -> dict[str, int]:
    """Name → vertex index of `v` for the 14 quadruped landmarks of the module docs. `lenient`
    leaves out a landmark whose region is empty (a low-poly mesh) instead of raising."""

    def pick(*a) -> int:
        try:
            return _pick(*a)
        except ValueError:
            if not lenient:
                raise
            return -1

    fr = quadruped_frame(v, f)
    u = (v - v.min(0)) @ fr["up"]
    u = u - u.min()
    fw = (v - fr["mid"]) @ fr["forward"]
    lf = (v - fr["mid"]) @ fr["left"]
    big_h, big_l, big_w = float(np.ptp(u)), float(np.ptp(fw)), float(np.ptp(lf))
    strip = np.abs(lf) <= 0.15 * big_w
    off_mid = np.abs(lf)
    tl, th = 0.005 * big_l, 0.005 * big_h
    out: dict[str, int] = {}
    out["nose"] = pick(v, u >= big_h / 2, fw, tl, off_mid)
    out["tail_tip"] = pick(v, np.ones(len(v), bool), -fw, tl, off_mid)
    front35 = fw >= fw.max() - 0.35 * big_l
    out["head_top"] = pick(v, strip & front35, u, th, off_mid)
    fn = fw[out["nose"]]
    out["chin"] = pick(v, strip & (fw >= fn - 0.10 * big_l), -u, th, off_mid)
    front = fw >= (fw.max() + fw.min()) / 2
    for side, sign in (("l", 1.0), ("r", -1.0)):
        m = front & (sign * lf > 0)
        centre = np.abs(sign * lf - (sign * lf[m]).mean())
        out[f"{side}_ear"] = pick(v, m, u, th, centre)
    cf = (fr["centroid"] - fr["mid"]) @ fr["forward"]
    cl = (fr["centroid"] - fr["mid"]) @ fr["left"]
    for end, fs in (("front", 1.0), ("hind", -1.0)):
        for side, ls in (("l", 1.0), ("r", -1.0)):
            q = np.flatnonzero((fs * (fw - cf) > 0) & (ls * (lf - cl) > 0))
            sole = q[u[q] <= u[q].min() + 0.02 * big_h]
            d = ((v[sole] - v[sole].mean(0)) ** 2).sum(1)
            out[f"{side}_{end}_paw"] = int(sole[np.lexsort((sole, d))[0]])
    paws = [out[k] for k in ("l_front_paw", "r_front_paw", "l_hind_paw", "r_hind_paw")]
    f_mid = float(fw[paws].mean())
    slab = strip & (np.abs(fw - f_mid) <= 0.03 * big_l)
    out["back_mid"] = pick(v, slab, u, th, off_mid)
    out["belly_mid"] = pick(v, slab, -u, th, off_mid)
    ub, ut = u[out["belly_mid"]], u[out["back_mid"]]
    band = strip & (u >= ub) & (u <= (ub + ut) / 2)
    out["chest"] = pick(v, band, fw, tl, off_mid)
    out["rump"] = pick(v, band, -fw, tl, off_mid)
    return {k: i for k, i in out.items() if i >= 0}


def place_biped(v: np.ndarray) -> dict[str, int]:
    """Eight pairs an animator marks on a standing biped, in scene axes (+Y up, facing +Z, left
    +X: the glTF convention, which every shared biped follows in its scene; SMPL's OBJ too):

    ``head_top`` the highest vertex; ``face_front`` the most forward vertex in the top 12 % of the
    height; ``l_hand`` / ``r_hand`` the vertices farthest to the left / right (T- or A-pose
    fingertips); ``l_toe`` / ``r_toe`` and ``l_heel`` / ``r_heel`` the most forward / backward
    vertex among those within 4 % of the height of the lowest one, on each side of the
    mid-plane (x = the bbox middle). Ties (within 0.5 % of the extent) go to the lowest index.
    """
    lo, hi = v.min(0), v.max(0)
    ext = hi - lo
    tol = 0.005 * float(ext.max())
    y, x, z = v[:, 1] - lo[1], v[:, 0] - (lo[0] + hi[0]) / 2, v[:, 2]
    h = float(ext[1])
    every = np.ones(len(v), bool)
    idx = np.arange(len(v), dtype=np.float64)
    out = {
        "head_top": _pick(v, every, y, tol, idx),
        "face_front": _pick(v, y >= 0.88 * h, z, tol, idx),
        "l_hand": _pick(v, every, x, tol, idx),
        "r_hand": _pick(v, every, -x, tol, idx),
    }
    sole = y <= 0.04 * h
    for side, m in (("l", x > 0), ("r", x < 0)):
        out[f"{side}_toe"] = _pick(v, sole & m, z, tol, idx)
        out[f"{side}_heel"] = _pick(v, sole & m, -z, tol, idx)
    return out


def _all_vertices(obj) -> tuple[np.ndarray, np.ndarray]:
    """(positions of every vertex in a face, in scene space for a rig and file space for a mesh;
    the same in the feature file's space)."""
    used = np.unique(obj.faces)
    if isinstance(obj, cvp_rs.Rig):
        return obj.to_world(obj.positions[used]), used
    return obj.positions[used], used


def biped_features_for(source: cvp_rs.Rig, target: cvp_rs.Mesh) -> dict:
    """:func:`place_biped` on every vertex of both (pieces included), endpoints as vertex indices."""
    sw, si = _all_vertices(source)
    tw, ti = _all_vertices(target)
    s_pts, t_pts = place_biped(sw), place_biped(tw)
    return {
        "format": "cvp-features/1",
        "comment": "placed by benches/place_features.py (place_biped) from each mesh's own vertices",
        "pairs": [{"name": k, "source": int(si[s_pts[k]]), "target": int(ti[t_pts[k]])} for k in s_pts],
    }


def _main_surface(obj) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(positions in the file's own space, faces, raw index per main vertex) of the main surface."""
    s = obj.surface()
    p = s.main_positions
    if isinstance(obj, cvp_rs.Rig):
        # Feature files give source positions in POSITION space, the surface is in skin space.
        inv = np.linalg.inv(obj.mesh_to_skin)
        p = p @ inv[:3, :3].T + inv[:3, 3]
    return p, s.main_faces, s.raw_of_main_vertex


def features_for(
    source: cvp_rs.Rig, target: cvp_rs.Mesh, names: list[str] | None = None, lenient: bool = False
) -> dict:
    """The quadruped pairs (all 14, or `names`). `lenient`: landmarks missing on either mesh are
    left out, and a pair whose vertex an earlier pair already uses on either side is dropped
    (a tailless koala's tail tip is its rump)."""
    sp, sf, _ = _main_surface(source)
    tp, tf, _ = _main_surface(target)
    s_pts, t_pts = place_quadruped(sp, sf, lenient), place_quadruped(tp, tf, lenient)
    if names is not None or lenient:
        keep: dict[str, int] = {}
        used_s: set[int] = set()
        used_t: set[int] = set()
        for k in names or list(s_pts):
            if k in s_pts and k in t_pts and s_pts[k] not in used_s and t_pts[k] not in used_t:
                keep[k] = s_pts[k]
                used_s.add(s_pts[k])
                used_t.add(t_pts[k])
        s_pts = keep
    return {
        "format": "cvp-features/1",
        "comment": "placed by benches/place_features.py from each mesh's own geometry",
        "pairs": [
            {
                "name": k,
                "source": [float(x) for x in sp[s_pts[k]]],
                "target": [float(x) for x in tp[t_pts[k]]],
            }
            for k in s_pts
        ],
    }


def feature_path(source: str, target: str) -> Path:
    return OUT / f"{Path(source).stem}__{Path(target).stem}.json"


def main() -> int:
    require_data()
    OUT.mkdir(exist_ok=True)
    for s, t in ANSWER_KEY_PAIRS:
        data = features_for(cvp_rs.load_rig(SOURCES / s), cvp_rs.load_mesh(TARGETS / t))
        path = feature_path(s, t)
        path.write_text(json.dumps(data, indent=1) + "\n")
        print(f"{path}: {len(data['pairs'])} pairs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
