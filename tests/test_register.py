"""Landmark-constrained non-rigid registration (cvp_core::register) on real models."""

from __future__ import annotations

import os
import subprocess
import sys

import cvp_rs
import numpy as np
import pytest
from cvp_rs import _core
from data_paths import ROOT, SOURCES, pair_files
from test_cross import remeshed_copy

KNIGHT8 = ["head_top", "l_hand", "r_hand", "l_elbow", "r_elbow", "l_knee", "r_knee", "belly"]
FOX6 = ["nose", "tail_tip", "l_front_paw", "r_front_paw", "l_hind_paw", "r_hind_paw"]
DIRECTIONS = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1], [1, 1, 1], [-1, 1, -1]], float
)


def extreme_vertices(v: np.ndarray) -> np.ndarray:
    """8 main vertices spread over the surface: the extremes along ± each axis and two diagonals."""
    return np.unique(np.argmax(v @ DIRECTIONS.T, axis=0))


def self_pairs(src: cvp_rs.Mesh, tgt: cvp_rs.Mesh, raw: np.ndarray) -> cvp_rs.FeaturePairs:
    """Pairs of equal raw vertices of a mesh and a copy of it."""
    z = np.zeros(len(raw))
    names = [f"p{i}" for i in range(len(raw))]
    s_main = src.surface().main_vertex_of_raw[raw]
    t_main = tgt.surface().main_vertex_of_raw[raw]
    return cvp_rs.FeaturePairs("self", names, raw, raw, s_main, t_main, z, z)


def cesium() -> tuple[cvp_rs.Mesh, np.ndarray, np.ndarray]:
    surf = cvp_rs.load_rig(SOURCES / "CesiumMan.glb").surface()
    v, f = surf.main_positions, surf.main_faces
    return cvp_rs.Mesh("cesium.obj", v, f, np.zeros(len(v), int), ["o"]), v, f


@pytest.mark.needs_data
def test_an_affine_copy_is_registered_exactly():
    src, v, f = cesium()
    rng = np.random.default_rng(7)
    a = np.eye(3) + 0.4 * rng.normal(size=(3, 3))
    assert np.linalg.det(a) > 0
    tgt = cvp_rs.Mesh("affine.obj", v @ a.T + rng.normal(size=3), f, np.zeros(len(v), int), ["a"])
    raw = extreme_vertices(v)
    r = cvp_rs.register(src, tgt, self_pairs(src, tgt, raw))
    diag = tgt.surface().bbox_diagonal
    err = np.linalg.norm(r.positions - tgt.positions, axis=1) / diag
    # Measured: max 2.6e-13 (the thin-plate spline reproduces an affine map; ICP then stays put).
    assert err.max() <= 1e-6
    assert r.stats["affine_prealignment"]


@pytest.mark.needs_data
def test_a_remeshed_copy_is_registered_closely_and_landmarks_land():
    src, v, f = cesium()
    raw = extreme_vertices(v)
    nv, nf = remeshed_copy(v, f, raw, np.random.default_rng(1))
    # ... and moved by an affine map, so that the warp has work to do.
    a = np.array([[1.3, 0.2, 0.0], [-0.1, 0.9, 0.3], [0.2, 0.0, 1.1]])
    nv = nv @ a.T + [0.5, -1.0, 2.0]
    truth = v @ a.T + [0.5, -1.0, 2.0]
    tgt = cvp_rs.Mesh("remeshed.obj", nv, nf, np.zeros(len(nv), int), ["r"])
    r = cvp_rs.register(src, tgt, self_pairs(src, tgt, raw))
    diag = tgt.surface().bbox_diagonal
    err = np.linalg.norm(r.positions - truth, axis=1) / diag
    # Measured: mean 0.009 %, max 0.09 % (the copy is the same surface, so this checks that the
    # ICP does not drift, with closest points among new vertices).
    print(f"remeshed copy: mean {err.mean():.5f} max {err.max():.5f} stats {r.stats}")
    # The bound: 0.3 % mean from the true positions.
    assert err.mean() <= 0.003
    assert r.stats["landmark_residual_max"] <= 1e-3
    np.testing.assert_allclose(r.target_points[raw], nv[raw], atol=1e-12 * diag)


DETERMINISM = """
import hashlib, sys, cvp_rs
sys.path.insert(0, sys.argv[1])
from test_register import KNIGHT8
from data_paths import pair_files
s, t, f = pair_files("Quaternius_KnightCharacter__SMPL_human_man.json")
r = cvp_rs.register(s, t, f, names=KNIGHT8)
h = hashlib.sha256()
for a in (r.positions, r.target_face, r.bary):
    h.update(a.tobytes())
print(h.hexdigest())
"""


@pytest.mark.needs_data
def test_deterministic_across_thread_counts():
    out = []
    for threads in ("1", "2"):
        env = dict(os.environ, RAYON_NUM_THREADS=threads)
        res = subprocess.run(
            [sys.executable, "-c", DETERMINISM, str(ROOT / "tests")],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
        out.append(res.stdout.strip())
    assert out[0] == out[1] and len(out[0]) == 64


@pytest.mark.needs_data
@pytest.mark.parametrize(
    ("name", "names", "bound"),
    [
        # Measured: held-out pairs 8.2 % (Knight -> SMPL), 6.2 % (Fox -> Husky) mean.
        ("Quaternius_KnightCharacter__SMPL_human_man.json", KNIGHT8, 0.10),
        ("Fox__Quaternius_Husky_static.json", FOX6, 0.08),
    ],
)
def test_real_pairs_from_few_features(name, names, bound):
    """The other pairs of the file, held out, land near their partners: the gross
    correspondence is right (proportions differ, so not exactly)."""
    s, t, f = pair_files(name)
    src, tgt = cvp_rs.load_rig(s), cvp_rs.load_mesh(t)
    fp = cvp_rs.load_features(f, src, tgt)
    r = cvp_rs.register(src, tgt, fp, names=names)
    ts = tgt.surface()
    held = [i for i, n in enumerate(fp.names) if n not in names]
    d = r.main_positions[fp.source_main[held]] - ts.main_positions[fp.target_main[held]]
    err = np.linalg.norm(d, axis=1) / ts.bbox_diagonal
    print(f"{name}: held-out mean {err.mean():.4f} max {err.max():.4f}; {r.stats}")
    assert err.mean() <= bound
    assert r.stats["landmark_residual_max"] <= 1e-3
    assert r.stats["mean_distance"] <= 0.01


@pytest.mark.needs_data
def test_bad_inputs_are_named_errors():
    s, t, f = pair_files("Fox__Quaternius_Husky_static.json")
    src, tgt = cvp_rs.load_rig(s), cvp_rs.load_mesh(t)
    fp = cvp_rs.load_features(f, src, tgt)
    with pytest.raises(cvp_rs.ArgumentError, match="at least 4"):
        cvp_rs.register(src, tgt, fp, names=FOX6[:3])
    with pytest.raises(cvp_rs.ArgumentError, match="not pairs of"):
        cvp_rs.register(src, tgt, fp, names=["nose", "elbow"])
    with pytest.raises(cvp_rs.ArgumentError, match="stiffness"):
        cvp_rs.register(src, tgt, fp, stiffness=[])
    with pytest.raises(cvp_rs.ArgumentError, match="min_normal_cos"):
        cvp_rs.register(src, tgt, fp, min_normal_cos=3.0)
    sp, tp = src.surface().prepared, tgt.surface().prepared
    sf, tf = fp.source_main.astype(np.int64), fp.target_main.astype(np.int64)
    with pytest.raises(cvp_rs.ArgumentError, match="14 source and 13 target"):
        _core.register(sp, tp, sf, tf[:13])
    bad = sf.copy()
    bad[2] = 10**6
    with pytest.raises(cvp_rs.ArgumentError, match=r"source_features\[2\]: vertex 1000000 is out of range"):
        _core.register(sp, tp, bad, tf)
    bad[2] = -1
    with pytest.raises(cvp_rs.ArgumentError, match="out of range"):
        _core.register(sp, tp, bad, tf)


def dominant_joint(rig: cvp_rs.Rig) -> np.ndarray:
    """Per main vertex, the name of its largest-weight joint."""
    j = rig.joints[np.arange(len(rig.joints)), rig.weights.argmax(1)]
    return np.array(rig.joint_names)[j][rig.surface().raw_of_main_vertex]


# Husky and ShibaInu (one artist, one skeleton template; z up, -y forward): each landmark is the
# vertex most extreme along a direction among those a joint (or joint prefix) dominates.
DOG_LANDMARKS = {
    "nose": ("Head", (0, -1, 0)),
    "head_top": ("Head", (0, 0, 1)),
    "tail_tip": ("Tail", (0, 1, 0.2)),
    "l_front_paw": ("FrontLowerLeg.L", (0, -0.3, -1)),
    "r_front_paw": ("FrontLowerLeg.R", (0, -0.3, -1)),
    "l_hind_paw": ("BackLowerLeg.L", (0, 0.3, -1)),
    "r_hind_paw": ("BackLowerLeg.R", (0, 0.3, -1)),
    "l_ear": ("Ear4.L", (0, 0, 1)),
}


def dog_landmarks(rig: cvp_rs.Rig) -> np.ndarray:
    dom, p = dominant_joint(rig), rig.surface().main_positions
    out = []
    for joint, d in DOG_LANDMARKS.values():
        k = np.flatnonzero(np.char.startswith(dom.astype(str), joint))
        out.append(k[np.argmax(p[k] @ np.array(d, float))])
    return np.array(out)


@pytest.mark.needs_data
def test_husky_onto_shiba_inu_dominant_joints_agree_with_the_artist():
    """The ShibaInu's own rig is the answer key: the share of its vertices whose dominant joint,
    taken from the nearest registered Husky vertex, has the ShibaInu artist's joint name.
    Measured 77.5 % (the warp alone: 74.0 %; the issue's goal, 90 %, is not reached: a third
    of the misses are tail joints, which the two rigs split differently (Tail1-6 against
    Tail1-3), and many others are neighbouring spine/leg segments)."""
    husky = cvp_rs.load_rig(SOURCES / "Quaternius_Husky.glb")
    shiba = cvp_rs.load_rig(SOURCES / "Quaternius_ShibaInu.glb")
    la, lb = dog_landmarks(husky), dog_landmarks(shiba)
    z = np.zeros(len(la))
    fp = cvp_rs.FeaturePairs(
        "dogs",
        list(DOG_LANDMARKS),
        husky.surface().raw_of_main_vertex[la],
        shiba.surface().raw_of_main_vertex[lb],
        la,
        lb,
        z,
        z,
    )

    def agreement(r: cvp_rs.Registration) -> float:
        tp = shiba.surface().main_positions
        near = ((tp[:, None, :] - r.main_positions[None, :, :]) ** 2).sum(-1).argmin(1)
        return float((dominant_joint(husky)[near] == dominant_joint(shiba)).mean())

    full = agreement(cvp_rs.register(husky, shiba, fp))
    warp_only = agreement(cvp_rs.register(husky, shiba, fp, stiffness=[100.0], steps_per_stage=1))
    print(f"Husky -> ShibaInu dominant joint agreement: {full:.4f} (warp only {warp_only:.4f})")
    assert full >= 0.75
    assert full > warp_only
