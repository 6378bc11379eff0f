"""Animation transfer end to end (docs/method.md §6): skeleton, binding weights, UVs, clips, glTF out.

The output skeleton lives under one *armature* node: the similarity (rotation, uniform scale,
translation) that best aligns the source's feature points with the target's. Inside it, every
joint keeps the source's bind orientation and gets its bind position from the volume map, so
rotation keys copy unchanged and the character still stands the way the target stands (Z-up
sources land in Y-up targets, centimetre sources in metre targets). The skinned mesh node sits at
the scene root without a transform of its own.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from . import _core
from .atomic import write_atomic
from .complete import complete_features
from .cross import CrossMap, cross_parameterize
from .envelope import (
    EnvelopeMode,
    PartsMode,
    apply_part_rules,
    check_modes,
    enveloped,
    part_rules,
    uv_from_envelope,
    weights_from_envelope,
    with_envelopes,
)
from .errors import ArgumentError, FileFormatError
from .features import FORMAT, FeaturePairs, load_features, parse_features
from .gltf_writer import write_transfer
from .proxy import PROXY_ABOVE, PROXY_VERTICES, lift_cross_map, lift_pairs, with_proxies
from .rest_pose import (
    RefineMode,
    RestMode,
    check_rest_mode,
    correction_report,
    needs_refinement,
    normalized,
    to_posed,
)
from .results import FeatureEntry, MaxInfluences, PartRule, TransferReport, TransferTimes
from .rig import Mesh, Rig, load_mesh, load_rig

if TYPE_CHECKING:
    from ._core import _TransferDict

Progress = Callable[[str], None]


@dataclass(eq=False)
class Transfer:
    """A transferred rig: inspect the pieces, then :meth:`save` a glTF."""

    source: Rig
    target: Mesh
    pairs: FeaturePairs
    cross_map: CrossMap
    armature: np.ndarray  # (4, 4) target space ← armature space
    joints: np.ndarray  # (J, 3) joint bind positions in target space
    joint_inside: np.ndarray  # (J,) bool
    joint_distance: np.ndarray  # (J,) distance to the target surface
    bind: np.ndarray  # (J, 4, 4) joint bind matrices in armature space
    weight_joints: np.ndarray  # (N, k) uint16
    weights: np.ndarray  # (N, k) float32
    uv: np.ndarray | None  # (N + S, 2) float32, S = vertices split along UV seams
    clips: list[str]
    # Output faces and, per output vertex, the target vertex it copies (identity for the first N).
    faces: np.ndarray
    vertex_of_output: np.ndarray
    report: TransferReport
    # (J, 4) xyzw: per joint the rotation taking the source's rest frame onto the target's
    # (armature frame); `bind` carries it. See cvp_rs.rest_pose for `rest` and `normalized`.
    rest_correction: np.ndarray
    rest: RestMode = "target"
    normalized: bool = False

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Writes a binary glTF atomically (temporary file + rename): a failure leaves nothing."""
        _check_output_path(path)
        return write_atomic(path, write_transfer(self))


#: A base triangle whose patch share of the surface differs by this factor between the two meshes
#: is reported (the report's ``patch_area_mismatch``, a CLI note).
LOOSE_PATCH_RATIO = 5.0


def transfer(
    source: str | os.PathLike[str] | Rig,
    target: str | os.PathLike[str] | Mesh,
    features: str | os.PathLike[str] | FeaturePairs,
    *,
    max_influences: MaxInfluences = 4,
    clips: list[str] | None = None,
    progress: Progress | None = None,
    complete: bool = True,
    envelope: EnvelopeMode = "auto",
    parts: PartsMode = "auto",
    proxy_above: int | None = PROXY_ABOVE,
    proxy_vertices: int = PROXY_VERTICES,
    rest: RestMode = "target",
    normalize_pose: bool = False,
    rest_correction: bool = True,
    refine_pose: RefineMode = "never",
) -> Transfer:
    """Gives `target` the skeleton, weights, UVs and clips of `source` (see the module docs).

    `complete` (the default) first completes the feature pairs (:func:`cvp_rs.complete_features`:
    limb tips, junctions and both sides of every bend, placed on the target by a registration,
    which then also guides the path network); ``complete=False`` uses the given pairs exactly,
    with the paths guided by affine fits of the pairs. Pairs that are already completed (a
    ``FeaturePairs`` with ``registered``) are used as they are.

    A character made of pieces (no single component covers it: :func:`cvp_rs.envelope.
    envelope_reason`) is mapped through an envelope around all its pieces (``envelope="auto"``;
    ``"always"`` / ``"never"`` force it); target parts off the mapped surface get weights by
    `parts` (``"auto"``, ``"nearest"``, ``"rigid"``: :mod:`cvp_rs.envelope`), and the report
    lists each part's rule.

    A character whose main surface has more than `proxy_above` vertices (None: never) is
    completed and cross-parameterized through a decimated proxy of `proxy_vertices` vertices
    (:mod:`cvp_rs.proxy`); the maps are lifted to its full mesh, and the volume map, weights and
    UVs are computed there. The report's ``proxy`` says which side used one.

    Whatever pose the target was modelled in, the output moves like the source: each joint's bind
    frame is turned by its rest-pose correction (``report["rest_pose"]``, :mod:`cvp_rs.rest_pose`;
    ``rest_correction=False`` keeps the source's bind orientations, right only for a target in
    the source's rest pose). `rest` says which pose the file shows when no clip plays:
    ``"target"`` (as modelled) or ``"source"`` (the source's rest pose); ``normalize_pose=True``
    re-poses the target's vertices into the source's rest pose and writes that as the bind mesh.
    A target in another pose is mapped a second time against itself re-posed into the source's
    rest pose (where the path guides and the reprojection see two characters in one pose), and
    the result carried back (:func:`cvp_rs.rest_pose.to_posed`): ``refine_pose="auto"`` does so
    when the mean correction exceeds ``REFINE_ABOVE_DEGREES`` (:func:`cvp_rs.rest_pose.
    needs_refinement`), ``"always"`` always; the default ``"never"`` maps once (about twice as
    fast: the second pass is a whole transfer again).
    """
    if max_influences not in (4, 8):
        raise ArgumentError(f"max_influences: must be 4 or 8, not {max_influences}")
    check_rest_mode(rest, refine_pose)
    check_modes(envelope, parts)
    log = progress or (lambda _msg: None)
    times: dict[str, float] = {}
    t0 = time.perf_counter()
    src0 = source if isinstance(source, Rig) else load_rig(source)
    tgt0 = target if isinstance(target, Mesh) else load_mesh(target)
    src, tgt, envelopes = with_envelopes(src0, tgt0, envelope, log)
    if isinstance(features, FeaturePairs):
        pairs = features if not envelopes else _by_vertex(features, src, tgt)
    else:
        pairs = load_features(features, src, tgt)
    names = [c.name for c in src.clips]
    if clips is not None:
        missing = [c for c in clips if c not in names]
        if missing:
            raise ArgumentError(
                f"clips: {', '.join(repr(c) for c in missing)} not in {src.path} (has {names})"
            )
    times["load"] = time.perf_counter() - t0
    log(
        f"loaded {os.path.basename(src.path)} ({src.joint_count} joints, {len(names)} clips), "
        f"{os.path.basename(tgt.path)} ({len(tgt.positions)} vertices), {len(pairs)} feature pairs"
    )

    given_pairs = pairs
    mirrored = mirrored_pairs(src, tgt, pairs)[0]
    if complete and mirrored:
        log("not completing the features: they describe a mirror image (see the warning)")
    t = time.perf_counter()
    map_src, map_tgt, map_pairs, proxies = with_proxies(src, tgt, pairs, proxy_above, proxy_vertices, log)
    times["proxy"] = time.perf_counter() - t
    if complete and not mirrored and map_pairs.registered is None:
        t = time.perf_counter()
        given = len(map_pairs)
        map_pairs = complete_features(map_src, map_tgt, map_pairs)
        times["complete"] = time.perf_counter() - t
        log(
            f"completed the features: {len(map_pairs) - given} pairs added to the {given} given "
            f"({len(map_pairs.skipped)} proposals skipped)"
        )
    t = time.perf_counter()
    guide = map_pairs.registered if complete and not mirrored else None
    # A first pass that will be mapped again skips the reprojection: its smoothed alignment assumes
    # one pose, and on a posed target it drags images across the bends (method §6.1).
    first_of_two = refine_pose == "always" and rest_correction and not (envelopes or proxies)
    if first_of_two:
        cm = cross_parameterize(map_src, map_tgt, map_pairs, guide=guide, reproject_rounds=0)
    else:
        cm = cross_parameterize(map_src, map_tgt, map_pairs, guide=guide)
    if proxies:
        pairs = lift_pairs(map_pairs, map_src, map_tgt, given=given_pairs)
        cm = lift_cross_map(cm, pairs)
    else:
        pairs = map_pairs
    times["cross_parameterize"] = time.perf_counter() - t
    log(f"surface map: {cm.stats['paths_traced']} paths, {len(cm.base_triangles)} patches")

    t = time.perf_counter()
    t2s, s2t = cm.target_to_source, cm.source_to_target
    has_uv = any(p.uv_sets > 0 for p in src.parts)
    r = _core.transfer(
        np.ascontiguousarray(src.positions, dtype=np.float64),
        np.ascontiguousarray(src.faces, dtype=np.int64),
        np.ascontiguousarray(src.joints, dtype=np.uint16),
        np.ascontiguousarray(src.weights, dtype=np.float32),
        np.ascontiguousarray(src.inverse_bind_matrices, dtype=np.float64),
        np.ascontiguousarray(src.uv0, dtype=np.float32) if has_uv else None,
        src.surface().handle(),
        np.ascontiguousarray(tgt.positions, dtype=np.float64),
        np.ascontiguousarray(tgt.faces, dtype=np.int64),
        tgt.surface().handle(),
        np.ascontiguousarray(pairs.source_vertex, dtype=np.int64),
        np.ascontiguousarray(pairs.target_vertex, dtype=np.int64),
        np.ascontiguousarray(t2s.face, dtype=np.int64),
        np.ascontiguousarray(t2s.bary, dtype=np.float64),
        np.ascontiguousarray(s2t.face, dtype=np.int64),
        np.ascontiguousarray(s2t.bary, dtype=np.float64),
        max_influences,
        joint_parents=np.ascontiguousarray(src.joint_parents, dtype=np.int64),
        rest_correction=rest_correction,
    )
    if enveloped(tgt) is not None:
        r, part_list = _back_to_parts(r, tgt0, tgt, parts)
    else:
        r, part_list = _apply_rules(r, tgt0, parts)
    times["transfer"] = time.perf_counter() - t
    inside = r["joint_inside"]
    moved = len(r["joints_moved_inside"])
    log(
        f"joints: {src.joint_count} mapped, {int((~inside).sum())} outside the target"
        + (f" ({moved} moved back inside)" if moved else "")
    )
    log(
        f"weights: up to {max_influences} influences per vertex; "
        f"UVs {'copied' if r['uv'] is not None else 'none'}"
    )

    corrections, rest_notes = correction_report(
        src.joint_names, r["rest_correction"], r["rest_correction_kind"], r["rest_correction_ring"]
    )
    report: TransferReport = {
        "source": src.path,
        "target": tgt.path,
        "features_file": pairs.path,
        "features": feature_list(pairs),
        "feature_pairs": len(pairs),
        "feature_pairs_given": sum(1 for e in feature_list(pairs) if not e["added"]),
        "joints": src.joint_count,
        "joints_outside_target": [src.joint_names[j] for j in np.flatnonzero(~inside)],
        "joints_moved_inside": [src.joint_names[int(j)] for j in r["joints_moved_inside"]],
        "joint_distance_to_surface_max": float(r["joint_distance"].max()),
        # Where the correspondence is least pinned down: see CrossMap.patch_area_mismatch.
        "patch_area_mismatch": cm.patch_area_mismatch(min_ratio=LOOSE_PATCH_RATIO),
        "patch_normal_mismatch": cm.patch_normal_mismatch(r["armature"][:3, :3]),
        "vertices_off_main_surface": int(r["vertices_off_main_surface"]),
        "uv_seam_vertices_split": int(r["uv_seam_vertices_split"]),
        "max_influences": max_influences,
        "clips": clips if clips is not None else names,
        "cross_parameterization": cm.stats,
        "times": TransferTimes(
            load=times["load"],
            proxy=times["proxy"],
            complete=times.get("complete", 0.0),
            cross_parameterize=times["cross_parameterize"],
            transfer=times["transfer"],
            refine_pose=0.0,
        ),
        "warnings": feature_warnings(src, tgt, given_pairs, r["armature"]),
        "envelope": envelopes,
        "proxy": proxies,
        "parts": part_list,
        "rest_pose": {
            "rest": rest,
            "normalized": normalize_pose,
            "corrected": rest_correction,
            "corrections": corrections,
            "notes": rest_notes,
            "passes": 1,
            "first_pass_largest_degrees": corrections[0]["degrees"] if corrections else 0.0,
        },
    }
    for w in report["warnings"]:
        log(f"warning: {w}")
    for rule in part_list:
        log(f"part {rule['part']} ({rule['vertices']} vertices): {rule['rule']}, {rule['why']}")
    for note in rest_notes:
        log(f"note: {note}")
    out = Transfer(
        source=src0,
        target=tgt0,
        pairs=pairs,
        cross_map=cm,
        armature=r["armature"],
        joints=r["joints"],
        joint_inside=inside,
        joint_distance=r["joint_distance"],
        bind=r["bind"],
        weight_joints=r["weight_joints"],
        weights=r["weights"],
        uv=r["uv"],
        clips=clips if clips is not None else names,
        report=report,
        faces=r["faces"],
        vertex_of_output=r["vertex_of_output"],
        rest_correction=r["rest_correction"],
        rest=rest,
    )
    refine = rest_correction and (
        refine_pose == "always" or (refine_pose == "auto" and needs_refinement(out))
    )
    if refine and (envelopes or proxies):
        # The re-posed stand-in would need its envelope or proxy rebuilt: one pass only.
        report["rest_pose"]["notes"].append(
            "not mapped a second time in the source's rest pose: the "
            + ("envelope" if envelopes else "proxy")
            + " of a posed character is not re-posed"
        )
        refine = False
    if refine:
        log("mapping again against the target re-posed into the source's rest pose")
        t = time.perf_counter()
        flat = normalized(out)
        flat_pairs = _by_vertex(given_pairs, src0, flat.target)
        second = transfer(
            src0,
            flat.target,
            flat_pairs,
            max_influences=max_influences,
            clips=clips,
            complete=complete,
            envelope="never",
            parts=parts,
            proxy_above=None,
            rest=rest,
            refine_pose="never",
        )
        out = to_posed(flat, out, second)
        first_degrees = report["rest_pose"]["corrections"][0]["degrees"]
        rep = second.report
        rep["target"] = tgt0.path
        rep["features_file"] = report["features_file"]
        entries, notes = correction_report(
            src.joint_names, out.rest_correction, _kinds(second), _rings(second)
        )
        rep["rest_pose"] = {
            "rest": rest,
            "normalized": normalize_pose,
            "corrected": True,
            "corrections": entries,
            "notes": notes,
            "passes": 2,
            "first_pass_largest_degrees": first_degrees,
        }
        rep["times"]["refine_pose"] = time.perf_counter() - t
        for key in ("load", "proxy", "complete", "cross_parameterize", "transfer"):
            rep["times"][key] += report["times"][key]
        rep["warnings"] = report["warnings"]
        out = dataclasses.replace(out, report=rep)
    return normalized(out) if normalize_pose else out


def _kinds(tr: Transfer) -> list[str]:
    """Per joint (joint order), how the refined pass found its correction."""
    by = {e["joint"]: e["kind"] for e in tr.report["rest_pose"]["corrections"]}
    return [by[n] for n in tr.source.joint_names]


def _rings(tr: Transfer) -> np.ndarray:
    by = {e["joint"]: e["ring_vertices"] for e in tr.report["rest_pose"]["corrections"]}
    return np.array([by[n] for n in tr.source.joint_names])


def _by_vertex(pairs: FeaturePairs, src: Rig, tgt: Mesh) -> FeaturePairs:
    """The pairs by their raw vertices on `src` and `tgt`: the envelope stand-ins of the original
    pieces, or the target re-posed (same vertices) for a second pass."""
    data = {
        "format": FORMAT,
        "pairs": [
            {"name": n, "source": int(a), "target": int(b), "added": why}
            for n, a, b, why in zip(
                pairs.names, pairs.source_vertex, pairs.target_vertex, pairs.added or [""] * len(pairs)
            )
        ],
    }
    return parse_features(data, src, tgt, pairs.path)


def _apply_rules(r: _TransferDict, tgt: Mesh, parts: PartsMode) -> tuple[_TransferDict, list[PartRule]]:
    """A target with parts beside its main surface: each part's weights by its rule."""
    s = tgt.surface()
    if len(s.components) == 1:
        return r, []
    comp, rules = part_rules(tgt, parts, s.raw_face_of_main_face)
    r = r.copy()
    r["weight_joints"], r["weights"] = apply_part_rules(r["weight_joints"], r["weights"], comp, rules)
    return r, rules


def _back_to_parts(
    r: _TransferDict, tgt: Mesh, stand_in: Mesh, parts: PartsMode
) -> tuple[_TransferDict, list[PartRule]]:
    """The transfer onto a target's envelope, given to the target's own vertices: weights from
    the closest envelope point, then each part's rule; UVs from the closest envelope face."""
    n_env = len(stand_in.positions)
    joints, weights = weights_from_envelope(
        tgt.positions, stand_in.positions, stand_in.faces, r["weight_joints"][:n_env], r["weights"][:n_env]
    )
    comp, rules = part_rules(tgt, parts, None)
    joints, weights = apply_part_rules(joints, weights, comp, rules)
    out = r.copy()
    out["weight_joints"], out["weights"] = joints, weights
    if r["uv"] is not None:
        vo = np.asarray(r["vertex_of_output"], dtype=np.int64)
        uv, faces, vertex_of_output = uv_from_envelope(
            np.asarray(tgt.positions, dtype=np.float64),
            np.asarray(tgt.faces, dtype=np.int64),
            np.asarray(stand_in.positions, dtype=np.float64)[vo],
            np.asarray(r["faces"], dtype=np.int64),
            np.asarray(r["uv"]),
        )
        out["uv"], out["faces"], out["vertex_of_output"] = uv, faces, vertex_of_output
        out["uv_seam_vertices_split"] = len(vertex_of_output) - len(tgt.positions)
    else:
        out["faces"] = np.asarray(tgt.faces, dtype=np.int64)
        out["vertex_of_output"] = np.arange(len(tgt.positions))
        out["uv_seam_vertices_split"] = 0
    out["vertices_off_main_surface"] = len(tgt.positions)
    return out, rules


def feature_list(pairs: FeaturePairs) -> list[FeatureEntry]:
    """Every pair used, given and added: name, raw vertices, and the reason for added ones."""
    reasons = pairs.added or tuple([""] * len(pairs))
    out: list[FeatureEntry] = []
    for i, name in enumerate(pairs.names):
        e: FeatureEntry = {
            "name": name,
            "source_vertex": int(pairs.source_vertex[i]),
            "target_vertex": int(pairs.target_vertex[i]),
            "added": reasons[i],
        }
        out.append(e)
    return out


def mirrored_pairs(src: Rig, tgt: Mesh, pairs: FeaturePairs) -> tuple[bool, float]:
    """(whether the pairs describe a mirror image of the source, how much better a mirrored
    similarity fits them than any proper one): ``cvp_core::complete::mirror_check`` (det < 0 of
    the affine fit *and* a mirrored fit at least ``MIRROR_MARGIN`` = 1.1 times better)."""
    s_pts = np.ascontiguousarray(src.positions[pairs.source_vertex], dtype=np.float64)
    t_pts = np.ascontiguousarray(tgt.positions[pairs.target_vertex], dtype=np.float64)
    return _core.mirror_check(s_pts, t_pts)


def feature_warnings(src: Rig, tgt: Mesh, pairs: FeaturePairs, armature: np.ndarray) -> list[str]:
    """What is wrong with the given pairs themselves, one sentence each (empty when nothing is).

    Mirrored pairs (:func:`mirrored_pairs`): one side's front/back or left/right is swapped, no
    orientation-preserving map honours them, and the rig comes out twisted (limbs crossing the
    body, weights on the wrong limb). The pairs named are those farthest from where the best
    proper similarity (the armature) puts them: the likeliest swapped ones. `pairs` are the
    given ones (a completion adds pairs that follow them, mirror and all).
    """
    mirrored, ratio = mirrored_pairs(src, tgt, pairs)
    if not mirrored:
        return []
    s_pts, t_pts = src.positions[pairs.source_vertex], tgt.positions[pairs.target_vertex]
    mapped = s_pts @ armature[:3, :3].T + armature[:3, 3]
    miss = np.linalg.norm(mapped - t_pts, axis=1)
    worst = [pairs.names[i] for i in np.argsort(-miss, kind="stable")[:6]]
    return [
        f"{pairs.path}: the feature pairs describe a mirror image of the source (a mirrored fit "
        f"misses them {ratio:.2f}x less than any proper one): front/back or left/right "
        "is swapped on one side, so the rig will be twisted. Check the pairs farthest from a proper "
        f"fit first: {', '.join(worst)}"
    ]


def report_json(tr: Transfer) -> str:
    return json.dumps(tr.report, indent=2, sort_keys=True, default=float)


def _check_output_path(path: str | os.PathLike[str]) -> None:
    p = Path(path)
    if p.suffix.lower() != ".glb":
        raise FileFormatError(f"{p}: the output must be a .glb file")
