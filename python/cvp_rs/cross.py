"""Consistent surface parameterization: matching path networks, patch maps, surface maps."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from . import _core
from .errors import ArgumentError, MeshError
from .features import FeaturePairs, load_features
from .mvc import MvcCage, VolumeMapResult
from .results import CrossStats, PatchMismatch, PatchNormalMismatch
from .rig import Mesh, Rig, load_any

#: Shape given to every base triangle: all equilateral, or sides from the paths' lengths.
BaseShape = Literal["equilateral", "path_lengths"]
#: Which way :meth:`CrossMap.map_points` maps.
Direction = Literal["source_to_target", "target_to_source"]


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
    """The consistent surface parameterization of a source and a target (see docs/method.md §2–4).

    ``stats`` (plain data; pairs of values are [source, target]):

    - network: ``paths_traced`` (3U−6), ``tree_paths`` / ``split_paths``, ``candidates_evaluated``
      (valid on both meshes and judged), ``rejected_no_consistent_path`` (no path on one mesh
      that keeps off other paths and features, stays in its region and enters the prescribed
      sectors), ``rejected_detour`` (valid but passed over for a straighter one),
      ``rejected_same_feature`` / ``rejected_already_joined`` (diagonals skipped / deferred),
      ``local_splits`` (failed traces that split a mesh locally), ``final_chords_split``;
    - meshes: ``subdivisions``, ``working_vertices``, ``steiner_vertices``,
      ``flipped_triangles`` / ``degenerate_triangles`` (parameter triangles; always 0),
      ``images_in_filled_holes``, ``distortion`` (log2 area ratios, parameter vs. surface),
      ``patch_area_share``;
    - ``migration_smoothing`` per mesh, ``reprojection`` (how far the reprojection moved the
      images, per direction) and ``times`` per stage in seconds.
    """

    pairs: FeaturePairs
    base_triangles: np.ndarray
    path_ends: np.ndarray
    source_paths: list[np.ndarray]
    target_paths: list[np.ndarray]
    source_patch: np.ndarray
    target_patch: np.ndarray
    target_to_source: SurfaceMap
    source_to_target: SurfaceMap
    stats: CrossStats
    source: Rig | Mesh = field(repr=False)
    target: Rig | Mesh = field(repr=False)
    #: Checked cages per direction, built on the first map_points call and kept.
    _cages: dict[str, MvcCage] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __getstate__(self) -> dict[str, Any]:
        # The cages are Rust objects and only a cache: rebuilt on the next map_points call.
        state = dict(self.__dict__)
        state["_cages"] = {}
        return state

    def _cage(
        self, direction: Direction
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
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
        if ts.closed_positions is None or ts.closed_faces is None:
            raise MeshError(f"{to.path}: main surface cannot be closed for the volume map")
        main_images = smap.positions()[fs.raw_of_main_vertex]
        # Cap centres (filled holes) follow the mean image of their rim (in the core).
        cv, cf, images = _core.surface_cage(fs.handle(), np.ascontiguousarray(main_images))
        return cv, cf, images, ts.closed_positions, ts.closed_faces

    def patch_area_mismatch(self, min_ratio: float = 3.0, min_share: float = 0.01) -> list[PatchMismatch]:
        """Base triangles whose patch is much larger on one mesh than on the other, worst first.

        Each patch is mapped onto its base triangle on both meshes, so a patch that covers 2 % of
        one surface and 9 % of the other squeezes much of the one into little of the other: that
        is where the correspondence is least pinned down (typically a limb joining the body with
        no feature at the junction), and where one more feature pair helps most. Reported:
        ``features`` (the triangle's three names), ``source_share``, ``target_share`` (fractions
        of the surface area) and ``ratio`` (larger share / smaller), for patches with ``ratio ≥
        min_ratio`` and a share of at least ``min_share`` on one mesh.
        """
        s0, s1 = (np.asarray(x, dtype=float) for x in self.stats["patch_area_share"])
        lo = np.maximum(np.minimum(s0, s1), 1e-12)
        ratio = np.maximum(s0, s1) / lo
        keep = np.flatnonzero((ratio >= min_ratio) & (np.maximum(s0, s1) >= min_share))
        order = keep[np.argsort(-ratio[keep], kind="stable")]
        names = self.pairs.names
        return [
            {
                "features": tuple(names[int(j)] for j in self.base_triangles[i]),
                "source_share": float(s0[i]),
                "target_share": float(s1[i]),
                "ratio": float(ratio[i]),
            }
            for i in order
        ]

    def patch_normal_mismatch(
        self, rotation: npt.ArrayLike, min_flatness: float = 0.3
    ) -> list[PatchNormalMismatch]:
        """Base triangles whose patches face opposite ways on the two meshes, worst first.

        A patch's facing is the area-weighted sum of its faces' normals; the source's is turned
        by `rotation` (3 × 3, e.g. the transfer's armature, whose scale is divided out) into the
        target's frame. Patches that curl around a limb have no facing to speak of, so only those
        whose summed normal is at least `min_flatness` times their area on both meshes are
        compared. A pair of patches more than 90° apart is a base triangle turned inside out on
        one mesh: the signature of mirrored pairs (one side's front/back swapped) or of a path in
        the wrong place. Reported: ``features``, ``angle`` (degrees), ``source_share`` and
        ``target_share``.
        """
        r = np.asarray(rotation, dtype=np.float64)[:3, :3]
        det = float(np.linalg.det(r))
        if not np.isfinite(det) or det <= 0:
            raise ArgumentError(f"patch_normal_mismatch: rotation must be proper (det > 0), got det {det:g}")
        r = r / np.cbrt(det)
        facing = []
        for obj, patch in ((self.source, self.source_patch), (self.target, self.target_patch)):
            p, f = obj.positions, obj.faces
            cross = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
            n = len(self.base_triangles)
            net, area = np.zeros((n, 3)), np.zeros(n)
            on = patch >= 0
            np.add.at(net, patch[on], cross[on])
            np.add.at(area, patch[on], np.linalg.norm(cross[on], axis=1))
            facing.append((net, area))
        (ns, a_s), (nt, a_t) = facing
        ns = ns @ r.T
        ls, lt = np.linalg.norm(ns, axis=1), np.linalg.norm(nt, axis=1)
        flat = (ls >= min_flatness * a_s) & (lt >= min_flatness * a_t) & (ls > 0) & (lt > 0)
        cos = np.einsum("ij,ij->i", ns, nt) / np.maximum(ls * lt, 1e-300)
        angle = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
        keep = np.flatnonzero(flat & (angle > 90.0))
        order = keep[np.argsort(-angle[keep], kind="stable")]
        s0, s1 = (np.asarray(x, dtype=float) for x in self.stats["patch_area_share"])
        names = self.pairs.names
        return [
            {
                "features": tuple(names[int(j)] for j in self.base_triangles[i]),
                "angle": float(angle[i]),
                "source_share": float(s0[i]),
                "target_share": float(s1[i]),
            }
            for i in order
        ]

    def map_points(self, points: npt.ArrayLike, direction: Direction = "source_to_target") -> VolumeMapResult:
        """The volume map (docs/method.md §5): x ↦ Σ_i λ_i(x; cage) · image_i.

        The cage is the closed main surface of the mesh the points live on (holes capped); its
        vertices' images come from the surface map. Reports per point whether the image lies
        inside the other mesh and its distance to that surface.
        """
        cv, cf, ci, tv, tf = self._cage(direction)
        cage = self._cages.get(direction)
        if cage is None:
            cage = self._cages[direction] = MvcCage(cv, cf)
        return cage.map_points(ci, points, tv, tf)


def cross_parameterize(
    source: str | os.PathLike[str] | Rig | Mesh,
    target: str | os.PathLike[str] | Rig | Mesh,
    pairs: str | os.PathLike[str] | FeaturePairs,
    *,
    min_working_vertices: int = 1500,
    max_subdivisions: int = 3,
    migration_smoothing_sweeps: int = 0,
    base_shape: BaseShape = "equilateral",
    split_rounds: int = 4,
    reproject_rounds: int = 6,
    reproject_lowpass_steps: int = 5,
    reproject_radius: float = 0.03,
    guide: npt.ArrayLike | None = None,
) -> CrossMap:
    """Maps two genus-0 characters onto each other through their feature points.

    Works on the main welded surfaces (holes capped); results are on the original vertices and
    faces. The whole stage runs in Rust (``cvp_core::cross::cross_parameterize``):

    - the path network splits a mesh locally where no consistent path fits, at most
      `split_rounds` times per path and mesh;
    - `migration_smoothing_sweeps` Gauss-Seidel sweeps of smoothing with vertex migration
      across patches (0, the default: it did not lower the remesh error);
    - the composed map is then *reprojected*: `reproject_rounds` rounds (0 turns it off) of a
      smoothed alignment (`reproject_lowpass_steps` low-pass steps of the displacement) followed
      by local closest points within `reproject_radius` × the source's bbox diagonal; the
      source → target map is recomputed as the inverse of the reprojected one.

    `guide`, when given, is a dense first guess of the correspondence: (N_main, 3) positions of
    the source's main-surface vertices on the target, in target coordinates (a
    :class:`~cvp_rs.register.Registration`'s ``main_positions``). The target's paths then follow
    the source's carried over by it, not by affine fits of the nearby pairs.

    Raises :class:`MeshError` for a genus mismatch, a surface that is not a 2-manifold, or
    two features no consistent path joins within `split_rounds` local splits (naming them),
    :class:`ArgumentError` / :class:`FeatureError` for too few or coinciding features.
    """
    src = load_any(source, prefer_rig=True)
    tgt = load_any(target, prefer_rig=False)
    fp = pairs if isinstance(pairs, FeaturePairs) else load_features(pairs, src, tgt)
    d = _core.cross_parameterize(
        src.surface().handle(),
        tgt.surface().handle(),
        np.ascontiguousarray(fp.source_main, dtype=np.int64),
        np.ascontiguousarray(fp.target_main, dtype=np.int64),
        list(fp.names),
        min_working_vertices,
        max_subdivisions,
        migration_smoothing_sweeps,
        base_shape,
        split_rounds,
        reproject_rounds,
        reproject_lowpass_steps,
        reproject_radius,
        None if guide is None else np.ascontiguousarray(guide, dtype=np.float64),
    )
    t2s = d["target_to_source"]
    s2t = d["source_to_target"]
    t2s_map = SurfaceMap(t2s["face"], t2s["bary"], src.positions, src.faces)
    s2t_map = SurfaceMap(s2t["face"], s2t["bary"], tgt.positions, tgt.faces)
    stats = d["stats"]
    return CrossMap(
        pairs=fp,
        base_triangles=d["base_triangles"],
        path_ends=d["path_ends"],
        source_paths=d["source_paths"],
        target_paths=d["target_paths"],
        source_patch=d["source_patch"],
        target_patch=d["target_patch"],
        target_to_source=t2s_map,
        source_to_target=s2t_map,
        stats=stats,
        source=src,
        target=tgt,
    )
