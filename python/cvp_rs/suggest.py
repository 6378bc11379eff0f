"""Feature pairs without a user: automatic detection for standing bipeds and quadrupeds (issue 16).

:func:`suggest_features` finds, on both meshes, a *frame* (left, up, forward) and the landmarks an
animator marks (head, hands, feet; nose, tail, paws, ears), then hands them to the transfer's
completion (:func:`cvp_rs.complete_features`) like pairs a user gave.

Frames, no file axis assumed:

- **Source** (a rig): up is the scene's +Y (glTF's convention) taken into skin space; left is the
  mean direction from right-named to left-named joints (``L``/``Left`` tokens), made
  perpendicular to up, else the scene's +X (a glTF character faces +Z, its left at +X); forward
  = left × up.
- **Target** (any axes, any scale, any facing): the three principal axes of its surface (area
  weighted); the *left–right* line is the one across which the mesh is most nearly mirror
  symmetric (mean distance of the reflected vertices to the surface). Up and forward are the
  two others in one of 8 sign/role combinations, chosen by shape: both meshes are put in their
  frames, each axis scaled to the unit box, and the combination whose symmetric chamfer
  distance to the source is smallest wins (the head is up, the toes and the face forward *where
  the source has them*). Given pairs (``features=``, at least 4) decide the frame instead: the
  rotation of their similarity fit applied to the source's frame.

Kind (:func:`shape_kind`): a standing biped spans more across than front to back, a quadruped is
narrowest across; the source's and the target's must agree (``kind=`` overrides).

Landmarks in frame coordinates (x left, y up, z forward). An extreme is not the single most
extreme vertex (a flat crown, fingertip cluster or heel has none that a frame turned by a degree,
or a remesh of the same shape, would pick again) but the *middle of its band*: of the vertices
within 1 % of the largest extent of the extreme, the one nearest their centroid weighted by
vertex area × how far into the band each lies (:func:`_band_pick`):

- biped (9): ``head_top`` top; ``face_front`` front of the top 12 % of the height; ``l_hand`` /
  ``r_hand`` left / right tips; ``l_toe`` / ``r_toe`` and ``l_heel`` / ``r_heel`` front / back
  of the lowest 4 % of the height on each side of the mid-plane; ``crotch`` where the legs
  part: the lowest pass between the toes (the vertex at which they first connect when the
  surface is filled from the floor up, :func:`cvp_rs._core.lowest_pass`), then of the vertices
  at its height the one nearest the body's vertical axis (a box-modelled seat is flat); none
  when the pass lies in the lowest 20 % (a robe);
- quadruped (9): ``nose`` front of the upper half; ``tail_tip`` back; ``head_top`` top of the
  mid-strip in the front 35 %; ``l_ear`` / ``r_ear`` top of each side of the front half; four
  paws: per quadrant around the area centroid, the middle of its lowest 2 % (the sole).

The target's vertex is then snapped *like the source's* (:func:`snap_like_source`): a rule's
aim often falls between vertices (the middle of a low-poly sole), where each mesh would snap to
any corner; the target takes the vertex nearest its own aim plus the source vertex's offset
from the source's aim.

Each pair carries a confidence (0–1: how clearly the frame was decided, times how clearly the
landmark stands out) and its rule as the reason; a suggestion below :data:`CONFIDENT` is
reported in ``FeaturePairs.warnings``.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from . import _core
from .envelope import original_vertices, with_envelopes
from .errors import ArgumentError, MeshError
from .features import FORMAT, FeaturePairs, load_features, parse_features
from .rig import Mesh, Rig, load_any

Kind = Literal["auto", "biped", "quadruped"]
KINDS: tuple[Kind, ...] = ("auto", "biped", "quadruped")
#: Left-right extent / the smaller other principal extent above which a character is a biped...
BIPED_ACROSS = 1.5
#: ... and under this one a quadruped; between, "unclear" (the other mesh's kind, with a warning).
QUADRUPED_ACROSS = 1.0
#: Suggestions less confident than this are reported.
CONFIDENT = 0.5
#: A character is mirror symmetric about one plane only: the second-best principal plane leaves
#: at least this residual (× the diagonal; SMPL 1.2 %, the cat 3 %, a sphere 0.08 %).
MIRROR_UNIQUE = 0.005
#: Mirror residuals within this factor of the best one are a tie (see Symmetry.left_right).
MIRROR_TIE = 1.5
#: A character's extremities reach at least this far from its centre, × its RMS radius.
MIN_EXTREMITY = 1.35
SIDE_TOKENS = {"l": 1.0, "left": 1.0, "r": -1.0, "right": -1.0}
BIPED_NAMES = ["head_top", "face_front", "l_hand", "r_hand", "l_toe", "r_toe", "l_heel", "r_heel", "crotch"]
QUADRUPED_NAMES = [
    "nose",
    "tail_tip",
    "head_top",
    "l_ear",
    "r_ear",
    "l_front_paw",
    "r_front_paw",
    "l_hind_paw",
    "r_hind_paw",
]


@dataclass(frozen=True)
class Frame:
    """An orthonormal character frame: ``coords`` gives (left, up, forward) coordinates."""

    center: np.ndarray
    left: np.ndarray
    up: np.ndarray
    forward: np.ndarray
    #: How clearly it was decided (1 = no doubt), and how.
    confidence: float
    how: str

    @property
    def rotation(self) -> np.ndarray:
        """Rows left, up, forward."""
        return np.stack([self.left, self.up, self.forward])

    def coords(self, p: np.ndarray) -> np.ndarray:
        return (np.asarray(p, dtype=np.float64) - self.center) @ self.rotation.T


def _area_weights(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    tri = v[f]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    return tri.mean(axis=1), area


def area_centroid(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    c, a = _area_weights(v, f)
    return (c * a[:, None]).sum(0) / a.sum()


def principal_axes(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(area centroid, rows = principal axes by decreasing variance) of the surface."""
    c, a = _area_weights(v, f)
    m = (c * a[:, None]).sum(0) / a.sum()
    d = c - m
    cov = (d * a[:, None]).T @ d / a.sum()
    w, vec = np.linalg.eigh(cov)
    axes = vec[:, np.argsort(-w)].T
    # A deterministic sign per axis: its largest component positive.
    for i in range(3):
        if axes[i][np.argmax(np.abs(axes[i]))] < 0:
            axes[i] = -axes[i]
    return m, axes


def _c(a: np.ndarray, dtype: type = np.float64) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=dtype)


def mirror_residual(
    mesh: _core.ClosestPointMesh, v: np.ndarray, center: np.ndarray, normal: np.ndarray
) -> float:
    """Mean distance of (up to 2000 of) the vertices reflected across the plane (center, normal)
    to the surface `mesh` (built on `v`)."""
    w = v[:: max(1, len(v) // 2000)]
    d = (w - center) @ normal
    return float(mesh.query(_c(w - 2.0 * d[:, None] * normal))[2].mean())


def _unit_box(p: np.ndarray) -> np.ndarray:
    lo, hi = p.min(0), p.max(0)
    return (p - (lo + hi) / 2) / np.where(hi - lo > 0, hi - lo, 1.0)


class _ShapeMatch:
    """The symmetric chamfer distance between the target, put in a candidate frame and scaled to
    the unit box, and the source in its frame and box: point clouds of about `sample` vertices
    each (every k-th), brute force (about 2 ms a candidate)."""

    def __init__(self, v: np.ndarray, ref: np.ndarray, sample: int = 300):
        self.v = v
        self.samples = v[:: max(1, len(v) // sample)]
        self.ref_samples = _unit_box(ref)[:: max(1, len(ref) // sample)]

    def distance(self, rot: np.ndarray, center: np.ndarray) -> float:
        coords = (self.v - center) @ rot.T
        lo, hi = coords.min(0), coords.max(0)
        mid, ext = (lo + hi) / 2, np.where(hi - lo > 0, hi - lo, 1.0)
        a = (((self.samples - center) @ rot.T) - mid) / ext
        b = self.ref_samples
        d2 = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * a @ b.T
        near_a, near_b = d2.min(axis=1), d2.min(axis=0)
        return float(np.sqrt(np.maximum(near_a, 0.0)).mean() + np.sqrt(np.maximum(near_b, 0.0)).mean())


def _tokens(name: str) -> list[str]:
    return [t.lower() for t in re.findall(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+|\d+", name)]


def source_frame(rig: Rig, v: np.ndarray, f: np.ndarray) -> Frame:
    """The source's frame (module docs): scene +Y up, left from the joint names."""
    w2s = np.linalg.inv(rig.skin_to_world)
    up = w2s[:3, :3] @ np.array([0.0, 1.0, 0.0])
    up /= np.linalg.norm(up)
    bind = rig.bind_positions
    sides = np.array([sum(SIDE_TOKENS.get(t, 0.0) for t in _tokens(n)) for n in rig.joint_names])
    left = np.zeros(3)
    how = "scene +Y up; left from the joint names"
    if (sides > 0).any() and (sides < 0).any():
        left = bind[sides > 0].mean(0) - bind[sides < 0].mean(0)
        left -= (left @ up) * up
    if np.linalg.norm(left) < 1e-9 * max(1.0, float(np.ptp(v))):
        left = w2s[:3, :3] @ np.array([1.0, 0.0, 0.0])
        left -= (left @ up) * up
        how = "scene +Y up, +X left (no left/right joint names)"
    left /= np.linalg.norm(left)
    forward = np.cross(left, up)
    return Frame(area_centroid(v, f), left, up, forward, 1.0, how)


class SoleArea:
    """A surface's faces prepared for :meth:`shares` (their centroids, normals and areas are
    computed once: the frame search asks for hundreds of directions)."""

    def __init__(self, v: np.ndarray, f: np.ndarray):
        tri = v[f]
        self.v = v
        self.n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        self.area = np.linalg.norm(self.n, axis=1)
        self.centre = tri.mean(axis=1)

    def shares(self, ups: np.ndarray) -> np.ndarray:
        """Per direction in `ups` (A, 3): the share of the surface area in faces within 2 % of
        the height of the lowest point along it whose outward normal points down (within 30°):
        flat soles on the floor."""
        h = self.centre @ ups.T  # (F, A)
        pv = self.v @ ups.T
        lo, span = pv.min(axis=0), np.ptp(pv, axis=0)
        low = h <= lo + 0.02 * span
        down = -(self.n @ ups.T) > np.cos(np.radians(30.0)) * self.area[:, None]
        return (self.area[:, None] * (low & down)).sum(axis=0) / self.area.sum()


def _sole_normal(v: np.ndarray, f: np.ndarray, up: np.ndarray, line: np.ndarray) -> np.ndarray:
    """`up` refined to the floor the soles stand on: minus the area-weighted mean normal of the
    sole faces (as :meth:`SoleArea.shares` picks them), across `line`, twice. A continuous function
    of the surface, so a turned copy gets the same frame, not one a grid step away."""
    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = np.linalg.norm(n, axis=1)
    centre = tri.mean(axis=1)
    for _ in range(2):
        h, pv = centre @ up, v @ up
        low = h <= pv.min() + 0.02 * float(np.ptp(pv))
        down = -(n @ up) > np.cos(np.radians(30.0)) * area
        if not (low & down).any():
            break
        new = -n[low & down].sum(axis=0)
        new -= (new @ line) * line
        up = new / np.linalg.norm(new)
    return up


def stand_on_soles(
    soles: SoleArea,
    f: np.ndarray,
    cand: np.ndarray,
    e1: np.ndarray,
    e2: np.ndarray,
    line: np.ndarray,
) -> tuple[np.ndarray, bool, float, float]:
    """`cand` (a unit direction in the plane of `e1`, `e2`) tilted onto the floor: within 30° of
    it, the direction with the most flat sole area (:meth:`SoleArea.shares` of the surface
    `soles`, faces `f`), refined to the soles' mean normal across `line` (:func:`_sole_normal`).
    Tilted only when the direction misses the floor (a long body's principal axes lean, as the dogs' do by
    ~20°): a small gain in sole area is no reason to lean an upright character. Returns (up,
    tilted, degrees, sole share)."""

    def direction(a: float) -> np.ndarray:
        return np.cos(a) * e1 + np.sin(a) * e2

    base = float(np.arctan2(cand @ e2, cand @ e1))
    grid = base + np.radians(np.arange(-30.0, 30.01, 2.0))
    shares = soles.shares(np.cos(grid)[:, None] * e1 + np.sin(grid)[:, None] * e2)
    k = int(np.argmax(shares))
    t, share, share_here = float(grid[k]), float(shares[k]), float(shares[len(grid) // 2])
    fine = t + np.radians(np.arange(-2.0, 2.01, 0.25))
    fine_shares = soles.shares(np.cos(fine)[:, None] * e1 + np.sin(fine)[:, None] * e2)
    k = int(np.argmax(fine_shares))
    t, share = float(fine[k]), float(fine_shares[k])
    if share >= 0.002 and share > 2.0 * share_here + 0.001:
        up = _sole_normal(soles.v, f, direction(t), line)
        return up, True, float(np.degrees(abs(t - base))), share
    return cand, False, 0.0, share


def facing_cue(c: np.ndarray, kind: str) -> float:
    """A signed front/back asymmetry of frame coordinates (x left, y up, z forward), × the
    height: for a biped how far its feet reach forward of its ankles (toes forward), for a
    quadruped how far its top quarter (head, ears) sits forward of its middle."""
    y = c[:, 1] - c[:, 1].min()
    h = float(np.ptp(c[:, 1]))
    if kind == "biped":
        foot = y <= 0.04 * h
        ankle = (y >= 0.08 * h) & (y <= 0.16 * h)
        if not foot.any() or not ankle.any():
            return 0.0
        return float((c[foot, 2].mean() - c[ankle, 2].mean()) / h)
    top = y >= 0.75 * h
    return float((c[top, 2].mean() - c[:, 2].mean()) / h)


def target_frame(
    v: np.ndarray,
    f: np.ndarray,
    reference: np.ndarray,
    reference_faces: np.ndarray,
    kind: str | None,
    sym: Symmetry | None = None,
) -> tuple[Frame, str]:
    """The target's frame and kind (module docs): left–right by mirror symmetry, up by shape
    against `reference` (the source in its frame coordinates) tilted onto flat soles, facing by
    the front/back cue the source shows in its own frame."""
    sym = sym or symmetry(v, f)
    center, axes, resid = sym.center, sym.axes, sym.residuals
    order = np.argsort(resid)
    lr = sym.left_right
    line = axes[lr]
    sym_margin = min(r for i, r in enumerate(resid) if i != lr) / max(resid[lr], 1e-12)
    if resid[int(order[1])] < MIRROR_UNIQUE:
        raise MeshError(
            f"mirror symmetric about {1 + sum(r < MIRROR_UNIQUE for r in resid[1:])} or more planes "
            f"(residuals {', '.join(f'{r:.2%}' for r in sorted(resid))} of the diagonal): not a character"
        )
    e1, e2 = (axes[i] for i in range(3) if i != lr)
    # Up: of the four principal directions across the left-right line, the one whose frame (with
    # either facing) puts the target's shape closest to the source's.
    match = _ShapeMatch(v, reference)

    def up_distance(u: np.ndarray) -> float:
        """The shape distance with `u` up, either facing."""
        ahead = np.cross(line, u)
        return min(match.distance(np.stack([np.cross(u, g), u, g]), center) for g in (ahead, -ahead))

    by_up = [(up_distance(cand), k, cand) for k, cand in enumerate((e1, -e1, e2, -e2))]
    by_up.sort(key=lambda x: (x[0], x[1]))
    up_margin = by_up[1][0] / max(by_up[0][0], 1e-12)
    coarse = by_up[0][2]
    # A quadruped's principal axes lean with its long body: a direction may match the source's
    # shape best only once stood on its soles (a cow on its hooves against a fox) or, on a body
    # bent nose-down, only unstood. When the two disagree the up is not clear (reported).
    up_agrees = True
    soles = SoleArea(v, f)
    up, tilted, degrees, share = stand_on_soles(soles, f, coarse, e1, e2, line)
    up_how = f"up by shape against the source ({up_margin:.2f}x closer than the next axis)"
    if tilted:
        up_how += f", tilted {degrees:.0f} degrees onto flat soles ({share:.1%} of the area)"
    if kind == "quadruped":
        shape = [up_distance(stand_on_soles(soles, f, c, e1, e2, line)[0]) for c in (e1, -e1, e2, -e2)]
        up_agrees = int(np.argmin(shape)) == by_up[0][1]
        if not up_agrees:
            up_how += (
                ", but stood on its soles first another axis matches the source better: the up is not clear"
            )
    left = line - (line @ up) * up
    left /= np.linalg.norm(left)
    fwd = np.cross(left, up)
    coords = (v - center) @ np.stack([left, up, fwd]).T
    t_kind = kind or "biped"
    # Facing: two votes, each in [-1, 1] for the facing as it stands. The shape (chamfer to the
    # source with either facing: decisive when the two are alike) and the kind's front/back cue
    # read with the sign the source shows in its own frame (toes ahead of the ankles, head ahead
    # of the middle: decisive when the two differ in shape but not in anatomy).
    rot = np.stack([left, up, fwd])

    def lean_rot(r: np.ndarray, a: float) -> np.ndarray:
        u = np.cos(a) * r[1] + np.sin(a) * r[2]
        return np.stack([r[0], u, np.cross(r[0], u)])

    # Each facing at its own best lean: a folded body matches the source's shape only once
    # leaned, and unleaned it may match better facing the wrong way.
    leans = np.radians(np.arange(-24.0, 24.01, 6.0))
    d_as, d_flip = (
        min(match.distance(lean_rot(r, a), center) for a in leans)
        for r in (rot, rot * np.array([[-1.0], [1.0], [-1.0]]))
    )
    shape_raw = (d_flip - d_as) / max(d_flip + d_as, 1e-12)
    shape_vote = float(np.clip(shape_raw / 0.05, -1.0, 1.0))
    want = facing_cue(reference, t_kind)
    got = facing_cue(coords, t_kind)
    cue_vote = float(np.clip(got * np.sign(want) / 0.03, -1.0, 1.0))
    if t_kind == "quadruped":
        # A quadruped's head end differs from its tail end in shape far more than a biped's
        # front from its back: the shape decides, the head-height cue (which a body bent
        # nose-down turns around) only breaks a near tie.
        cue_vote *= 0.5
    vote = shape_vote + cue_vote
    if vote < 0:
        left, fwd = -left, -fwd
    if not tilted:
        # No floor to stand it on: lean it (about the left axis, within 24°) to where its shape
        # best matches the source's (a long body's principal axes lean, as the Fox's do by 15°).
        def leaned(a: float) -> np.ndarray:
            return lean_rot(np.stack([left, up, fwd]), a)

        def best_lean(angles: np.ndarray) -> float:
            d = [match.distance(leaned(a), center) for a in angles]
            return float(angles[int(np.argmin(d))])

        a = best_lean(np.radians(np.arange(-24.0, 24.01, 3.0)))
        a = best_lean(a + np.radians(np.arange(-1.5, 1.51, 0.5)))
        if a != 0.0:
            _, up, fwd = leaned(a)
            up_how += f", leaned {np.degrees(a):+.1f} degrees to match the source's shape"
    confidence = float(
        np.clip((sym_margin - 1.0) / 0.3, 0.0, 1.0)
        * np.clip((up_margin - 1.0) / 0.1, 0.0, 1.0)
        * np.clip(abs(vote), 0.0, 1.0)
        * (1.0 if up_agrees else 0.3)
    )
    how = (
        f"left-right by mirror symmetry (residual {resid[lr]:.2%} of the diagonal, next axis "
        f"{sym_margin:.1f}x worse); {up_how}; facing by shape (vote {shape_vote:+.2f}) and by where "
        f"the source's {'toes' if t_kind == 'biped' else 'head'} point (vote {cue_vote:+.2f})"
    )
    return Frame(center, left, up, fwd, confidence, how), t_kind


def frame_from_pairs(src_frame: Frame, s_pts: np.ndarray, t_pts: np.ndarray, center: np.ndarray) -> Frame:
    """The target frame the given pairs imply: the rotation of their best proper similarity
    (Kabsch, no reflection) applied to the source's frame."""
    a, b = s_pts - s_pts.mean(0), t_pts - t_pts.mean(0)
    u, _, vt = np.linalg.svd(b.T @ a)
    r = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
    left, up = r @ src_frame.left, r @ src_frame.up
    up /= np.linalg.norm(up)
    left -= (left @ up) * up
    left /= np.linalg.norm(left)
    return Frame(center, left, up, np.cross(left, up), 1.0, f"from the {len(s_pts)} given pairs")


@dataclass(frozen=True)
class Symmetry:
    """A surface's principal axes (rows), area centroid and mirror residual across each
    principal plane (× the diagonal)."""

    center: np.ndarray
    axes: np.ndarray
    residuals: list[float]
    #: The extent along each axis.
    extents: np.ndarray
    #: The kind expected ("biped", "quadruped") to break a near tie, else None.
    prefer: str | None = None

    @property
    def left_right(self) -> int:
        """The axis across which the surface is most nearly mirror symmetric. Planes within
        :data:`MIRROR_TIE` of the best are a tie (a knight nearly as symmetric front to back as
        left to right, remeshed): a biped's left-right is then the widest of them, a
        quadruped's the narrowest."""
        best = min(self.residuals)
        tied = [i for i, r in enumerate(self.residuals) if r <= MIRROR_TIE * best + 1e-12]
        if len(tied) == 1 or self.prefer is None:
            return int(np.argmin(self.residuals))
        key = (lambda i: -self.extents[i]) if self.prefer == "biped" else (lambda i: self.extents[i])
        return min(tied, key=lambda i: (key(i), i))


def symmetry(v: np.ndarray, f: np.ndarray, prefer: str | None = None) -> Symmetry:
    center, axes = principal_axes(v, f)
    mesh = _core.ClosestPointMesh(_c(v), _c(f, np.int64))
    diag = float(np.linalg.norm(np.ptp(v, axis=0)))
    residuals = [mirror_residual(mesh, v, center, a) / diag for a in axes]
    extents = np.ptp((v - center) @ axes.T, axis=0)
    return Symmetry(center, axes, residuals, extents, prefer)


def shape_kind(v: np.ndarray, f: np.ndarray, sym: Symmetry | None = None) -> tuple[str, float]:
    """("biped", "quadruped" or "unclear", its left-right extent / the smaller of its two other
    principal extents). A standing biped spans more across (arms, shoulders) than front to back;
    a quadruped is narrowest across. Measured: bipeds 3.8–6.1, quadrupeds 0.26–0.75."""
    sym = sym or symmetry(v, f)
    lr = sym.left_right
    ext = sym.extents
    ratio = float(ext[lr] / max(min(ext[i] for i in range(3) if i != lr), 1e-300))
    kind = "biped" if ratio > BIPED_ACROSS else "quadruped" if ratio < QUADRUPED_ACROSS else "unclear"
    return kind, ratio


#: Width of a landmark's band, as a share of the largest frame extent (module docs).
BAND = 0.01


def vertex_areas(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """A third of the area of the faces around each vertex (zero on unused vertices)."""
    _, area = _area_weights(v, f)
    return np.bincount(f.ravel(), weights=np.repeat(area / 3.0, 3), minlength=len(v))


@dataclass(frozen=True, eq=False)
class Landmark:
    """A landmark placed by its rule: the chosen `vertex`, the rule (`why`), the point the rule
    aims at (`anchor`, frame coordinates: the middle of a band, a point on the body's axis) and
    the vertices it chose among (`pool`, indices)."""

    vertex: int
    why: str
    anchor: np.ndarray
    pool: np.ndarray


def _band_pick(
    c: np.ndarray, area: np.ndarray, mask: np.ndarray, score: np.ndarray, band: float, why: str
) -> Landmark | None:
    """The vertex of `mask` nearest the centroid of the part of `mask` whose `score` lies within
    `band` of its largest, each vertex weighted by its area × how far into the band it lies
    (ties to the lowest index); None for an empty mask.

    The middle of a band, not the single extreme vertex: a flat top (a crown, a fingertip
    cluster, a heel) has no stable extreme vertex, a frame turned by a degree or another mesh of
    the same shape picks one far away; the band's centroid moves continuously with both."""
    idx = np.flatnonzero(mask)
    if not len(idx):
        return None
    s = score[idx]
    sel = s >= s.max() - band
    top = idx[sel]
    w = area[top] * (s[sel] - (s.max() - band)) / band
    mid = (c[top] * w[:, None]).sum(0) / w.sum() if w.sum() > 0 else c[top].mean(0)
    return Landmark(_nearest(c, top, mid), why, mid, top)


def _nearest(c: np.ndarray, pool: np.ndarray, point: np.ndarray) -> int:
    """The vertex of `pool` nearest `point` (ties to the lowest index)."""
    d = ((c[pool] - point) ** 2).sum(1)
    return int(pool[np.lexsort((pool, d))[0]])


def snap_like_source(s: Landmark, t: Landmark, sc: np.ndarray, tc: np.ndarray) -> int:
    """The target vertex for landmark `t` that sits where the source's vertex sits relative to
    its anchor: the vertex of `t.pool` nearest ``t.anchor + (source vertex − s.anchor)``, the
    offset scaled per axis by the two bodies' extents. A landmark between vertices (the middle
    of a low-poly sole) otherwise snaps to any corner on each mesh, a sole's width apart."""
    k = np.ptp(tc, axis=0) / np.maximum(np.ptp(sc, axis=0), 1e-300)
    return _nearest(tc, t.pool, t.anchor + (sc[s.vertex] - s.anchor) * k)


def place_biped(c: np.ndarray, f: np.ndarray) -> dict[str, Landmark]:
    """The 9 biped landmarks (module docs) of frame coordinates `c`, by name."""
    lo, hi = c.min(0), c.max(0)
    ext = hi - lo
    band = BAND * float(ext.max())
    area = vertex_areas(c, f)
    x, y, z = c[:, 0] - (lo[0] + hi[0]) / 2, c[:, 1] - lo[1], c[:, 2]
    h = float(ext[1])
    every = np.ones(len(c), bool)
    rules = {
        "head_top": (every, y, "the middle of the top of the head"),
        "face_front": (y >= 0.88 * h, z, "the middle of the front of the face (top 12 % of the height)"),
        "l_hand": (every, x, "the middle of the leftmost tip"),
        "r_hand": (every, -x, "the middle of the rightmost tip"),
    }
    sole = y <= 0.04 * h
    for side, m in (("l", x > 0), ("r", x < 0)):
        word = "left" if side == "l" else "right"
        rules[f"{side}_toe"] = (sole & m, z, f"the middle of the front of the {word} sole (lowest 4 %)")
        rules[f"{side}_heel"] = (sole & m, -z, f"the middle of the back of the {word} sole (lowest 4 %)")
    out = {}
    for name, (mask, score, why) in rules.items():
        lm = _band_pick(c, area, mask, score, band, why)
        if lm is not None:
            out[name] = lm
    if "l_toe" in out and "r_toe" in out:
        s_v = _core.lowest_pass(_c(y), _c(f, np.int64), out["l_toe"].vertex, out["r_toe"].vertex, "suggest")
        if s_v >= 0 and y[s_v] >= 0.2 * h:
            # The crotch bottom may be flat (a box-modelled seat): of the vertices at the
            # saddle's height (within the band), the one nearest the body's vertical axis.
            slab = np.flatnonzero(np.abs(y - y[s_v]) <= band)
            axis = np.array([(lo[0] + hi[0]) / 2, c[s_v, 1], area_centroid(c, f)[2]])
            why = "where the legs part: the lowest pass between the toes"
            d = (c[slab, 0] - axis[0]) ** 2 + (c[slab, 2] - axis[2]) ** 2
            out["crotch"] = Landmark(int(slab[np.lexsort((slab, d))[0]]), why, axis, slab)
    return out


def place_quadruped(c: np.ndarray, f: np.ndarray) -> dict[str, Landmark]:
    """The 9 quadruped landmarks (module docs) of frame coordinates `c`, by name."""
    lo, hi = c.min(0), c.max(0)
    mid = (lo + hi) / 2
    u = c[:, 1] - lo[1]
    fw = c[:, 2] - mid[2]
    lf = c[:, 0] - mid[0]
    big_h, big_l, big_w = float(np.ptp(u)), float(np.ptp(fw)), float(np.ptp(lf))
    band = BAND * max(big_h, big_l, big_w)
    area = vertex_areas(c, f)
    strip = np.abs(lf) <= 0.15 * big_w
    out: dict[str, Landmark] = {}

    def put(name: str, mask: np.ndarray, score: np.ndarray, why: str, width: float = band) -> None:
        lm = _band_pick(c, area, mask, score, width, why)
        if lm is not None:
            out[name] = lm

    put("nose", u >= big_h / 2, fw, "the middle of the front tip in the upper half")
    put("tail_tip", np.ones(len(c), bool), -fw, "the middle of the back tip")
    front35 = fw >= fw.max() - 0.35 * big_l
    put("head_top", strip & front35, u, "the middle of the top of the mid-line in the front 35 %")
    front = fw >= (fw.max() + fw.min()) / 2
    for side, sign in (("l", 1.0), ("r", -1.0)):
        m = front & (sign * lf > 0)
        word = "left" if side == "l" else "right"
        put(f"{side}_ear", m, u, f"the middle of the top on the {word} of the front half")
    cen = area_centroid(c, f)
    cf, cl = cen[2] - mid[2], cen[0] - mid[0]
    for end, fs in (("front", 1.0), ("hind", -1.0)):
        for side, ls in (("l", 1.0), ("r", -1.0)):
            q = (fs * (fw - cf) > 0) & (ls * (lf - cl) > 0)
            word = ("left" if side == "l" else "right") + " " + end
            put(f"{side}_{end}_paw", q, -u, f"the middle of the {word} sole", 0.02 * big_h)
    return out


def _surface(obj: Rig | Mesh) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(main-surface positions, faces, raw vertex of each main vertex)."""
    s = obj.surface()
    return (
        np.asarray(s.main_positions, dtype=np.float64),
        np.asarray(s.main_faces, dtype=np.int64),
        s.raw_of_main_vertex,
    )


def _extremity_ratio(c: np.ndarray) -> float:
    r = np.linalg.norm(c - c.mean(0), axis=1)
    return float(r.max() / max(np.sqrt((r * r).mean()), 1e-300))


def suggest_features(
    source: str | os.PathLike[str] | Rig,
    target: str | os.PathLike[str] | Mesh,
    *,
    kind: Kind = "auto",
    features: str | os.PathLike[str] | FeaturePairs | None = None,
) -> FeaturePairs:
    """Feature pairs for a standing biped or quadruped pair, found on both meshes (module docs).

    Given pairs (`features`) are kept as given and decide the target's frame; the suggested
    landmarks follow, unless one lies within 5 % of the diagonal of a given pair on either mesh.
    The result's ``confidence`` and ``reasons`` hold each pair's (given pairs: 1.0 and "given"),
    ``warnings`` what a user must check. Raises :class:`MeshError` for a mesh without clear
    extremities (a sphere, a blob), :class:`ArgumentError` for kinds that disagree or fewer than
    4 landmarks found on both.
    """
    if kind not in KINDS:
        raise ArgumentError(f"kind: must be one of {', '.join(KINDS)}, not {kind!r}")
    src = load_any(source, prefer_rig=True)
    if not isinstance(src, Rig):
        raise ArgumentError(f"{src.path}: the source must be a rigged glTF (its skeleton gives its frame)")
    tgt = load_any(target, prefer_rig=False)
    assert isinstance(tgt, Mesh)
    given = None
    if features is not None:
        given = features if isinstance(features, FeaturePairs) else load_features(features, src, tgt)
    # Pieced characters are seen through their envelopes, as the transfer maps them.
    src0, tgt0 = src, tgt
    src, tgt, _ = with_envelopes(src, tgt, "auto", lambda _m: None)
    if given is not None and (src is not src0 or tgt is not tgt0):
        given = parse_features(
            {
                "format": FORMAT,
                "pairs": [
                    {"name": n, "source": int(a), "target": int(b)}
                    for n, a, b in zip(given.names, given.source_vertex, given.target_vertex)
                ],
            },
            src,
            tgt,
            given.path,
        )
    sv, sf, s_raw = _surface(src)
    tv, tf, t_raw = _surface(tgt)
    for obj, v in ((src, sv), (tgt, tv)):
        ratio = _extremity_ratio(v)
        if ratio < MIN_EXTREMITY:
            raise MeshError(
                f"{obj.path}: no clear extremities (the farthest point is {ratio:.2f}x the RMS "
                f"radius from the centre, at least {MIN_EXTREMITY} for a character): not a standing "
                "biped or quadruped"
            )
    sframe = source_frame(src, sv, sf)
    warnings: list[str] = []
    s_kind, s_ratio = shape_kind(sv, sf)
    t_sym = symmetry(
        tv, tf, prefer=s_kind if kind == "auto" and s_kind != "unclear" else kind if kind != "auto" else None
    )
    t_kind, t_ratio = shape_kind(tv, tf, t_sym)
    if kind == "auto":
        if t_kind == "unclear" or s_kind == "unclear":
            chosen = s_kind if s_kind != "unclear" else t_kind
            if chosen == "unclear":
                raise ArgumentError(
                    f"{tgt.path}: neither mesh is clearly a biped or a quadruped (left-right extent "
                    f"{s_ratio:.2f} and {t_ratio:.2f} of the smaller other one): pass kind= (--kind)"
                )
            warnings.append(
                f"{tgt.path}: the kind is not clear from one of the shapes (left-right extent "
                f"{s_ratio:.2f} / {t_ratio:.2f} of the smaller other one): taken as a {chosen}"
            )
            kind = chosen  # type: ignore[assignment]
        elif s_kind != t_kind:
            raise ArgumentError(
                f"{tgt.path}: the source is a {s_kind} (left-right extent {s_ratio:.2f} of its smaller "
                f"other extent) but the target looks like a {t_kind} ({t_ratio:.2f}): pass kind= "
                "(--kind) or a few pairs (--features)"
            )
        else:
            kind = s_kind  # type: ignore[assignment]
    if given is not None and len(given) >= 4:
        tframe = frame_from_pairs(
            sframe,
            src.positions[given.source_vertex],
            tgt.positions[given.target_vertex],
            area_centroid(tv, tf),
        )
    else:
        tframe, _ = target_frame(tv, tf, sframe.coords(sv), sf, kind, t_sym)
    sc, tc = sframe.coords(sv), tframe.coords(tv)
    place = place_biped if kind == "biped" else place_quadruped
    s_pts, t_pts = place(sc, sf), place(tc, tf)
    if tframe.confidence < CONFIDENT:
        warnings.append(
            f"{tgt.path}: the target's frame is not clear (confidence {tframe.confidence:.2f}): {tframe.how}"
        )
    names: list[str] = []
    ends: dict[str, list[int | list[float]]] = {"source": [], "target": []}
    conf: list[float] = []
    reasons: list[str] = []
    used_s: set[int] = set()
    used_t: set[int] = set()
    s_diag = float(np.linalg.norm(np.ptp(sv, axis=0)))
    t_diag = float(np.linalg.norm(np.ptp(tv, axis=0)))
    if given is not None:
        for i, n in enumerate(given.names):
            names.append(n)
            ends["source"].append(int(given.source_vertex[i]))
            ends["target"].append(int(given.target_vertex[i]))
            used_s.add(int(given.source_vertex[i]))
            used_t.add(int(given.target_vertex[i]))
            conf.append(1.0)
            reasons.append("given")
    for n in BIPED_NAMES if kind == "biped" else QUADRUPED_NAMES:
        if n not in s_pts or n not in t_pts or n in names:
            continue
        a, b = s_pts[n].vertex, snap_like_source(s_pts[n], t_pts[n], sc, tc)
        ra, rb = int(s_raw[a]), int(t_raw[b])
        if ra in used_s or rb in used_t:
            continue
        if given is not None:
            ds = np.linalg.norm(src.positions[given.source_vertex] - src.positions[ra], axis=1)
            dt = np.linalg.norm(tgt.positions[given.target_vertex] - tgt.positions[rb], axis=1)
            if len(ds) and (ds.min() < 0.05 * s_diag or dt.min() < 0.05 * t_diag):
                continue
        used_s.add(ra)
        used_t.add(rb)
        names.append(n)
        ends["source"].append(ra)
        ends["target"].append(rb)
        conf.append(round(tframe.confidence, 3))
        reasons.append(t_pts[n].why)
    if len(names) < 4:
        raise ArgumentError(
            f"{tgt.path}: only {len(names)} landmarks were found on both meshes (at least 4): "
            f"pass a few pairs (--features)"
        )
    # The stand-ins' vertices as the originals' (identity without an envelope): parse_features
    # reads integer endpoints as the files' own vertices.
    _, s_orig = original_vertices(src, np.array(ends["source"], dtype=np.int64))
    _, t_orig = original_vertices(tgt, np.array(ends["target"], dtype=np.int64))
    doc_pairs = [{"name": n, "source": int(s_orig[i]), "target": int(t_orig[i])} for i, n in enumerate(names)]
    fp = parse_features({"format": FORMAT, "pairs": doc_pairs}, src, tgt, "<suggested>")
    notes = (
        f"{kind}: {len(names) - (len(given) if given is not None else 0)} landmarks suggested on both meshes",
        f"source frame: {sframe.how}",
        f"target frame (confidence {tframe.confidence:.2f}): {tframe.how}",
    )
    return replace(fp, confidence=tuple(conf), reasons=tuple(reasons), warnings=tuple(warnings), notes=notes)
