"""Bone directions on real pairs (issue 25): does the output move like the source?

For every pair and every clip, the source is posed by its clip and the transfer's output, read
back from the written glb with ``cvp_rs.load_rig``, by its own channels, at ``--frames`` times
spread over the clip (first and last key included). For every *bone* (a joint and one of its
children, the child's subtree driving vertices and the bind length above 1e-4 of the skeleton's
size), the angle between

- the source's bone direction in its **skin space** (the frame of its inverse bind matrices and
  of its feature points: the armature similarity maps this frame, not the source's world, onto
  the target; a source's ``skin_to_world`` can turn it, CesiumMan's by a quarter turn), and
- the output's bone direction in its file's world, mapped back by the rotation part of
  ``Transfer.armature`` (target ← armature similarity).

Goal (docs/method.md §6): the source's rotation keys give every output bone the source's world
orientation, median ≤ 3°, 95th percentile ≤ 10°. Each pair is transferred twice in the same run,
``rest_correction=True`` (the rest-pose correction C_j) and ``rest_correction=False`` (the source's
bind orientations kept: the baseline). The *rest* column is the same angle between the source's
bind pose and the output's bind pose (no clip): how far the target, as modelled, stands from the
source's rest pose.

Pairs: the test-data files (``tests/data/features``; the Knight → SMPL one with its front/back
mirror corrected, ``benches/features``), the answer-key pairs Husky ↔ ShibaInu
(``benches/features``), with ``--suggest`` each pair once more with ``cvp_rs.suggest_features``'
pairs, and the Husky onto its own bind-pose surface (suggested pairs) as the metric's floor.

Run: ``python benches/bone_directions.py [--frames 20] [--suggest] [--out
benches/results/bone_directions.md] [--picture docs/images/rest_pose_cesiumman_smpl.png]``.
Writes the markdown table (also to stdout), a ``.json`` beside it with per-bone numbers, and the
picture: CesiumMan → SMPL at four frames of its walk, the source, the output with the
correction and the output without it.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import cvp_rs
import numpy as np
from cvp_rs.geometry import forward_kinematics, trs_to_matrix
from cvp_rs.pose import local_pose

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT / "tests"))
from data_paths import FEATURES, SOURCES, TARGETS, require_data  # noqa: E402

GOAL_MEDIAN, GOAL_P95 = 3.0, 10.0
MIN_BONE = 1e-4  # of the skeleton's bind extent
PICTURE = ROOT / "docs" / "images" / "rest_pose_cesiumman_smpl.png"
BENCH_FEATURES = HERE / "features"


@dataclass
class Pair:
    label: str
    source: Path
    target: Path
    features: Path
    suggest: bool = False


def pairs(suggest: bool) -> list[Pair]:
    knight = BENCH_FEATURES / "Quaternius_KnightCharacter__SMPL_human_man.front_back_corrected.json"
    out = []
    for fp in sorted(FEATURES.glob("*.json")):
        s, t = fp.stem.split("__")
        feats = knight if s == "Quaternius_KnightCharacter" else fp
        out.append(Pair(f"{s} → {t}", SOURCES / f"{s}.glb", next(TARGETS.glob(t + ".*")), feats))
    for fp in sorted(BENCH_FEATURES.glob("*_static.json")):
        s, t = fp.stem.split("__")
        out.append(Pair(f"{s} → {t}", SOURCES / f"{s}.glb", TARGETS / f"{t}.obj", fp))
    if suggest:
        out += [Pair(p.label, p.source, p.target, p.features, True) for p in list(out)]
    # The metric's floor: the Husky onto its own bind-pose surface (suggested pairs): 0° expected.
    husky = SOURCES / "Quaternius_Husky.glb"
    out.append(
        Pair(
            "Quaternius_Husky → its own surface (identity)",
            husky,
            TARGETS / "Quaternius_Husky_static.obj",
            husky,
            True,
        )
    )
    return out


# --- the metric -------------------------------------------------------------------------------------


def deforming(rig: cvp_rs.Rig) -> np.ndarray:
    """(J,) bool: the joint has weight > 0 on some vertex."""
    d = np.zeros(rig.joint_count, dtype=bool)
    d[np.unique(rig.joints[rig.weights > 0])] = True
    return d


def bones(rig: cvp_rs.Rig) -> list[tuple[int, int]]:
    """(joint, child) pairs whose child's subtree drives vertices and whose bind length is above
    MIN_BONE of the skeleton's extent."""
    par = rig.joint_parents
    sub = deforming(rig).copy()  # the child's subtree drives vertices: child or a descendant deforms
    changed = True
    while changed:
        changed = False
        for j, p in enumerate(par):
            if p >= 0 and sub[j] and not sub[p]:
                sub[p] = changed = True
    b = rig.bind_positions
    size = float(np.linalg.norm(b.max(0) - b.min(0))) or 1.0
    return [
        (int(p), c)
        for c, p in enumerate(par)
        if p >= 0 and sub[c] and np.linalg.norm(b[c] - b[p]) > MIN_BONE * size
    ]


def joint_globals(rig: cvp_rs.Rig, clip: cvp_rs.Clip | None, t: float) -> np.ndarray:
    """(J, 4, 4) joint transforms in skin space: posed by `clip` at `t`, or the bind pose."""
    if clip is None:
        return rig.bind_matrices
    return forward_kinematics(trs_to_matrix(*local_pose(rig, clip, t)), rig.joint_parents)


def directions(glob: np.ndarray, bone_list: list[tuple[int, int]]) -> np.ndarray:
    """(B, 3) unit bone directions (zero for a bone of zero length)."""
    p = glob[:, :3, 3]
    d = p[[c for _, c in bone_list]] - p[[j for j, _ in bone_list]]
    n = np.linalg.norm(d, axis=1, keepdims=True)
    return np.where(n > 0, d / np.where(n > 0, n, 1), 0.0)


def rotation_part(m: np.ndarray) -> np.ndarray:
    """The proper rotation of a similarity's (or any) linear part (polar decomposition)."""
    u, _, vt = np.linalg.svd(m[:3, :3])
    d = np.ones(3)
    d[2] = np.sign(np.linalg.det(u @ vt))
    return (u * d) @ vt


def angles(src_dir: np.ndarray, out_dir: np.ndarray) -> np.ndarray:
    """(B,) degrees between matching unit directions (NaN where either is zero)."""
    ok = (np.linalg.norm(src_dir, axis=1) > 0) & (np.linalg.norm(out_dir, axis=1) > 0)
    c = np.clip(np.einsum("ij,ij->i", src_dir, out_dir), -1.0, 1.0)
    return np.where(ok, np.degrees(np.arccos(c)), np.nan)


def frame_times(clip: cvp_rs.Clip, frames: int) -> list[float]:
    from cvp_rs.preview import frame_times as spread

    return spread(clip, frames)


def output_directions(out: cvp_rs.Rig, rot: np.ndarray, glob: np.ndarray, bl) -> np.ndarray:
    """The output's bone directions in its file's world, mapped back by the armature rotation."""
    w = glob[:, :3, 3] @ out.skin_to_world[:3, :3].T  # directions only: translation drops out
    d = w[[c for _, c in bl]] - w[[j for j, _ in bl]]
    d = d @ rot  # rot.T @ d per row
    n = np.linalg.norm(d, axis=1, keepdims=True)
    return np.where(n > 0, d / np.where(n > 0, n, 1), 0.0)


def detached(rig: cvp_rs.Rig) -> list[tuple[int, int]]:
    """(joint, partner): each deforming leaf joint whose parent does not deform (a foot hung from
    the root and placed by translation keys: an IK bake), with the nearest deforming joint at
    bind that is neither its ancestor nor its descendant (the shin it visually ends)."""
    par = rig.joint_parents
    d = deforming(rig)
    has_child = np.zeros(rig.joint_count, dtype=bool)
    has_child[par[par >= 0]] = True
    anc: list[set[int]] = [set() for _ in range(rig.joint_count)]
    for j in range(rig.joint_count):
        k = int(par[j])
        while k >= 0:
            anc[j].add(k)
            k = int(par[k])
    b = rig.bind_positions
    out = []
    for j in np.flatnonzero(d):
        if par[j] < 0 or d[par[j]] or has_child[j]:
            continue
        cand = [int(k) for k in np.flatnonzero(d) if k != j and k not in anc[j] and j not in anc[k]]
        if cand:
            out.append((int(j), min(cand, key=lambda k: float(np.linalg.norm(b[k] - b[j])))))
    return out


def measure(src: cvp_rs.Rig, tr, out: cvp_rs.Rig, frames: int) -> dict:
    """Per clip (F, B) angles, the rest-pose (bind) angles, and per detached joint (see
    :func:`detached`) the (F,) distance to its partner over its bind distance, source and output."""
    bl = bones(src)
    det = detached(src)
    rot = rotation_part(tr.armature)
    rest = angles(directions(src.bind_matrices, bl), output_directions(out, rot, out.bind_matrices, bl))

    def gaps(glob: np.ndarray, bind: np.ndarray) -> np.ndarray:
        p, q = glob[:, :3, 3], bind[:, :3, 3]
        return np.array([np.linalg.norm(p[j] - p[k]) / np.linalg.norm(q[j] - q[k]) for j, k in det])

    per_clip, gap_src, gap_out = {}, {}, {}
    for name in tr.clips:
        sc = next(c for c in src.clips if c.name == name)
        oc = next(c for c in out.clips if c.name == name)
        rows, gs, go = [], [], []
        for t in frame_times(sc, frames):
            s_glob, o_glob = joint_globals(src, sc, t), joint_globals(out, oc, t)
            rows.append(angles(directions(s_glob, bl), output_directions(out, rot, o_glob, bl)))
            gs.append(gaps(s_glob, src.bind_matrices))
            go.append(gaps(o_glob, out.bind_matrices))
        per_clip[name] = np.array(rows)
        gap_src[name], gap_out[name] = np.array(gs), np.array(go)
    return {
        "bones": bl,
        "rest": rest,
        "clips": per_clip,
        "detached": det,
        "gap_src": gap_src,
        "gap_out": gap_out,
    }


def summary(src: cvp_rs.Rig, m: dict, worst: int = 4) -> dict:
    """Median, 95th percentile and max over every bone, clip and frame; the same over *chain*
    bones (the parent's only counted bone, the one its correction can align exactly) and
    *branch* bones (a parent with several, e.g. chest → neck and both shoulders: one rotation
    aligns at most one of them; the rest is the target's proportions); per bone the median, max
    and range over the frames; the worst bones by median; detached joints' gaps."""
    names = src.joint_names
    bl = m["bones"]
    stack = np.concatenate(list(m["clips"].values()), axis=0)  # (frames over clips, B)
    kids = np.bincount([j for j, _ in bl], minlength=src.joint_count)
    branch = np.array([kids[j] > 1 for j, _ in bl])

    def stats(a: np.ndarray) -> dict:
        a = a[np.isfinite(a)]
        if not a.size:
            return {"median": float("nan"), "p95": float("nan"), "max": float("nan")}
        return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)), "max": float(a.max())}

    per_bone_med = np.nanmedian(stack, axis=0)
    per_bone_max = np.nanmax(stack, axis=0)
    per_bone_range = per_bone_max - np.nanmin(stack, axis=0)
    order = np.argsort(-np.nan_to_num(per_bone_med, nan=-1))
    size = float(np.ptp(src.bind_positions, axis=0).max())
    length = [float(np.linalg.norm(src.bind_positions[c] - src.bind_positions[j]) / size) for j, c in bl]
    det_rows = []
    for i, (j, k) in enumerate(m["detached"]):
        diff = {c: float(np.abs(m["gap_out"][c][:, i] - m["gap_src"][c][:, i]).max()) for c in m["clips"]}
        worst_clip = max(diff, key=lambda c: diff[c])
        walk = next((c for c in m["clips"] if "walk" in c.lower()), worst_clip)
        gs, go = m["gap_src"][walk][:, i], m["gap_out"][walk][:, i]
        det_rows.append(
            {
                "joint": names[j],
                "partner": names[k],
                "worst_clip": worst_clip,
                "worst_difference": diff[worst_clip],
                "walk_clip": walk,
                "walk_source": [float(gs.min()), float(gs.max())],
                "walk_output": [float(go.min()), float(go.max())],
            }
        )
    return {
        "bones": len(bl),
        "branch_bones": int(branch.sum()),
        "samples": int(np.isfinite(stack).sum()),
        **stats(stack.ravel()),
        "chain": stats(stack[:, ~branch].ravel()),
        "branch": stats(stack[:, branch].ravel()),
        "max_range": float(np.nanmax(per_bone_range)),
        "rest_median": float(np.nanmedian(m["rest"])),
        "rest_max": float(np.nanmax(m["rest"])),
        "worst": [
            {
                "bone": f"{names[bl[b][0]]}→{names[bl[b][1]]}",
                "median": float(per_bone_med[b]),
                "max": float(per_bone_max[b]),
                "branch": bool(branch[b]),
                "length": length[b],
            }
            for b in order[:worst]
        ],
        "detached": det_rows,
        "per_clip": {k: stats(a.ravel()) for k, a in m["clips"].items()},
        "per_bone": {
            f"{names[j]}→{names[c]}": {
                "median": float(per_bone_med[b]),
                "max": float(per_bone_max[b]),
                "range": float(per_bone_range[b]),
                "rest": float(m["rest"][b]),
                "branch": bool(branch[b]),
                "length": length[b],
            }
            for b, (j, c) in enumerate(bl)
        },
    }


# --- running ---------------------------------------------------------------------------------------


def run_pair(pair: Pair, frames: int, work: Path) -> dict:
    src = cvp_rs.load_rig(pair.source)
    tgt = cvp_rs.load_mesh(pair.target)
    feats = cvp_rs.suggest_features(src, tgt) if pair.suggest else pair.features
    row: dict = {"pair": pair.label, "features": "suggested" if pair.suggest else pair.features.name}
    for on in (True, False):
        t0 = time.perf_counter()
        tr = cvp_rs.transfer(src, tgt, feats, rest_correction=on)
        glb = work / f"{pair.source.stem}__{pair.target.stem}__{int(on)}.glb"
        tr.save(glb)
        out = cvp_rs.load_rig(glb)
        s = summary(src, measure(src, tr, out, frames))
        s["time_s"] = time.perf_counter() - t0
        row["on" if on else "off"] = s
        glb.unlink()
    row["clips"] = len(row["on"]["per_clip"])
    return row


def _goal(s: dict) -> str:
    return "yes" if s["median"] <= GOAL_MEDIAN and s["p95"] <= GOAL_P95 else "no"


def _bone_list(s: dict) -> str:
    return "; ".join(
        f"{b['bone']} {b['median']:.1f}° (max {b['max']:.1f}°, {'branch' if b['branch'] else 'chain'}, "
        f"{100 * b['length']:.0f} % of the skeleton)"
        for b in s["worst"]
    )


def _cell(text: str) -> str:
    """`text` for a markdown table cell (clip names such as ``HumanArmature|Walking``)."""
    return text.replace("|", "\\|")


def _short(features: str) -> str:
    return "suggested" if features == "suggested" else "file"


def markdown(rows: list[dict], frames: int) -> str:
    out = [
        "| pair | features | clips × frames, bones (branch) | median on / off | p95 on / off | max on / off "
        "| chain p95 on / off | branch p95 on / off | range on | rest median / max | goal (on) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "error" in r:
            out.append(f"| {r['pair']} | {r['features']} | error: {r['error']} |||||||||")
            continue
        on, off = r["on"], r["off"]
        out.append(
            f"| {r['pair']} | {r['features']} "
            f"| {r['clips']} × {frames}, {on['bones']} ({on['branch_bones']}) "
            f"| {on['median']:.2f}° / {off['median']:.1f}° | {on['p95']:.1f}° / {off['p95']:.1f}° "
            f"| {on['max']:.1f}° / {off['max']:.1f}° "
            f"| {on['chain']['p95']:.1f}° / {off['chain']['p95']:.1f}° "
            f"| {on['branch']['p95']:.1f}° / {off['branch']['p95']:.1f}° | {on['max_range']:.1f}° "
            f"| {on['rest_median']:.1f}° / {on['rest_max']:.1f}° | {_goal(on)} |"
        )
    out.append(
        "\n*chain*: bones whose parent has no other counted bone (its correction can align exactly that "
        "one); *branch*: bones from a joint with several (pelvis → spine and both hips, chest → neck and "
        "both shoulders), of which one rotation aligns at most one, the others keep the target's own "
        "proportions. *range*: the largest change of one bone's angle over every clip and frame (0: the "
        "angle is the same at every frame, a rest-pose offset, not motion). *rest*: the angle between the "
        "source's bind pose and the output's, no clip.\n"
    )
    out.append("Worst bones, correction on (per-bone median over every clip and frame):\n")
    out += [f"- {r['pair']} ({r['features']}): {_bone_list(r['on'])}" for r in rows if "error" not in r]
    out.append("\nThe same, correction off:\n")
    out += [f"- {r['pair']} ({r['features']}): {_bone_list(r['off'])}" for r in rows if "error" not in r]
    det = [
        (r, d, r["off"]["detached"][i])
        for r in rows
        if "error" not in r
        for i, d in enumerate(r["on"]["detached"])
    ]
    if det:
        out.append(
            "\nDetached joints: deforming leaf joints hung from a joint that drives no vertex (the root), "
            "placed by their own translation keys (an IK bake), against the nearest deforming joint neither "
            "above nor below them (the shin they end). Distance over its bind distance (1 = attached as at "
            "bind), min–max over the walk's frames, and the largest |output − source| over every clip:\n"
        )
        out.append(
            "| pair | joint – partner | walk: source | output on | output off | worst on / off (clip) |"
        )
        out.append("|---|---|---|---|---|---|")
        for r, d, doff in det:
            out.append(
                f"| {r['pair']} ({_short(r['features'])}) | {d['joint']} – {d['partner']} "
                f"| {d['walk_source'][0]:.2f}–{d['walk_source'][1]:.2f} "
                f"| {d['walk_output'][0]:.2f}–{d['walk_output'][1]:.2f} "
                f"| {doff['walk_output'][0]:.2f}–{doff['walk_output'][1]:.2f} "
                f"| {d['worst_difference']:.2f} ({_cell(d['worst_clip'])}) / {doff['worst_difference']:.2f} "
                f"({_cell(doff['worst_clip'])}) |"
            )
    return "\n".join(out) + "\n"


# --- the picture -----------------------------------------------------------------------------------


def picture(path: Path, work: Path, frames: int = 4, panel_width: int = 300) -> None:
    """CesiumMan → SMPL at `frames` times of the walk: the source (placed in the target's world
    by the armature), the output with the correction and the output without it, one scale and
    one window for the whole picture, every strip in the source's frame carried through the
    armature, so a bone off the source's direction shows as a limb off the source's."""
    import dataclasses

    from cvp_rs.preview import (
        _compose,
        _find_clip,
        _posed_panel,
        carry_frame,
        character_frame,
        vertex_colours,
    )

    src = cvp_rs.load_rig(SOURCES / "CesiumMan.glb")
    tgt = cvp_rs.load_mesh(TARGETS / "SMPL_human_man.obj")
    feats = FEATURES / "CesiumMan__SMPL_human_man.json"
    s_frame = character_frame(src)
    clip = _find_clip(src, None)
    times = frame_times(clip, frames)
    outs = []
    for on in (True, False):
        glb = work / f"picture_{int(on)}.glb"
        cvp_rs.transfer(src, tgt, feats, rest_correction=on).save(glb)
        outs.append((on, cvp_rs.load_rig(glb)))
        glb.unlink()
    ref = outs[0][1]
    frame = carry_frame(s_frame, src, ref)
    place = ref.skin_to_world @ np.linalg.inv(src.skin_to_world)  # source world → target world

    def moved(p: np.ndarray) -> np.ndarray:
        return p @ place[:3, :3].T + place[:3, 3]

    rows = []
    row = []
    for t in times:
        panel = _posed_panel(src, clip, t, f"source CesiumMan: {clip.name} t={t:.2f}s", frame)
        panel = dataclasses.replace(panel, vertices=moved(panel.vertices), joints=moved(panel.joints))
        row.append((panel, vertex_colours(src)))
    rows.append(row)
    for on, out in outs:
        oc = _find_clip(out, clip.name)
        what = "correction on" if on else "correction off (baseline)"
        rows.append(
            [
                (_posed_panel(out, oc, t, f"SMPL, {what}: t={t:.2f}s", frame), vertex_colours(out))
                for t in times
            ]
        )
    pv = _compose(rows, panel_width, same_scale=True)
    from PIL import Image

    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(pv.image).quantize(colors=128).save(path, optimize=True)


def _revision() -> str:
    """The commit measured, and whether the core's sources differ from it (the extension is built
    from the working tree)."""
    import subprocess

    def git(*a: str) -> str:
        r = subprocess.run(["git", "-C", str(ROOT), *a], capture_output=True, text=True, check=False)
        return r.stdout.rstrip("\n")

    head = git("rev-parse", "--short", "HEAD") or "unknown"
    dirty = [ln[3:] for ln in git("status", "--porcelain", "--", "rust", "python/cvp_rs").splitlines()]
    return head + (f" (uncommitted: {', '.join(dirty)})" if dirty else "")


def _rounded(x):
    if isinstance(x, float):
        return round(x, 4)
    if isinstance(x, dict):
        return {k: _rounded(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_rounded(v) for v in x]
    return x


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(HERE / "results" / "bone_directions.md"))
    ap.add_argument("--frames", type=int, default=20, help="frames per clip (default 20)")
    ap.add_argument("--suggest", action="store_true", help="each pair once more with suggested pairs")
    ap.add_argument("--picture", default=str(PICTURE), help="the CesiumMan → SMPL picture ('' for none)")
    args = ap.parse_args(argv)
    require_data()
    work = Path(tempfile.mkdtemp(prefix="bone_directions_"))
    rows = []
    for p in pairs(args.suggest):
        t = time.perf_counter()
        try:
            r = run_pair(p, args.frames, work)
        except cvp_rs.CvpError as e:
            r = {"pair": p.label, "features": "suggested" if p.suggest else p.features.name, "error": str(e)}
        rows.append(r)
        print(f"{p.label} [{r['features']}]: {time.perf_counter() - t:.1f} s", flush=True)
    text = markdown(rows, args.frames)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        f"# Bone directions on real pairs (generated by benches/bone_directions.py, "
        f"{time.strftime('%Y-%m-%d')})\n\n"
        f"cvp-rs {cvp_rs.__version__}, commit {_revision()}. Angle between each source bone's "
        "direction (skin space) and "
        "the output's (read back from the glb, mapped back by the armature rotation), every clip at "
        f"{args.frames} frames; on = `rest_correction=True`, off = `rest_correction=False`, same run. "
        f"Goal: median ≤ {GOAL_MEDIAN:g}°, p95 ≤ {GOAL_P95:g}°. *rest*: the same angle between the "
        "source's bind pose and the output's (the pose difference the correction removes).\n\n" + text
    )
    out.with_suffix(".json").write_text(
        json.dumps(_rounded({"frames": args.frames, "pairs": rows}), indent=1) + "\n"
    )
    if args.picture:
        picture(Path(args.picture), work)
        print(f"picture: {args.picture}")
    work.rmdir()
    print(text)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("RAYON_NUM_THREADS", "2")
    sys.exit(main())
