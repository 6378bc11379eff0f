"""The main surface of a character: welded, analysed, with maps back to the file's vertices."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import _core
from .errors import ArgumentError
from .results import SurfaceSummary

#: Weld tolerance relative to the bounding-box diagonal (tests/data/README.md uses the same).
DEFAULT_WELD_TOLERANCE = 1e-6


@dataclass(frozen=True)
class Component:
    """One connected component of the welded mesh."""

    faces: int
    vertices: int
    edges: int
    boundary_loops: int
    euler_characteristic: int
    genus: int | None
    area: float
    closed: bool
    manifold: bool
    consistently_oriented: bool


@dataclass(frozen=True, eq=False)
class Surface:
    """A mesh welded by position, its topology, and its main component.

    Index conventions: *raw* = the file's own vertex/face order; *welded* = after merging equal
    positions; *main* = compact indices of the main surface. ``-1`` means "not on the main surface".
    """

    name: str
    raw_vertex_count: int
    raw_face_count: int
    welded_of_raw: np.ndarray
    raw_of_welded: np.ndarray
    degenerate_faces: np.ndarray
    duplicate_faces: np.ndarray
    components: list[Component]
    component_of_face: np.ndarray
    boundary_loops: list[list[int]]
    non_manifold_edges: np.ndarray
    non_manifold_vertices: np.ndarray
    misoriented_edges: np.ndarray
    main_component: int
    main_positions: np.ndarray
    main_faces: np.ndarray
    main_vertex_of_raw: np.ndarray
    raw_of_main_vertex: np.ndarray
    main_face_of_raw: np.ndarray
    raw_face_of_main_face: np.ndarray
    closed_positions: np.ndarray | None = field(repr=False)
    closed_faces: np.ndarray | None = field(repr=False)
    #: The same surface on the Rust side (opaque): `cross_parameterize` works on it directly, so
    #: its feature indices and main component are exactly this surface's, prepared once. It is
    #: not pickled (None after unpickling; `Rig.surface()` / `Mesh.surface()` rebuild it).
    prepared: _core.PreparedSurface | None = field(repr=False)

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["prepared"] = None
        return state

    @classmethod
    def from_arrays(
        cls,
        name: str,
        positions: np.ndarray,
        faces: np.ndarray,
        weld_tolerance: float = DEFAULT_WELD_TOLERANCE,
        main_component: int | None = None,
    ) -> Surface:
        p = np.ascontiguousarray(positions, dtype=np.float64)
        f = np.ascontiguousarray(faces, dtype=np.int64)
        d = _core.prepare_surface(name, p, f, weld_tolerance, main_component)
        # Field by field (not **d) so that mypy checks the binding's keys against the fields.
        return cls(
            name=name,
            raw_vertex_count=len(p),
            raw_face_count=len(f),
            welded_of_raw=d["welded_of_raw"],
            raw_of_welded=d["raw_of_welded"],
            degenerate_faces=d["degenerate_faces"],
            duplicate_faces=d["duplicate_faces"],
            components=[Component(**c) for c in d["components"]],
            component_of_face=d["component_of_face"],
            boundary_loops=d["boundary_loops"],
            non_manifold_edges=d["non_manifold_edges"],
            non_manifold_vertices=d["non_manifold_vertices"],
            misoriented_edges=d["misoriented_edges"],
            main_component=d["main_component"],
            main_positions=d["main_positions"],
            main_faces=d["main_faces"],
            main_vertex_of_raw=d["main_vertex_of_raw"],
            raw_of_main_vertex=d["raw_of_main_vertex"],
            main_face_of_raw=d["main_face_of_raw"],
            raw_face_of_main_face=d["raw_face_of_main_face"],
            closed_positions=d["closed_positions"],
            closed_faces=d["closed_faces"],
            prepared=d["prepared"],
        )

    def handle(self) -> _core.PreparedSurface:
        """The Rust-side surface (:attr:`prepared`), for the core's stages."""
        if self.prepared is None:
            raise ArgumentError(
                f"{self.name}: this Surface was unpickled and lost its Rust-side half; "
                "take it from rig.surface() / mesh.surface() again"
            )
        return self.prepared

    @property
    def welded_count(self) -> int:
        return len(self.raw_of_welded)

    @property
    def main(self) -> Component:
        return self.components[self.main_component]

    @property
    def genus(self) -> int | None:
        """Genus of the main surface (None when it is not an orientable manifold)."""
        return self.main.genus

    @property
    def bbox_diagonal(self) -> float:
        lo, hi = self.main_positions.min(axis=0), self.main_positions.max(axis=0)
        return float(np.linalg.norm(hi - lo))

    def summary(self) -> SurfaceSummary:
        """The facts a user checks before a transfer, as plain data."""
        return {
            "vertices_raw": self.raw_vertex_count,
            "vertices_welded": self.welded_count,
            "faces": self.raw_face_count,
            "degenerate_faces": int(len(self.degenerate_faces)),
            "duplicate_faces": int(len(self.duplicate_faces)),
            "components": len(self.components),
            "boundary_loops": len(self.boundary_loops),
            "non_manifold_edges": int(len(self.non_manifold_edges)),
            "non_manifold_vertices": int(len(self.non_manifold_vertices)),
            "misoriented_edges": int(len(self.misoriented_edges)),
            "main_component": self.main_component,
            "main_vertices": int(len(self.main_positions)),
            "main_faces": int(len(self.main_faces)),
            "main_closed": self.main.closed,
            "main_boundary_loops": self.main.boundary_loops,
            "main_genus": self.main.genus,
        }
