"""Consistent surface parameterization: matching path networks, patch maps, surface maps."""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from . import _core
from .errors import ArgumentError, MeshError
from .features import FeaturePairs, load_features
from .mvc import VolumeMapResult, volume_map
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
    source: Rig | Mesh = field(repr=False)
    target: Rig | Mesh = field(repr=False)

    def _cage(self, direction: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(cage vertices, cage faces, cage images, other closed vertices, other closed faces)."""
        if direction == "source_to_target":
            frm, to, smap = self.source, self.target, self.source_to_target
        elif direction == "target_to_source":
            frm, to, smap = self.target, self.source, self.target_to_source
        else:
            raise ArgumentError(
                f"map_points: direction must be 'source_to_target' or 'target_to_source', not {direction!r}"
            )
        fs, ts = frm.surface(), to.surface()
        if fs.closed_positions is None or ts.closed_positions is None:
            raise MeshError(f"{frm.path}: main surface cannot be closed for the volume map")
        images_raw = smap.positions()
        n_main = len(fs.main_positions)
        images = np.empty((len(fs.closed_positions), 3))
        images[:n_main] = images_raw[fs.raw_of_main_vertex]
        # Cap centres (filled holes) follow the mean image of their rim.
        cap_faces = fs.closed_faces[len(fs.main_faces) :]
        for c in range(n_main, len(fs.closed_positions)):
            rim = np.unique(cap_faces[(cap_faces == c).any(axis=1)])
            rim = rim[rim != c]
            images[c] = images[rim].mean(axis=0)
        return fs.closed_positions, fs.closed_faces, images, ts.closed_positions, ts.closed_faces

    def map_points(self, points: np.ndarray, direction: str = "source_to_target") -> VolumeMapResult:
        """The volume map (METHOD.md §5): x ↦ Σ_i λ_i(x; cage) · image_i.

        The cage is the closed main surface of the mesh the points live on (holes capped); its
        vertices' images come from the surface map. Reports per point whether the image lies
        inside the other mesh and its distance to that surface.
        """
        cv, cf, ci, tv, tf = self._cage(direction)
        return volume_map(cv, cf, ci, points, tv, tf)


def cross_parameterize(
    source: str | os.PathLike | Rig | Mesh,
    target: str | os.PathLike | Rig | Mesh,
    pairs: str | os.PathLike | FeaturePairs,
    *,
    min_working_vertices: int = 3000,
    max_subdivisions: int = 3,
    smoothing_iterations: int = 0,
    base_shape: str = "equilateral",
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
        base_shape,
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
        source=src,
        target=tgt,
    )
