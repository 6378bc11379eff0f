"""The bundled demo (Knight → SMPL): what a first-time user sees must animate without artefacts."""

from __future__ import annotations

import cvp_rs
import numpy as np
import pytest
from cvp_rs.examples import example_path
from shared_data import pair_files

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
    # Measured 0.148 (L) and 0.087 (R); with the shared 21-pair file (no armpits) the left arm
    # carries 0.240 of its weight on the chest and flank, which walks as a "wing".
    assert arm_weight_on_torso(demo, side) < 0.2


def test_demo_arm_joints_land_inside_the_target(demo):
    names = demo.source.joint_names
    for side in "LR":
        for part in ("Shoulder", "UpperArm", "LowerArm"):
            j = names.index(f"{part}.{side}")
            assert demo.joint_inside[j], f"{part}.{side} outside the target"


def test_demo_features_extend_the_shared_file_by_the_armpits(demo):
    s, t, f = pair_files("Quaternius_KnightCharacter__SMPL_human_man.json")
    shared = cvp_rs.load_features(f, demo.source, demo.target)
    bundled = demo.pairs
    assert list(bundled.names[: len(shared.names)]) == list(shared.names)
    assert list(bundled.names[len(shared.names) :]) == ["l_armpit", "r_armpit"]
    # The shared pairs are the same points (snapped to the same vertices).
    np.testing.assert_array_equal(bundled.source_vertex[: len(shared.names)], shared.source_vertex)
    np.testing.assert_array_equal(bundled.target_vertex[: len(shared.names)], shared.target_vertex)


def test_shared_features_without_armpits_bleed_the_left_arm():
    """The reason the demo carries armpit pairs, kept as a measured fact (not a goal)."""
    s, t, f = pair_files("Quaternius_KnightCharacter__SMPL_human_man.json")
    tr = cvp_rs.transfer(s, t, f)
    assert arm_weight_on_torso(tr, "L") > 0.2
    # The transfer points at the loose spot itself.
    loose = {frozenset(m["features"]) for m in tr.report["patch_area_mismatch"]}
    assert frozenset({"l_elbow", "belly", "l_shoulder"}) in loose
