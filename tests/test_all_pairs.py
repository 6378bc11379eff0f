"""Every shared source onto every shared target of its kind transfers (issue 19), with left and
right kept.

Bipeds (CesiumMan, the knight, the mannequin, the robot) go onto SMPL; quadrupeds (Fox, Husky,
ShibaInu) onto the two static dogs, the koala, the cat and the cow. Where the data has no feature
file, the pairs are placed by a stated rule (``benches/place_features.py``: ``place_biped``, eight
pairs in scene axes; ``place_quadruped`` with ``lenient``, nine: nose, tail tip, paws, ears, head
top), as an animator marks them, and the transfer completes them.

Left/right: for every pair of joints whose names differ only by a side token (``L``/``R``,
``Left``/``Right``) and lie apart across the source's left axis, the transferred pair lies apart
the same way across the target's. The source's left axis comes from the pairs (left minus right
endpoints); the target's is +X for SMPL (a file with l/r swapped on SMPL fails here: checked
by hand, its left arm joints land at x < 0), and from the pairs for the quadruped targets.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import cvp_rs
import numpy as np
import pytest
from data_paths import FEATURES, SOURCES, TARGETS

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benches"))
from place_features import SPARSE_QUADRUPED, biped_features_for, features_for  # noqa: E402

pytestmark = pytest.mark.needs_data
BIPEDS = [
    "CesiumMan.glb",
    "Quaternius_KnightCharacter.glb",
    "GDQuest_mannequiny-0.3.0.glb",
    "RobotExpressive.glb",
]
QUADRUPEDS = ["Fox.glb", "Quaternius_Husky.glb", "Quaternius_ShibaInu.glb"]
QUADRUPED_TARGETS = [
    "Quaternius_Husky_static.obj",
    "Quaternius_ShibaInu_static.obj",
    "koala_low_resolution.obj",
    "cat-low-resolution.obj",
    "spot_low_resolution.obj",
]
PAIRS = [(s, "SMPL_human_man.obj") for s in BIPEDS] + [(s, t) for s in QUADRUPEDS for t in QUADRUPED_TARGETS]
QUADRUPED_RULE = [*SPARSE_QUADRUPED, "l_ear", "r_ear", "head_top"]
SIDE = {"l": "l", "left": "l", "r": "r", "right": "r"}


def _tokens(name: str) -> list[str]:
    return [t.lower() for t in re.findall(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+|\d+", name)]


def side_pairs(names: list[str]) -> list[tuple[int, int]]:
    """(left joint, right joint) of every name pair that differs only by a side token, else (for
    names left unpaired) by a side token and a trailing serial number (Fox: ``b_LeftLeg01_015`` /
    ``b_RightLeg01_019``); a name whose counterpart is not unique is left out."""
    sided = {}
    for j, n in enumerate(names):
        toks = _tokens(n)
        sides = [SIDE[t] for t in toks if t in SIDE]
        if len(sides) == 1:
            sided[j] = (sides[0], [t for t in toks if t not in SIDE])
    out: list[tuple[int, int]] = []
    for trim in (False, True):
        groups: dict[tuple[str, ...], dict[str, list[int]]] = {}
        for j, (side, key) in sided.items():
            if trim and len(key) > 1 and key[-1].isdigit():
                key = key[:-1]
            groups.setdefault(tuple(key), {"l": [], "r": []})[side].append(j)
        for g in groups.values():
            if len(g["l"]) == 1 and len(g["r"]) == 1:
                out.append((g["l"][0], g["r"][0]))
                del sided[g["l"][0]], sided[g["r"][0]]
    return sorted(out)


def _left_axis(points: np.ndarray, names: list[str]) -> np.ndarray:
    """Mean of (left endpoint − right endpoint) over the pairs named l_* / r_*."""
    idx = {n: i for i, n in enumerate(names)}
    d = [
        points[idx[n]] - points[idx["r_" + n[2:]]]
        for n in names
        if n.startswith("l_") and "r_" + n[2:] in idx
    ]
    v = np.mean(d, axis=0)
    return v / np.linalg.norm(v)


def _pairs_file(tmp_path: Path, source: str, target: str) -> Path:
    shared = FEATURES / f"{source[:-4]}__{target[:-4]}.json"
    if shared.exists():
        return shared
    r, m = cvp_rs.load_rig(SOURCES / source), cvp_rs.load_mesh(TARGETS / target)
    if target.startswith("SMPL"):
        d = biped_features_for(r, m)
    else:
        d = features_for(r, m, QUADRUPED_RULE, lenient=True)
    p = tmp_path / f"{source[:-4]}__{target[:-4]}.json"
    p.write_text(json.dumps(d))
    return p


def test_side_pairs_reads_the_shared_namings():
    assert side_pairs(["b_LeftLeg01_015", "b_RightLeg01_019", "b_Tail01_012"]) == [(0, 1)]
    assert side_pairs(["Ear1.L", "Ear1.R", "thigh.l", "thigh.r"]) == [(0, 1), (2, 3)]
    assert side_pairs(["leg_joint_L_1", "leg_joint_R_1", "Skeleton_arm_joint_L__4_"]) == [(0, 1)]
    # Two left candidates for one right: ambiguous, left out.
    assert side_pairs(["arm_L_4", "arm_L_3", "arm_R"]) == []


@pytest.mark.parametrize("source,target", PAIRS, ids=[f"{s[:-4]}->{t[:-4]}" for s, t in PAIRS])
def test_every_source_onto_every_target_of_its_kind(tmp_path, source, target):
    tr = cvp_rs.transfer(SOURCES / source, TARGETS / target, _pairs_file(tmp_path, source, target))
    assert np.isfinite(tr.joints).all() and np.isfinite(tr.bind).all()
    assert np.allclose(tr.weights.sum(axis=1), 1.0, atol=1e-4)
    # Left and right kept: the pairs give each mesh's left axis.
    pairs = tr.pairs
    given = [i for i, e in enumerate(tr.report["features"]) if not e["added"]]
    names = [pairs.names[i] for i in given]
    src = tr.cross_map.source
    s_left = _left_axis(src.positions[pairs.source_vertex[given]], names)
    # SMPL's left is +X (it stands +Y up facing +Z), whatever the pairs say; the quadruped
    # targets' left is where the pairs put it.
    t_pts = tr.cross_map.target.positions[pairs.target_vertex[given]]
    t_left = np.array([1.0, 0.0, 0.0]) if target.startswith("SMPL") else _left_axis(t_pts, names)
    s_bind = tr.source.bind_positions
    s_diag = float(np.linalg.norm(np.ptp(src.positions, axis=0)))
    checked = 0
    for jl, jr in side_pairs(tr.source.joint_names):
        apart = float((s_bind[jl] - s_bind[jr]) @ s_left)
        if abs(apart) < 0.02 * s_diag:
            continue
        got = float((tr.joints[jl] - tr.joints[jr]) @ t_left)
        assert np.sign(got) == np.sign(apart), (
            tr.source.joint_names[jl],
            tr.source.joint_names[jr],
            apart,
            got,
        )
        checked += 1
    assert checked >= 2, "no side pairs to check"
    out = tr.save(tmp_path / "out.glb")
    assert cvp_rs.load_rig(out).joint_count == tr.source.joint_count
