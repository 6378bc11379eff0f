"""Feature-point pairs: the `cvp-features/1` JSON format of tests/data/README.md."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import _core
from .envelope import envelope_endpoints
from .errors import FeatureError, FileFormatError
from .results import ProposedPair
from .rig import Mesh, Rig, load_any

FORMAT = "cvp-features/1"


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
    #: Per pair, why the completion added it ("" for a pair the user gave); empty when no pair
    #: says (a file's ``"added"`` entries are read back).
    added: tuple[str, ...] = ()
    #: Proposals the completion did not take, and why (:func:`cvp_rs.complete_features`).
    skipped: tuple[ProposedPair, ...] = ()
    #: The completion's registration: (N_main, 3) source main vertices on the target.
    registered: np.ndarray | None = None
    #: Per pair, how sure :func:`cvp_rs.suggest_features` is (0–1) and its rule; empty when no
    #: pair was suggested.
    confidence: tuple[float, ...] = ()
    reasons: tuple[str, ...] = ()
    #: What a user must check about these pairs, one sentence each.
    warnings: tuple[str, ...] = ()
    #: How the pairs were found (the frames and kind :func:`cvp_rs.suggest_features` chose).
    notes: tuple[str, ...] = ()

    def __len__(self) -> int:
        return len(self.names)


def _endpoint(path: str, name: str, side: str, e: object) -> int | list[float]:
    """One endpoint as the core takes it; JSON values of the wrong type are refused here."""
    where = f"{path}: pair '{name}' {side}"
    if isinstance(e, bool):
        raise FeatureError(f"{where}: expected a vertex index or [x, y, z], got {e!r}")
    if isinstance(e, int):
        if not -(2**63) <= e < 2**63:  # the core reads 64-bit indices
            raise FeatureError(f"{where}: vertex index {e} is out of range")
        return e
    if (
        not isinstance(e, list)
        or len(e) != 3
        or not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in e)
    ):
        raise FeatureError(f"{where}: expected a vertex index or [x, y, z], got {json.dumps(e)[:80]}")
    return [float(c) for c in e]


def _is_unicode(s: str) -> bool:
    """False for a string with a lone surrogate (which UTF-8, and the core, cannot take)."""
    try:
        s.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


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
    added: list[str] = []
    for i, pr in enumerate(pairs):
        if not isinstance(pr, dict) or "source" not in pr or "target" not in pr:
            raise FeatureError(f"{path}: pair {i}: expected an object with 'source' and 'target'")
        name = pr.get("name", f"pair{i}")
        if not isinstance(name, str):
            raise FeatureError(f"{path}: pair {i}: 'name' must be a string")
        if not _is_unicode(name):  # JSON's "\ud800" escapes decode to text no file can hold
            raise FeatureError(f"{path}: pair {i}: 'name' {json.dumps(name)} has a lone surrogate")
        if name in names:
            raise FeatureError(f"{path}: pair {i}: name '{name}' is used twice")
        names.append(name)
        why = pr.get("added", "")
        if not isinstance(why, str) or not _is_unicode(why):
            raise FeatureError(f"{path}: pair '{name}': 'added' must be a string (the reason)")
        added.append(why)
    ends = {
        side: envelope_endpoints(
            obj, [_endpoint(path, n, side, pr[side]) for n, pr in zip(names, pairs)], path, names, side
        )
        for side, obj in (("source", source), ("target", target))
    }

    # A rig's positions are in its file's POSITION space; its surface is in skin space.
    def to_skin(obj: Rig | Mesh) -> np.ndarray:
        m = obj.mesh_to_skin if isinstance(obj, Rig) else np.eye(4)
        return np.ascontiguousarray(m, dtype=np.float64)

    d = _core.snap_feature_pairs(
        path,
        names,
        source.surface().handle(),
        ends["source"],
        to_skin(source),
        target.surface().handle(),
        ends["target"],
        to_skin(target),
    )
    return FeaturePairs(
        path,
        names,
        d["source_vertex"],
        d["target_vertex"],
        d["source_main"],
        d["target_main"],
        d["source_snap_distance"],
        d["target_snap_distance"],
        added=tuple(added) if any(added) else (),
    )


def load_features(
    path: str | os.PathLike[str],
    source: str | os.PathLike[str] | Rig | Mesh,
    target: str | os.PathLike[str] | Rig | Mesh,
) -> FeaturePairs:
    """Reads a ``cvp-features/1`` file and snaps each endpoint onto its mesh's main surface.

    Endpoints are vertex indices (file order) or positions (source: the glTF POSITION space;
    target: the file's coordinates). The snapping and its checks run in the core
    (``cvp_core::io::features::snap_feature_pairs``: a position must lie within 1 % of the bbox
    diagonal of a main-surface vertex). Raises :class:`FeatureError` for fewer than 4 pairs, a
    vertex used twice, an index out of range, a position too far from the surface, or an unknown
    format.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise FileFormatError(f"{p}: cannot read: {e}") from None
    try:
        data = json.loads(text)
    except (ValueError, RecursionError) as e:
        # ValueError: a JSONDecodeError, or an integer of more than sys.get_int_max_str_digits()
        # digits; RecursionError: arrays or objects nested deeper than the recursion limit.
        raise FeatureError(f"{p}: not valid JSON: {e}") from None
    src = load_any(source, prefer_rig=True)
    tgt = load_any(target, prefer_rig=False)
    return parse_features(data, src, tgt, str(p))
