"""The metric functions of benches/real_pairs.py and the placement rule of benches/place_features.py
on toys (fast), and the answer-key premise on the real models (needs_data)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benches"))
import place_features  # noqa: E402
import real_pairs  # noqa: E402

# A toy biped skeleton: 0 pelvis (root), 1 chest, 2/3 left/right hand (leaf arms), 4/5 left/right foot.
JOINTS = np.array([[0, 1.0, 0], [0, 1.6, 0], [0.8, 1.5, 0], [-0.8, 1.5, 0], [0.15, 0.0, 0], [-0.15, 0.0, 0]])
PARENTS = np.array([-1, 0, 1, 1, 0, 0])
DEFORMING = np.ones(6, dtype=bool)


def _toy_vertices() -> tuple[np.ndarray, np.ndarray]:
    """Points along each bone, and the artist's dominant joint: the bone they lie on."""
    pts, dom = [], []
    for j, p in enumerate(PARENTS):
        if p < 0:
            continue
        for t in np.linspace(0.2, 1.0, 5):
            pts.append(JOINTS[p] + t * (JOINTS[j] - JOINTS[p]))
            dom.append(j)
    return np.array(pts), np.array(dom)


def test_bleed_is_zero_for_the_artists_own_weights():
    pts, dom = _toy_vertices()
    diag = float(np.linalg.norm(np.ptp(pts, axis=0)))
    bleed = real_pairs.weight_bleed(pts, dom, JOINTS, PARENTS, DEFORMING, diag)
    assert not bleed.any()


def test_bleed_counts_weights_swapped_between_two_limbs():
    pts, dom = _toy_vertices()
    diag = float(np.linalg.norm(np.ptp(pts, axis=0)))
    swapped = dom.copy()
    swapped[dom == 2], swapped[dom == 3] = 3, 2  # left hand's skin on the right hand and back
    bleed = real_pairs.weight_bleed(pts, swapped, JOINTS, PARENTS, DEFORMING, diag)
    assert bleed.mean() > 0
    # Only the far part of each arm counts: near the chest both arms' bones are close.
    assert set(np.flatnonzero(bleed)) <= set(np.flatnonzero((dom == 2) | (dom == 3)))


def test_bleed_ignores_a_parent_child_mixup():
    pts, dom = _toy_vertices()
    diag = float(np.linalg.norm(np.ptp(pts, axis=0)))
    mixed = np.where(dom == 1, 0, dom)  # the chest's skin given to the pelvis, its parent
    assert not real_pairs.weight_bleed(pts, mixed, JOINTS, PARENTS, DEFORMING, diag).any()


def test_a_leaf_bone_reaches_past_its_joint():
    d = real_pairs.bone_distances(np.array([[1.6, 1.4, 0]]), JOINTS, PARENTS, DEFORMING)
    # 0.8 beyond the left hand along chest → hand: on the leaf's extension, so 0 to joint 2.
    assert d[0, 2] == pytest.approx(0.0, abs=1e-12)


def test_mirror_asymmetry_is_zero_for_a_symmetric_toy_and_measures_a_shift():
    names = ["pelvis", "chest", "hand.L", "hand.R", "foot_L", "foot_R"]
    plane = real_pairs.symmetry_plane(JOINTS[[2, 4]], JOINTS[[3, 5]])
    np.testing.assert_allclose(np.abs(plane[0]), [1, 0, 0], atol=1e-12)
    pairs = real_pairs.mirror_pairs(names, JOINTS, DEFORMING, plane)
    assert sorted(pairs) == [(2, 3), (4, 5)]
    np.testing.assert_allclose(real_pairs.mirror_asymmetry(JOINTS, pairs, plane, 2.0), 0, atol=1e-12)
    moved = JOINTS.copy()
    moved[2, 1] += 0.1
    asym = real_pairs.mirror_asymmetry(moved, pairs, plane, 2.0)
    np.testing.assert_allclose(asym, [0.05, 0.0], atol=1e-12)


def test_side_of_reads_the_test_sources_names():
    for name, side in [
        ("Thumb.R", -1),
        ("b_LeftLeg01_015", 1),
        ("b_RightUpperArm_06", -1),
        ("leg_joint_L_1", 1),
        ("Skeleton_arm_joint_R__2_", -1),
        ("Skeleton_arm_joint_L__4_", 1),
        ("Neck1", 0),
        ("FFB.L", 1),
    ]:
        assert real_pairs.side_of(name) == side, name


def test_merge_labels_folds_a_joint_without_a_region_into_its_ancestor():
    names = ["root", "tail1", "tail2", "tail3", "ik"]
    parents = np.array([-1, 0, 1, 2, -1])
    labels = real_pairs.merge_labels(parents, names, {"root", "tail1"})
    assert labels == ["root", "tail1", "tail1", "tail1", None]
    dense = np.array([[0.1, 0.2, 0.3, 0.4, 0.0]])
    np.testing.assert_allclose(real_pairs.merged_dense(dense, labels, ["root", "tail1"]), [[0.1, 0.9]])


def _toy_dog() -> tuple[np.ndarray, np.ndarray]:
    """Boxes: a body, four legs with flat soles at z = 0, a head in front (−y) higher up with a
    snout further forward, a tail behind; Z up, facing −y like the Quaternius dogs."""
    import trimesh

    def box(lo, hi):
        b = trimesh.creation.box(bounds=[lo, hi])
        v, f = b.vertices, b.faces
        for _ in range(3):  # vertices inside the faces too, as a real mesh has
            v, f = trimesh.remesh.subdivide(v, f)
        return v, f

    parts = [box([-1, -3, 2], [1, 3, 4])]  # body
    for x in (-0.9, 0.4):
        for y in (-2.8, 2.0):
            parts.append(box([x, y, 0], [x + 0.5, y + 0.8, 2.1]))
    # The head's flat top (1.1) is smaller than the four soles (1.6): the rule's up cue.
    parts += [box([-0.5, -4.0, 3.5], [0.5, -2.9, 5.5]), box([-0.3, -5.0, 4.0], [0.3, -3.9, 4.6])]
    parts.append(box([-0.2, 2.9, 3.4], [0.2, 4.5, 3.8]))  # tail
    vs, fs, off = [], [], 0
    for v, f in parts:
        vs.append(v)
        fs.append(f + off)
        off += len(v)
    return np.concatenate(vs), np.concatenate(fs)


def test_placement_rule_finds_the_frame_and_the_nose():
    v, f = _toy_dog()
    fr = place_features.quadruped_frame(v, f)
    np.testing.assert_allclose(fr["up"], [0, 0, 1])
    np.testing.assert_allclose(fr["forward"], [0, -1, 0])
    np.testing.assert_allclose(fr["left"], [1, 0, 0])
    pts = place_features.place_quadruped(v, f)
    assert v[pts["nose"], 1] == v[:, 1].min()  # the most forward vertex
    assert v[pts["tail_tip"], 1] == v[:, 1].max()
    assert v[pts["l_front_paw"], 0] > 0 > v[pts["r_front_paw"], 0]
    assert v[pts["l_front_paw"], 1] < 0 < v[pts["l_hind_paw"], 1]
    assert all(v[pts[k], 2] == 0 for k in ("l_front_paw", "r_front_paw", "l_hind_paw", "r_hind_paw"))


def test_placement_rule_turned_the_other_way():
    """The rule reads the frame from the geometry, so a dog turned upside down and backwards
    (half a turn about x: up → −z, forward → +y) gets the same landmarks."""
    v, f = _toy_dog()
    rot = np.diag([1.0, -1.0, -1.0])
    a = place_features.place_quadruped(v, f)
    b = place_features.place_quadruped(v @ rot.T, f)
    assert a == b


@pytest.mark.needs_data
def test_static_targets_are_the_answer_key_rigs_bind_surfaces():
    import cvp_rs
    from data_paths import SOURCES, TARGETS

    for rig_file, obj in (
        ("Quaternius_ShibaInu.glb", "Quaternius_ShibaInu_static.obj"),
        ("Quaternius_Husky.glb", "Quaternius_Husky_static.obj"),
    ):
        key, tgt = cvp_rs.load_rig(SOURCES / rig_file), cvp_rs.load_mesh(TARGETS / obj)
        raw = real_pairs._key_vertex_map(key, tgt)  # raises unless a 1:1 match within 1e-6
        assert len(np.unique(raw)) == len(tgt.positions)


@pytest.mark.needs_data
def test_anatomy_table_names_real_joints():
    import cvp_rs
    from data_paths import SOURCES

    for src, table in real_pairs.ANATOMY_JOINTS.items():
        names = cvp_rs.load_rig(SOURCES / f"{src}.glb").joint_names
        for pair in table.values():
            assert set(pair) <= set(names), (src, pair)
