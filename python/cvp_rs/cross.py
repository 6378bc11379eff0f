"""Consistent surface parameterization: matching path networks, patch maps, surface maps."""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from . import _core
from .features import FeaturePairs, load_features
from .rig import Mesh, Rig, load_any
from .surface import DEFAULT_WELD_TOLERANCE


@dataclass(frozen=True, eq=False)
class SurfaceMap:
    """For every original vertex of one mesh, a point on the other mesh's original faces.

    ``face[i] < 0`` means vertex ``i`` is not on the main surface (it has no image).
    """

    face: np.ndarray
    bary: np.ndarray
    onto_positions: np.ndarray = field(repr=False)
    onto_faces: np.ndarray = field(repr=False)

    def positions(self) -> np.ndarray:
        """(N, 3) image points; NaN rows for vertices without an image."""
        ok = self.face >= 0
        out = np.full((len(self.face), 3), np.nan)
        corners = self.onto_positions[self.onto_faces[self.face[ok]]]  # (n, 3, 3)
        out[ok] = np.einsum("nk,nkd->nd", self.bary[ok], corners)
        return out

    def interpolate(self, values: np.ndarray) -> np.ndarray:
        """Per-vertex ``values`` of the other mesh, interpolated at the image points."""
        values = np.asarray(values)
        ok = self.face >= 0
        out = np.full((len(self.face),) + values.shape[1:], np.nan)
        corner_vals = values[self.onto_faces[self.face[ok]]]
        out[ok] = np.einsum("nk,nk...->n...", self.bary[ok], corner_vals)
        return out


@dataclass(frozen=True, eq=False)
class CrossMap:
    """The consistent surface parameterization of a source and a target (see METHOD.md §2–4)."""

    pairs: FeaturePairs
    base_triangles: np.ndarray
    path_ends: np.ndarray
    source_paths: list[np.ndarray]
    target_paths: list[np.ndarray]
    source_patch: np.ndarray
    target_patch: np.ndarray
    target_to_source: SurfaceMap
    source_to_target: SurfaceMap
    stats: dict


def cross_parameterize(
    source: str | os.PathLike | Rig | Mesh,
    target: str | os.PathLike | Rig | Mesh,
    pairs: str | os.PathLike | FeaturePairs,
    *,
    min_working_vertices: int = 3000,
    max_subdivisions: int = 3,
    smoothing_iterations: int = 0,
) -> CrossMap:
    """Maps two genus-0 characters onto each other through their feature points.

    Works on the main welded surfaces (holes capped); results are on the original vertices and
    faces. Raises :class:`MeshError` for a genus mismatch or a surface that is not a 2-manifold,
    :class:`ArgumentError` / :class:`FeatureError` for too few or coinciding features.
    """
    src = load_any(source, prefer_rig=True)
    tgt = load_any(target, prefer_rig=False)
    fp = pairs if isinstance(pairs, FeaturePairs) else load_features(pairs, src, tgt)
    d = _core.cross_parameterize(
        os.path.basename(src.path),
        np.ascontiguousarray(src.positions, dtype=np.float64),
        np.ascontiguousarray(src.faces, dtype=np.int64),
        os.path.basename(tgt.path),
        np.ascontiguousarray(tgt.positions, dtype=np.float64),
        np.ascontiguousarray(tgt.faces, dtype=np.int64),
        np.ascontiguousarray(fp.source_main, dtype=np.int64),
        np.ascontiguousarray(fp.target_main, dtype=np.int64),
        list(fp.names),
        DEFAULT_WELD_TOLERANCE,
        min_working_vertices,
        max_subdivisions,
        smoothing_iterations,
    )
    t2s = d["target_to_source"]
    s2t = d["source_to_target"]
    return CrossMap(
        pairs=fp,
        base_triangles=d["base_triangles"],
        path_ends=d["path_ends"],
        source_paths=d["source_paths"],
        target_paths=d["target_paths"],
        source_patch=d["source_patch"],
        target_patch=d["target_patch"],
        target_to_source=SurfaceMap(t2s["face"], t2s["bary"], src.positions, src.faces),
        source_to_target=SurfaceMap(s2t["face"], s2t["bary"], tgt.positions, tgt.faces),
        stats=d["stats"],
    )
