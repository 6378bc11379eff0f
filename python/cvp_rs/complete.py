"""Automatic completion of a sparse feature set (``cvp_core::complete``).

From the pairs a user marked (as few as 4: head, hands, knees, ...), the source is registered onto
the target (:mod:`cvp_rs.register`) and pairs are added where the source's skeleton says the
paper's base domain needs them: limb tips, junctions (armpits, groin, neck root) and both sides
(front, back) of every bend (knees, elbows, wrists, ankles, the spine). Each added pair carries
its reason; given pairs are never moved or dropped. The registration's positions also guide the
path network of the transfer (:func:`cvp_rs.cross.cross_parameterize`'s ``guide``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from . import _core
from .atomic import write_atomic
from .envelope import EnvelopeMode, check_modes, original_vertices, with_envelopes
from .errors import ArgumentError
from .features import FORMAT, FeaturePairs, load_features
from .proxy import PROXY_ABOVE, PROXY_VERTICES, lift_pairs, with_proxies
from .results import ProposedPair
from .rig import Mesh, Rig, load_any


def complete_features(
    source: str | os.PathLike[str] | Rig,
    target: str | os.PathLike[str] | Rig | Mesh,
    pairs: str | os.PathLike[str] | FeaturePairs,
    *,
    spacing: float = 0.05,
    max_distance: float = 0.03,
    min_bone: float = 0.03,
    envelope: EnvelopeMode = "auto",
    progress: Callable[[str], None] | None = None,
    proxy_above: int | None = PROXY_ABOVE,
    proxy_vertices: int = PROXY_VERTICES,
) -> FeaturePairs:
    """The given `pairs` followed by the pairs the completion adds (module docs; the rules in
    ``cvp_core::complete``). The result's ``added`` holds each pair's reason ("" for given
    pairs), ``skipped`` the proposals not taken and why, ``registered`` the source's main
    vertices on the target (the transfer's path guide).

    `spacing`: smallest distance between two pairs, relative to each mesh's bbox diagonal;
    `max_distance`: how far (same unit) a registered point may lie off the target to be used;
    `min_bone`: bones shorter than this (relative to the source's diagonal) add nothing.

    A character made of pieces is completed on its envelope, as :func:`cvp_rs.transfer` maps it
    (`envelope`: ``auto``, ``always``, ``never``); the result's vertices are then the
    envelope's, and :func:`save_features` writes the pieces' vertices nearest to them.

    A character with more than `proxy_above` main-surface vertices is registered through a
    decimated proxy of `proxy_vertices` (:mod:`cvp_rs.proxy`); the pairs it adds are vertices of
    the full mesh, and ``registered`` is lifted to the full source.

    Raises :class:`ArgumentError` for fewer than 4 pairs, coplanar source pairs or a source
    without a skinned skeleton, :class:`FeatureError` for a bad feature file.
    """
    src = load_any(source, prefer_rig=True)
    if not isinstance(src, Rig):
        raise ArgumentError(f"{src.path}: completion reads the source's skeleton; it has none")
    tgt = load_any(target, prefer_rig=False)
    check_modes(envelope, "auto")
    if not isinstance(pairs, FeaturePairs):
        src, tgt, _ = with_envelopes(src, tgt, envelope, progress or (lambda _m: None))  # type: ignore[arg-type]
    fp = pairs if isinstance(pairs, FeaturePairs) else load_features(pairs, src, tgt)
    if len(fp) < 4:
        raise ArgumentError(f"{fp.path}: {len(fp)} pairs; completion needs at least 4 (not coplanar)")
    ps, pt, pp, used = with_proxies(src, tgt, fp, proxy_above, proxy_vertices, progress or (lambda _m: None))
    if used:
        done = complete_features(
            ps, pt, pp, spacing=spacing, max_distance=max_distance, min_bone=min_bone, proxy_above=None
        )
        return lift_pairs(done, ps, pt, given=fp)
    ss, ts = src.surface(), tgt.surface()
    d = _core.complete_features(
        ss.handle(),
        ts.handle(),
        np.ascontiguousarray(fp.source_main, dtype=np.int64),
        np.ascontiguousarray(fp.target_main, dtype=np.int64),
        list(fp.names),
        list(src.joint_names),
        [int(p) for p in src.joint_parents],
        np.ascontiguousarray(src.bind_positions, dtype=np.float64),
        np.ascontiguousarray(src.joints, dtype=np.uint16),
        np.ascontiguousarray(src.weights, dtype=np.float32),
        spacing=spacing,
        max_distance=max_distance,
        min_bone=min_bone,
    )
    added: list[ProposedPair] = d["added"]
    s_main = np.array([a["source"] for a in added], dtype=np.int64)
    t_main = np.array([a["target"] for a in added], dtype=np.int64)
    zeros = np.zeros(len(added))
    return replace(
        fp,
        names=list(fp.names) + [a["name"] for a in added],
        source_vertex=np.concatenate([fp.source_vertex, ss.raw_of_main_vertex[s_main]]),
        target_vertex=np.concatenate([fp.target_vertex, ts.raw_of_main_vertex[t_main]]),
        source_main=np.concatenate([fp.source_main, s_main]),
        target_main=np.concatenate([fp.target_main, t_main]),
        source_snap_distance=np.concatenate([fp.source_snap_distance, zeros]),
        target_snap_distance=np.concatenate([fp.target_snap_distance, zeros]),
        added=tuple([""] * len(fp)) + tuple(a["reason"] for a in added),
        skipped=tuple(d["skipped"]),
        registered=d["registered"],
    )


def features_json(fp: FeaturePairs, source: Rig | Mesh, target: Rig | Mesh) -> dict:
    """`fp` as a ``cvp-features/1`` document: positions in the files' own spaces (a rig's
    POSITION space, a mesh's coordinates), ``"added": reason`` on added pairs."""

    def file_space(obj: Rig | Mesh, raw: np.ndarray) -> np.ndarray:
        obj, raw = original_vertices(obj, raw)
        p = np.asarray(obj.positions, dtype=np.float64)[raw]
        if isinstance(obj, Rig):
            m = np.linalg.inv(obj.mesh_to_skin)
            p = p @ m[:3, :3].T + m[:3, 3]
        return p

    sp, tp = file_space(source, fp.source_vertex), file_space(target, fp.target_vertex)
    reasons = fp.added or tuple([""] * len(fp))
    out = []
    for i, name in enumerate(fp.names):
        pair: dict = {"name": name, "source": sp[i].tolist(), "target": tp[i].tolist()}
        if reasons[i]:
            pair["added"] = reasons[i]
        if fp.confidence:
            pair["confidence"] = fp.confidence[i]
            pair["reason"] = fp.reasons[i]
        out.append(pair)
    doc: dict = {
        "format": FORMAT,
        "source_file": os.path.basename(source.path),
        "target_file": os.path.basename(target.path),
        "coordinates": "source: the skinned mesh's POSITION space (bind pose as stored); "
        "target: the file's own coordinates",
        "pairs": out,
    }
    if fp.notes:
        doc["notes"] = list(fp.notes)
    if fp.warnings:
        doc["warnings"] = list(fp.warnings)
    return doc


def save_features(
    fp: FeaturePairs, source: Rig | Mesh, target: Rig | Mesh, path: str | os.PathLike[str]
) -> Path:
    """Writes :func:`features_json` atomically (temporary file + rename)."""
    return write_atomic(path, (json.dumps(features_json(fp, source, target), indent=1) + "\n").encode())
