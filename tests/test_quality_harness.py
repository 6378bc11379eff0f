"""The ground-truth quality benchmark's premises (benches/quality.py): warps are injective, the
remesh is a real remesh of the same surface, closest points are exact, the ground-truth rig
machinery reproduces a rig it is given, and one real case runs with measured error bounds."""

from __future__ import annotations

import sys
from pathlib import Path

import cvp_rs
import numpy as np
import pytest
from data_paths import SOURCES

# Every test here reads the real models (data_checks.py fails them with one message without).
pytestmark = pytest.mark.needs_data

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benches"))
quality = pytest.importorskip("quality")


@pytest.fixture(scope="module")
def fox():
    rig = cvp_rs.load_rig(SOURCES / "Fox.glb")
    surf = rig.surface()
    return rig, surf, rig.to_world(surf.main_positions)


@pytest.mark.parametrize("source", quality.SINGLE_PART_SOURCES)
@pytest.mark.parametrize("name", [n for n in quality.WARPS if n != "identity"])
def test_warps_are_orientation_preserving_everywhere_near_the_character(source, name):
    rig = cvp_rs.load_rig(SOURCES / source)
    v = rig.to_world(rig.surface().main_positions)
    fr = quality.Frame(v)
    builder, levels = quality.WARPS[name]
    rng = np.random.default_rng(3)
    lo, hi = fr.lo - 0.1 * fr.h, fr.hi + 0.1 * fr.h
    probe = np.vstack([v, rng.uniform(lo, hi, size=(4000, 3))])
    for label, s in levels.items():
        phi = builder(fr, s)
        det = quality.jacobian_min_det(phi, probe, 1e-4 * fr.h)
        assert det > 0.05, f"{name} {label}: Jacobian determinant {det}"
        moved = np.linalg.norm(phi(v) - v, axis=1).max() / fr.h
        assert moved > 0.01, f"{name} {label} barely moves the character ({moved:.3%})"


def test_remesh_is_a_different_mesh_of_the_same_surface(fox):
    rig, surf, v = fox
    rv, rf = quality.remesh(v, surf.main_faces)
    s = cvp_rs.Surface.from_arrays("remesh", rv, rf)
    assert s.main.closed and s.main.manifold and s.main.genus == 0
    assert len(rv) != len(v) and len(rf) != len(surf.main_faces)
    diag = np.linalg.norm(v.max(0) - v.min(0))
    _, _, d = quality.closest_points(rv, rig.to_world(rig.positions), rig.faces)
    assert d.max() < 0.01 * diag  # the remesh stays on the surface
    # Different connectivity: most remeshed vertices are not at any source vertex.
    nearest = np.sqrt(((rv[:, None] - v[None]) ** 2).sum(2).min(1))
    assert (nearest > 1e-4 * diag).mean() > 0.5


def test_closest_points_are_exact(fox):
    rig, _, _ = fox
    v, f = rig.to_world(rig.positions), rig.faces
    rng = np.random.default_rng(5)
    pts = v[rng.integers(0, len(v), 200)] + rng.normal(size=(200, 3)) * 2.0
    face, bary, dist = quality.closest_points(pts, v, f)
    q = np.einsum("nk,nkd->nd", bary, v[f[face]])
    assert np.allclose(np.linalg.norm(q - pts, axis=1), dist, atol=1e-9)
    assert (bary >= -1e-12).all() and np.allclose(bary.sum(1), 1)
    # Against every face: no face is closer than the one found.
    tri = v[f]
    for i in range(0, 200, 25):
        _, d2 = quality._closest_on_triangles(
            np.repeat(pts[i : i + 1], len(f), 0), tri[:, 0], tri[:, 1], tri[:, 2]
        )
        assert np.sqrt(d2.min()) >= dist[i] - 1e-9


def test_ground_truth_variant_of_a_rig_poses_like_the_rig(tmp_path):
    rig = cvp_rs.load_rig(SOURCES / "Fox.glb")
    case_dir = tmp_path
    from data_paths import TARGETS

    tgt = cvp_rs.load_mesh(TARGETS / "Quaternius_Husky_static.obj")
    from data_paths import FEATURES

    pairs = cvp_rs.load_features(FEATURES / "Fox__Quaternius_Husky_static.json", rig, tgt)
    tr = cvp_rs.transfer(rig, tgt, pairs)
    dense = quality._dense(tr.weight_joints, tr.weights, rig.joint_count)
    same = quality._variant(tr, tr.joints, dense)
    tr.save(case_dir / "a.glb")
    same.save(case_dir / "b.glb")
    n = len(tgt.positions)
    a = quality._posed_frames(cvp_rs.load_rig(case_dir / "a.glb"), n)
    b = quality._posed_frames(cvp_rs.load_rig(case_dir / "b.glb"), n)
    diag = np.linalg.norm(np.ptp(tgt.positions, axis=0))
    assert len(a) == quality.FRAMES_PER_CLIP * len(rig.clips)
    assert max(np.abs(x - y).max() for x, y in zip(a, b)) <= 1e-6 * diag


def test_one_real_case_runs_with_measured_bounds(tmp_path):
    r = quality.run_case(quality.Case("Fox.glb", "bend", "strong", 7), tmp_path)
    assert r["min_jacobian"] > 0
    for k in quality.COLUMNS:
        assert np.isfinite(r[f"cvp_{k}"]) and np.isfinite(r[f"base_{k}"])
    # Measured on 2026-12-13: joints 0.75 % median / 2.4 % max, weight L1 0.13, posed RMS 0.7 %;
    # the bounds leave room for small changes of the method, not for a broken map.
    assert r["cvp_joint_median"] < 0.02
    assert r["cvp_joint_max"] < 0.06
    assert r["cvp_weight_l1"] < 0.3
    assert r["cvp_posed_rms"] < 0.02
    # A strong bend is where the affine baseline breaks down: cvp-rs places joints better.
    assert r["cvp_joint_median"] < r["base_joint_median"]
