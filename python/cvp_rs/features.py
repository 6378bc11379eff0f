"""Feature-point pairs: the `cvp-features/1` JSON format of tests/data/README.md."""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import FeatureError, FileFormatError
from .rig import Mesh, Rig, load_any

FORMAT = "cvp-features/1"
#: A position endpoint must lie within this fraction of the bbox diagonal of a main-surface vertex.
SNAP_TOLERANCE = 0.01
MIN_PAIRS = 4


@dataclass(frozen=True, eq=False)
class FeaturePairs:
    """U corresponding feature points, each snapped onto a vertex of its mesh's main surface.

    ``source_vertex``/``target_vertex`` are raw (file-order) vertex indices; ``source_main``/
    ``target_main`` the same vertices on the main surfaces; ``*_snap_distance`` how far a position
    endpoint was from the vertex it snapped to (0 for index endpoints).
    """

    path: str
    names: list[str]
    source_vertex: np.ndarray
    target_vertex: np.ndarray
    source_main: np.ndarray
    target_main: np.ndarray
    source_snap_distance: np.ndarray
    target_snap_distance: np.ndarray

    def __len__(self) -> int:
        return len(self.names)


def _resolve(
    path: str, obj: Rig | Mesh, side: str, endpoints: list, names: list[str]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    surf = obj.surface()
    main_of_raw = surf.main_vertex_of_raw
    main_pos = surf.main_positions
    tol = SNAP_TOLERANCE * surf.bbox_diagonal
    n_raw = len(obj.positions)
    mesh_name = os.path.basename(obj.path)
    raw_out, main_out, dist_out = [], [], []
    for name, e in zip(names, endpoints):
        where = f"{path}: pair '{name}' {side}"
        if isinstance(e, bool):
            raise FeatureError(f"{where}: expected a vertex index or [x, y, z], got {e!r}")
        if isinstance(e, int):
            if not 0 <= e < n_raw:
                raise FeatureError(
                    f"{where}: vertex index {e} is out of range ({mesh_name} has {n_raw} vertices)"
                )
            m = int(main_of_raw[e])
            if m < 0:
                raise FeatureError(f"{where}: vertex {e} is not on the main surface of {mesh_name}")
            raw_out.append(e)
            main_out.append(m)
            dist_out.append(0.0)
            continue
        if (
            not isinstance(e, list)
            or len(e) != 3
            or not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in e)
        ):
            raise FeatureError(f"{where}: expected a vertex index or [x, y, z], got {json.dumps(e)[:80]}")
        x = np.array(e, dtype=np.float64)
        if not np.isfinite(x).all():
            raise FeatureError(f"{where}: position {e} is not finite")
        if isinstance(obj, Rig):  # positions are in the file's POSITION space
            x = obj.mesh_to_skin[:3, :3] @ x + obj.mesh_to_skin[:3, 3]
        d2 = ((main_pos - x) ** 2).sum(axis=1)
        m = int(np.argmin(d2))
        dist = math.sqrt(float(d2[m]))
        if dist > tol:
            raise FeatureError(
                f"{where}: position {e} is {dist:.4g} from the nearest vertex of {mesh_name}'s main surface "
                f"(more than {SNAP_TOLERANCE:.0%} of its bbox diagonal, {tol:.4g}); "
                "wrong mesh or coordinates?"
            )
        raw_out.append(int(surf.raw_of_main_vertex[m]))
        main_out.append(m)
        dist_out.append(dist)
    main_arr = np.array(main_out, dtype=np.int64)
    seen: dict[int, str] = {}
    for name, m in zip(names, main_arr):
        if int(m) in seen:
            raise FeatureError(
                f"{path}: pairs '{seen[int(m)]}' and '{name}' use the same {side} vertex "
                f"{int(surf.raw_of_main_vertex[m])} of {mesh_name} (after snapping)"
            )
        seen[int(m)] = name
    return np.array(raw_out, dtype=np.int64), main_arr, np.array(dist_out)


def parse_features(
    data: object, source: Rig | Mesh, target: Rig | Mesh, path: str = "<features>"
) -> FeaturePairs:
    """Validates already-parsed JSON ``data`` against the two meshes (see :func:`load_features`)."""
    if not isinstance(data, dict):
        raise FeatureError(f"{path}: expected a JSON object with 'format' and 'pairs'")
    fmt = data.get("format")
    if fmt != FORMAT:
        raise FeatureError(f"{path}: unknown format {fmt!r} (expected '{FORMAT}')")
    pairs = data.get("pairs")
    if not isinstance(pairs, list):
        raise FeatureError(f"{path}: 'pairs' must be a list")
    names: list[str] = []
    for i, pr in enumerate(pairs):
        if not isinstance(pr, dict) or "source" not in pr or "target" not in pr:
            raise FeatureError(f"{path}: pair {i}: expected an object with 'source' and 'target'")
        name = pr.get("name", f"pair{i}")
        if not isinstance(name, str):
            raise FeatureError(f"{path}: pair {i}: 'name' must be a string")
        if name in names:
            raise FeatureError(f"{path}: pair {i}: name '{name}' is used twice")
        names.append(name)
    if len(pairs) < MIN_PAIRS:
        raise FeatureError(f"{path}: {len(pairs)} pairs; at least {MIN_PAIRS} are needed (15-30 recommended)")
    s_raw, s_main, s_d = _resolve(path, source, "source", [p["source"] for p in pairs], names)
    t_raw, t_main, t_d = _resolve(path, target, "target", [p["target"] for p in pairs], names)
    return FeaturePairs(path, names, s_raw, t_raw, s_main, t_main, s_d, t_d)


def load_features(
    path: str | os.PathLike, source: str | os.PathLike | Rig | Mesh, target: str | os.PathLike | Rig | Mesh
) -> FeaturePairs:
    """Reads a ``cvp-features/1`` file and snaps each endpoint onto its mesh's main surface.

    Endpoints are vertex indices (file order) or positions (source: skin space; target: the
    file's coordinates). Raises :class:`FeatureError` for fewer than 4 pairs, a vertex used twice,
    an index out of range, a position too far from the surface, or an unknown format.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise FileFormatError(f"{p}: cannot read: {e}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise FeatureError(f"{p}: not valid JSON: {e}") from None
    src = load_any(source, prefer_rig=True)
    tgt = load_any(target, prefer_rig=False)
    return parse_features(data, src, tgt, str(p))
