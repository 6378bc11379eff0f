"""Landmark-constrained non-rigid registration: a dense first guess of the correspondence.

The source's main surface is warped onto the target's by a thin-plate spline through the feature
pairs, then by optimal-step non-rigid ICP (stiffness annealed from stiff to loose; closest points
in both directions accepted only with compatible normals, off the boundary and within a
shrinking distance; the pairs as a heavily weighted term). It runs in Rust
(``cvp_core::register``); its job is the gross correspondence (which limb is which), not the
final map.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from . import _core
from .errors import ArgumentError
from .features import FeaturePairs, load_features
from .results import RegistrationStats
from .rig import Mesh, Rig, load_any


@dataclass(frozen=True, eq=False)
class Registration:
    """The source registered onto the target.

    - ``positions``: (N_raw, 3) the source's *raw* (file-order) vertices deformed onto the target,
      in target coordinates; NaN rows for vertices off the source's main surface.
    - ``main_positions``: (N_main, 3) the same on the source's main-surface vertices.
    - ``target_face`` / ``bary``: per raw source vertex, the closest point of its registered
      position on the target: a *raw* target face (−1 off the main surface) and barycentrics in
      that face's corner order; ``target_points`` (N_raw, 3) those points. A feature's is its
      partner vertex.
    - ``stats``: ``stages``, ``steps`` (linear solves), ``landmark_residual_max``,
      ``mean_distance`` / ``max_distance`` (registered vertices from the target surface) — all
      relative to the target's bbox diagonal — and ``accepted_forward`` / ``accepted_backward``
      (share of source / target vertices matched in the last step), ``affine_prealignment``
      (whether the warp kept the pairs' affine fit or fell back to a similarity).
    """

    positions: np.ndarray
    main_positions: np.ndarray
    target_face: np.ndarray
    bary: np.ndarray
    target_points: np.ndarray
    stats: RegistrationStats
    pairs: FeaturePairs


def _select(fp: FeaturePairs, names: Sequence[str] | None) -> tuple[np.ndarray, np.ndarray]:
    if names is None:
        return fp.source_main, fp.target_main
    index = {n: i for i, n in enumerate(fp.names)}
    missing = [n for n in names if n not in index]
    if missing:
        raise ArgumentError(f"names: {missing} are not pairs of {fp.path} (it has {list(fp.names)})")
    k = np.array([index[n] for n in names], dtype=np.int64)
    return fp.source_main[k], fp.target_main[k]


def register(
    source: str | os.PathLike | Rig | Mesh,
    target: str | os.PathLike | Rig | Mesh,
    pairs: str | os.PathLike | FeaturePairs,
    *,
    names: Sequence[str] | None = None,
    stiffness: Sequence[float] | None = None,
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
) -> Registration:
    """Registers `source`'s main surface onto `target`'s through the feature `pairs` (only those
    named in `names`, when given). Options left at None take the core's defaults
    (``RegistrationOptions::default()``); distances are relative to the target's bbox diagonal.

    Raises :class:`ArgumentError` for fewer than 4 pairs, an unknown name, coplanar source
    features, a source vertex used twice or invalid options.
    """
    src = load_any(source, prefer_rig=True)
    tgt = load_any(target, prefer_rig=False)
    fp = pairs if isinstance(pairs, FeaturePairs) else load_features(pairs, src, tgt)
    sf, tf = _select(fp, names)
    ss, ts = src.surface(), tgt.surface()
    d = _core.register(
        ss.handle(),
        ts.handle(),
        np.ascontiguousarray(sf, dtype=np.int64),
        np.ascontiguousarray(tf, dtype=np.int64),
        stiffness=None if stiffness is None else [float(a) for a in stiffness],
        steps_per_stage=steps_per_stage,
        landmark_weight=landmark_weight,
        backward_weight=backward_weight,
        backward_samples=backward_samples,
        min_normal_cos=min_normal_cos,
        max_distance_start=max_distance_start,
        max_distance_end=max_distance_end,
        gamma=gamma,
        convergence=convergence,
        max_anisotropy=max_anisotropy,
    )
    main_of_raw = ss.main_vertex_of_raw
    on = main_of_raw >= 0
    n = len(main_of_raw)
    positions = np.full((n, 3), np.nan)
    positions[on] = d["positions"][main_of_raw[on]]
    face = np.full(n, -1, dtype=np.int64)
    face[on] = ts.raw_face_of_main_face[d["target_face"][main_of_raw[on]]]
    bary = np.full((n, 3), np.nan)
    bary[on] = d["bary"][main_of_raw[on]]
    points = np.full((n, 3), np.nan)
    corners = tgt.positions[tgt.faces[face[on]]]
    points[on] = np.einsum("nk,nkd->nd", bary[on], corners)
    return Registration(positions, d["positions"], face, bary, points, d["stats"], fp)
