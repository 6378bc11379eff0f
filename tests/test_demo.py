"""The bundled demo (Knight → SMPL): what a first-time user sees must animate without artefacts."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import cvp_rs
import numpy as np
import pytest
from cvp_rs.examples import example_path
from data_paths import pair_files

ARM_PARTS = ("Shoulder", "UpperArm", "LowerArm", "Palm", "MiddleHand", "Thumb", "Thumb2")
# SMPL stands in a T-pose, y up, armpits at y ≈ 1.41: skin below 1.30 and within the torso
# (|x| < 0.2) is chest, belly or flank, which an arm joint must not carry.
TORSO_BELOW_ARMPITS_Y, TORSO_HALF_WIDTH = 1.30, 0.2


def arm_weight_on_torso(tr: cvp_rs.Transfer, side: str) -> float:
    """Fraction of the arm joints' weight mass on the torso below the armpits."""
    names = tr.source.joint_names
    joints = [i for i, n in enumerate(names) if n in {f"{p}.{side}" for p in ARM_PARTS}]
    n = len(tr.target.positions)
    mass = (tr.weights[:n] * np.isin(tr.weight_joints[:n], joints)).sum(axis=1)
    p = tr.target.positions
    torso = (p[:, 1] < TORSO_BELOW_ARMPITS_Y) & (np.abs(p[:, 0]) < TORSO_HALF_WIDTH)
    return float((mass * torso).sum() / mass.sum())


@pytest.fixture(scope="module")
def demo():
    return cvp_rs.transfer(example_path("source"), example_path("target"), example_path("features"))


@pytest.mark.parametrize("side", ["L", "R"])
def test_demo_arm_weights_stay_off_the_torso(demo, side):
    # Measured 0.098 (L) and 0.099 (R); with the test data's 21-pair file as given the left arm
    # carries 0.240 of its weight on the chest and flank, which walks as a "wing".
    assert arm_weight_on_torso(demo, side) < 0.2


def test_demo_arm_joints_land_inside_the_target(demo):
    names = demo.source.joint_names
    for side in "LR":
        for part in ("Shoulder", "UpperArm", "LowerArm"):
            j = names.index(f"{part}.{side}")
            assert demo.joint_inside[j], f"{part}.{side} outside the target"


# SMPL stands with y up: its hip joints sit at y ≈ 0.85–0.9, its knees at ≈ 0.5 (the kneecap
# features at 0.54, the backs of the knees at 0.52).
HIP_JOINTS_ABOVE_Y = 0.7
KNEE_JOINTS_Y = (0.40, 0.62)
LEG_POINTS = ("l_knee", "r_knee", "l_hip", "r_hip")


def test_demo_hip_joints_land_at_the_targets_hips(demo):
    # Measured 0.80 (L) and 0.82 (R); with the test data file's leg points 0.59 and 0.56 (below).
    names = demo.source.joint_names
    for side in "LR":
        y = demo.joints[names.index(f"UpperLeg.{side}")][1]
        assert y > HIP_JOINTS_ABOVE_Y, f"UpperLeg.{side} at y = {y:.2f}"


def knee_heights(tr: cvp_rs.Transfer) -> list[float]:
    names = tr.source.joint_names
    return [float(tr.joints[names.index(f"LowerLeg.{side}")][1]) for side in "LR"]


def test_demo_knee_joints_land_at_the_targets_knees(demo):
    # Measured 0.42 (L) and 0.47 (R). Without the completion the left one lands below the knee
    # (next test).
    for side, y in zip("LR", knee_heights(demo)):
        assert KNEE_JOINTS_Y[0] < y < KNEE_JOINTS_Y[1], f"LowerLeg.{side} at y = {y:.2f}"


def test_without_completion_the_left_knee_lands_below_the_knee(demo):
    """Why the demo completes its pairs: with the 21 given pairs alone the knight's left-knee
    ring maps below SMPL's knee (measured y 0.37 and 0.49); the pairs the completion adds (both
    sides of the hips' bends, junctions at the wrists and shoulders) bring both into the knee
    band (0.42 and 0.47)."""
    exact = cvp_rs.transfer(demo.source, demo.target, example_path("features"), complete=False)
    left, right = knee_heights(exact)
    assert left < KNEE_JOINTS_Y[0] and KNEE_JOINTS_Y[0] < right < KNEE_JOINTS_Y[1]
    assert demo.report["feature_pairs"] > demo.report["feature_pairs_given"] == 21
    added = [e["added"] for e in demo.report["features"] if e["added"]]
    assert any("bend at UpperLeg.L" in a for a in added), added


@pytest.mark.needs_data
def test_demo_features_are_the_test_data_file_corrected(demo):
    """The test data's 21 pairs with the knight's points reflected front/back and its four leg
    points re-placed at its leg joints (tools/correct_knight_features.py, which reproduces the
    bundled file exactly); SMPL's points and the names are the given ones."""
    sys.path.insert(0, str(ROOT / "tools"))
    from correct_knight_features import corrected

    s, t, f = pair_files("Quaternius_KnightCharacter__SMPL_human_man.json")
    doc = json.loads(Path(f).read_text())
    bundled_doc = json.loads(example_path("features").read_text())
    assert corrected(doc, demo.source) == bundled_doc
    given = cvp_rs.load_features(f, demo.source, demo.target)
    bundled = cvp_rs.load_features(example_path("features"), demo.source, demo.target)
    assert list(bundled.names) == list(given.names)
    np.testing.assert_array_equal(bundled.target_vertex, given.target_vertex)
    # The given pairs are a mirror image (the transfer warns); the bundled ones are not.
    assert cvp_rs.transfer(s, t, f, complete=False).report["warnings"]
    assert demo.report["warnings"] == []
    # Each re-placed leg point is at its joint's height (skin space is z up), within 0.1 leg length.
    rig, names = demo.source, list(demo.source.joint_names)
    bind = rig.bind_positions
    for k in np.flatnonzero(np.isin(given.names, LEG_POINTS)):
        side, kind = given.names[k].split("_")
        joint = bind[names.index(("LowerLeg." if kind == "knee" else "UpperLeg.") + side.upper())]
        length = (
            bind[names.index("UpperLeg." + side.upper())][2] - bind[names.index("Foot." + side.upper())][2]
        )
        z = rig.positions[bundled.source_vertex[k]][2]
        assert abs(z - joint[2]) < 0.1 * length, given.names[k]


@pytest.mark.needs_data
def test_test_data_features_bleed_the_left_arm_and_compress_the_legs():
    """The reasons for the demo's corrections (front/back, leg points), kept as measured facts: the
    given pairs used exactly (``complete=False``; the file is a mirror image, so the transfer
    would not complete it either)."""
    s, t, f = pair_files("Quaternius_KnightCharacter__SMPL_human_man.json")
    tr = cvp_rs.transfer(s, t, f, complete=False)
    assert arm_weight_on_torso(tr, "L") > 0.2
    # And the reason for re-placing the knight's leg points: its "knees" are on the top of the
    # thighs and its "hips" at the waist, so its hip joints land at SMPL's knees.
    names = tr.source.joint_names
    assert all(tr.joints[names.index(f"UpperLeg.{s}")][1] < HIP_JOINTS_ABOVE_Y for s in "LR")
    # The transfer points at the loose spot itself.
    loose = {frozenset(m["features"]) for m in tr.report["patch_area_mismatch"]}
    assert frozenset({"l_elbow", "belly", "l_shoulder"}) in loose


# --- `cvp-rs demo`: one folder, nothing left beside it ---------------------------------------------

ROOT = Path(__file__).resolve().parents[1]


def test_demo_writes_one_folder(tmp_path, monkeypatch, capsys):
    from cvp_rs.cli import DEMO_FILES, main

    monkeypatch.chdir(tmp_path)
    assert DEMO_FILES == ("knight_on_smpl.glb", "knight_on_smpl.png", "knight_on_smpl.report.json")
    assert main(["demo", "--quiet"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cvp-demo"]
    assert sorted(p.name for p in (tmp_path / "cvp-demo").iterdir()) == sorted(DEMO_FILES)
    out = capsys.readouterr().out
    assert "cvp-demo/knight_on_smpl.glb" in out and "cvp-demo/knight_on_smpl.png" in out
    rig = cvp_rs.load_rig(tmp_path / "cvp-demo" / "knight_on_smpl.glb")
    assert rig.joint_count == 31 and len(rig.clips) == 12
    # -o DIR: created with its parents; run again over it, the same three files.
    nested = tmp_path / "a" / "b"
    assert main(["demo", "-o", str(nested), "--quiet"]) == 0
    assert main(["demo", "-o", str(nested), "--quiet"]) == 0
    assert sorted(p.name for p in nested.iterdir()) == sorted(DEMO_FILES)


@pytest.mark.parametrize(
    "name, message",
    [("x.glb", "-o names the demo's folder"), ("afile", "it is a file, not a folder")],
)
def test_demo_bad_output(tmp_path, capsys, name, message):
    from cvp_rs.cli import main

    (tmp_path / "afile").write_text("")
    assert main(["demo", "-o", str(tmp_path / name), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cvp-rs: error: ") and message in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


@pytest.mark.skipif(shutil.which("git") is None, reason="needs git")
def test_demo_leaves_a_clone_clean(tmp_path):
    """Run where a user runs it, the root of a clone: `git status` shows nothing. The clone is a
    fresh repository holding this checkout's .gitignore (committed or not), so the check is of the
    file under test."""
    from cvp_rs.cli import main

    git = lambda *a: subprocess.run(["git", *a], cwd=tmp_path, check=True, capture_output=True, text=True)  # noqa: E731
    git("init", "-q")
    shutil.copy(ROOT / ".gitignore", tmp_path / ".gitignore")
    git("add", ".gitignore")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "ignore")
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        assert main(["demo", "--quiet"]) == 0
    finally:
        os.chdir(cwd)
    assert (tmp_path / "cvp-demo" / "knight_on_smpl.glb").is_file()
    assert git("status", "--porcelain", "--untracked-files=all").stdout == ""
