"""3D mean value coordinates of a closed cage and the volume map (Ju, Schaefer & Warren 2005).

The work happens in Rust (``cvp_core::mvc``), in parallel with the GIL released; these functions
only coerce arguments and shape the results::

    w = cvp_rs.mvc_weights(cage_positions, cage_faces, points)          # (P, V), rows sum to 1
    cage = cvp_rs.MvcCage(cage_positions, cage_faces)                   # checked once, reused:
    cage.weights(points), cage.interpolate(points, uv)                  # same results as above
    f = cvp_rs.mvc_interpolate(cage_positions, cage_faces, points, uv)  # (P, D) or (P,)
    m = cvp_rs.volume_map(src_pos, src_faces, src_images, joints, tgt_pos, tgt_faces)
    m.positions, m.inside, m.distance

The cage must be one closed, consistently oriented 2-manifold (e.g. ``Surface.main_positions``
/ ``main_faces`` of a closed character, or ``closed_positions`` / ``closed_faces``); points on the
surface get the linear interpolation of the surface there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from . import _core
from .errors import ArgumentError


def _matrix(name: str, a: npt.ArrayLike, dtype: npt.DTypeLike, cols: int | None = 3) -> np.ndarray:
    """A C-contiguous 2-D array of `dtype`; ArgumentError naming `name` for any other shape."""
    try:
        m = np.ascontiguousarray(a, dtype=dtype)
    except (TypeError, ValueError) as e:
        raise ArgumentError(f"{name}: cannot convert to a {np.dtype(dtype).name} array: {e}") from None
    if m.ndim != 2 or (cols is not None and m.shape[1] != cols):
        want = f"(N, {cols})" if cols is not None else "(N, D)"
        raise ArgumentError(f"{name}: expected shape {want}, got {m.shape}")
    return m


def mvc_weights(vertices: npt.ArrayLike, faces: npt.ArrayLike, points: npt.ArrayLike) -> np.ndarray:
    """(P, V) mean value coordinates λ_i(x) of each point with respect to the closed cage.

    Rows sum to 1 and reproduce the points: ``w @ vertices == points`` (to rounding). A point on the
    surface gets its barycentric coordinates on the triangle it lies on (1 on a vertex).
    """
    return _core.mvc_weights(
        _matrix("vertices", vertices, np.float64),
        _matrix("faces", faces, np.int64),
        _matrix("points", points, np.float64),
    )


def mvc_interpolate(
    vertices: npt.ArrayLike, faces: npt.ArrayLike, points: npt.ArrayLike, values: npt.ArrayLike
) -> np.ndarray:
    """Σ_i λ_i(x) values_i at every point, without forming the (P, V) weight matrix.

    ``values`` is (V,) or (V, D); the result is (P,) or (P, D) accordingly.
    """
    vals, flat = _values(values)
    out = _core.mvc_interpolate(
        _matrix("vertices", vertices, np.float64),
        _matrix("faces", faces, np.int64),
        _matrix("points", points, np.float64),
        vals,
    )
    return out[:, 0] if flat else out


def _values(values: npt.ArrayLike) -> tuple[np.ndarray, bool]:
    """(V, D) float64 values and whether the caller gave (V,)."""
    vals = np.asarray(values)
    flat = vals.ndim == 1
    return _matrix("values", vals[:, None] if flat else vals, np.float64, cols=None), flat


class MvcCage:
    """A closed cage checked once and kept for any number of queries.

    ``MvcCage(vertices, faces)`` runs the checks of :func:`mvc_weights` (closed, oriented,
    connected 2-manifold, finite, no zero-area face) and builds the per-face tables; its
    :meth:`weights` and :meth:`interpolate` then give exactly the bits of the one-shot functions,
    without paying for the checks again (about the cost of a few dozen points on a 100k-face cage).
    """

    __slots__ = ("_cage",)

    def __init__(self, vertices: npt.ArrayLike, faces: npt.ArrayLike) -> None:
        self._cage = _core.MvcCage(
            _matrix("vertices", vertices, np.float64), _matrix("faces", faces, np.int64)
        )

    @property
    def vertex_count(self) -> int:
        return self._cage.vertex_count

    @property
    def face_count(self) -> int:
        return self._cage.face_count

    def __repr__(self) -> str:
        return f"MvcCage({self.vertex_count} vertices, {self.face_count} faces)"

    def weights(self, points: npt.ArrayLike) -> np.ndarray:
        """(P, V) mean value coordinates, as :func:`mvc_weights`."""
        return self._cage.weights(_matrix("points", points, np.float64))

    def interpolate(self, points: npt.ArrayLike, values: npt.ArrayLike) -> np.ndarray:
        """Σ_i λ_i(x) values_i, (P,) or (P, D) like ``values``, as :func:`mvc_interpolate`."""
        vals, flat = _values(values)
        out = self._cage.interpolate(_matrix("points", points, np.float64), vals)
        return out[:, 0] if flat else out

    def map_points(
        self,
        cage_images: npt.ArrayLike,
        points: npt.ArrayLike,
        target_vertices: npt.ArrayLike,
        target_faces: npt.ArrayLike,
    ) -> VolumeMapResult:
        """:func:`volume_map` through this cage (the same bits, without re-checking the cage)."""
        d = self._cage.map_points(
            _matrix("cage_images", cage_images, np.float64),
            _matrix("points", points, np.float64),
            _matrix("target_vertices", target_vertices, np.float64),
            _matrix("target_faces", target_faces, np.int64),
        )
        return VolumeMapResult(**d)


@dataclass(frozen=True, eq=False)
class VolumeMapResult:
    """Points mapped through a cage, and where they land relative to the target surface."""

    #: (P, 3) Σ_i λ_i(x; cage) · image_i.
    positions: np.ndarray
    #: (P,) bool: the mapped point is inside the closed target (generalized winding number > 1/2).
    inside: np.ndarray
    #: (P,) unsigned distance from the mapped point to the target's triangles.
    distance: np.ndarray


def volume_map(
    cage_vertices: npt.ArrayLike,
    cage_faces: npt.ArrayLike,
    cage_images: npt.ArrayLike,
    points: npt.ArrayLike,
    target_vertices: npt.ArrayLike,
    target_faces: npt.ArrayLike,
) -> VolumeMapResult:
    """Maps ``points`` from cage space to target space: x ↦ Σ_i λ_i(x; cage) · cage_images[i].

    ``cage_images[i]`` is the image of cage vertex i on the target (source vertex i's
    correspondence). ``inside``/``distance`` report how each image sits relative to the target
    mesh, e.g. joints landing just outside a thin limb.
    """
    d = _core.volume_map(
        _matrix("cage_vertices", cage_vertices, np.float64),
        _matrix("cage_faces", cage_faces, np.int64),
        _matrix("cage_images", cage_images, np.float64),
        _matrix("points", points, np.float64),
        _matrix("target_vertices", target_vertices, np.float64),
        _matrix("target_faces", target_faces, np.int64),
    )
    return VolumeMapResult(**d)
