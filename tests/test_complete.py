"""Feature completion (``cvp_rs.complete_features``, ``cvp-rs features complete``): given pairs
never move, no vertex is used twice, added pairs carry reasons and round-trip through the file
format, results are deterministic across thread counts, bad input gets a named error."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cvp_rs
import numpy as np
import pytest
from data_paths import PAIRS, pair_files

pytestmark = pytest.mark.needs_data

SPARSE_BIPED = ["head_top", "l_hand", "r_hand", "l_elbow", "r_elbow", "l_knee", "r_knee", "crotch"]


def _subset(path, names) -> dict:
    data = json.loads(Path(path).read_text())
    by = {p["name"]: p for p in data["pairs"]}
    return {"format": data["format"], "pairs": [by[n] for n in names if n in by]}


def _cli(*args: object, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """`python -m cvp_rs ARGS...`, output captured."""
    return subprocess.run(
        [sys.executable, "-m", "cvp_rs", *map(str, args)], env=env, capture_output=True, text=True
    )


@pytest.fixture(scope="module")
def completed():
    out = {}
    for name in PAIRS:
        s, t, f = pair_files(name)
        src, tgt = cvp_rs.load_rig(s), cvp_rs.load_mesh(t)
        given = cvp_rs.load_features(f, src, tgt)
        out[name] = (src, tgt, given, cvp_rs.complete_features(src, tgt, given))
    return out


@pytest.mark.parametrize("name", PAIRS)
def test_given_pairs_are_kept_exactly_and_added_ones_are_new_vertices(completed, name):
    src, tgt, given, fp = completed[name]
    u = len(given)
    assert fp.names[:u] == given.names
    for a in ("source_vertex", "target_vertex", "source_main", "target_main"):
        np.testing.assert_array_equal(getattr(fp, a)[:u], getattr(given, a))
    assert fp.added[:u] == ("",) * u
    assert len(fp) > u, "nothing added"
    assert all(fp.added[u:]), "an added pair without a reason"
    for side in ("source_main", "target_main"):
        v = getattr(fp, side)
        assert len(np.unique(v)) == len(v), f"{side}: a vertex used twice"
    assert len(set(fp.names)) == len(fp.names)
    # Added pairs keep their spacing (5 % of each diagonal) from every other pair.
    for obj, raw in ((src, fp.source_vertex), (tgt, fp.target_vertex)):
        p = obj.positions[raw]
        d = np.linalg.norm(p[u:, None] - p[None], axis=2)
        d[np.arange(len(p) - u), np.arange(u, len(p))] = np.inf
        assert d.min() >= 0.05 * obj.surface().bbox_diagonal * (1 - 1e-9)
    assert fp.registered is not None and fp.registered.shape == (len(src.surface().main_positions), 3)


def test_bends_of_a_biped_come_in_front_back_pairs_at_the_knees(completed):
    src, tgt, given, fp = completed["CesiumMan__SMPL_human_man.json"]
    reasons = [r for r in fp.added if r]
    assert any("bend at leg_joint_L_2" in r for r in reasons + [s["reason"] for s in fp.skipped])
    # Knees on CesiumMan: the added back-of-knee points sit at the knee joint's height (± 5 %).
    up = np.array([0.0, 0.0, 1.0])  # CesiumMan's skin space is Z-up
    knee = src.bind_positions[src.joint_names.index("leg_joint_L_2")]
    height = np.ptp(src.positions @ up)
    for n, r in zip(fp.names, fp.added):
        if r.startswith("back of the bend at leg_joint_L_2"):
            p = src.positions[fp.source_vertex[fp.names.index(n)]]
            assert abs((p - knee) @ up) < 0.05 * height


def test_completed_file_round_trips_and_keeps_reasons(completed, tmp_path):
    src, tgt, given, fp = completed["Fox__Quaternius_Husky_static.json"]
    path = cvp_rs.save_features(fp, src, tgt, tmp_path / "full.json")
    back = cvp_rs.load_features(path, src, tgt)
    assert back.names == fp.names
    np.testing.assert_array_equal(back.source_main, fp.source_main)
    np.testing.assert_array_equal(back.target_main, fp.target_main)
    assert back.added == fp.added
    data = json.loads(path.read_text())
    assert all(("added" in p) == bool(r) for p, r in zip(data["pairs"], fp.added))


def test_sparse_pairs_are_completed_and_transfer_reports_them():
    s, t, f = pair_files("CesiumMan__SMPL_human_man.json")
    src, tgt = cvp_rs.load_rig(s), cvp_rs.load_mesh(t)
    sparse = cvp_rs.parse_features(_subset(f, SPARSE_BIPED), src, tgt, path="sparse")
    tr = cvp_rs.transfer(src, tgt, sparse)
    rep = tr.report
    assert rep["feature_pairs_given"] == 8 and rep["feature_pairs"] > 8
    assert [e["name"] for e in rep["features"][:8]] == SPARSE_BIPED
    assert all(e["added"] for e in rep["features"][8:])
    exact = cvp_rs.transfer(src, tgt, sparse, complete=False)
    assert exact.report["feature_pairs"] == 8 and exact.report["times"]["complete"] == 0.0


def test_completion_is_thread_count_independent(tmp_path):
    s, t, f = pair_files("Quaternius_Husky__koala_low_resolution.json")
    outs = []
    for threads in ("1", "2"):
        out = tmp_path / f"full{threads}.json"
        env = dict(os.environ, RAYON_NUM_THREADS=threads)
        r = _cli("features", "complete", s, t, "--features", f, "-o", out, "--quiet", env=env)
        assert r.returncode == 0, r.stderr
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]


def test_cli_complete_writes_the_file_and_the_preview(tmp_path):
    s, t, f = pair_files("CesiumMan__SMPL_human_man.json")
    out, png = tmp_path / "full.json", tmp_path / "full.png"
    r = _cli("features", "complete", s, t, "--features", f, "-o", out, "--preview", png)
    assert r.returncode == 0, r.stderr
    assert "pairs added to the 22 given" in r.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(json.loads(out.read_text())["pairs"]) > 22


def test_bad_input_gets_named_errors(tmp_path):
    s, t, f = pair_files("CesiumMan__SMPL_human_man.json")
    src, tgt = cvp_rs.load_rig(s), cvp_rs.load_mesh(t)
    with pytest.raises(cvp_rs.FeatureError, match="three.json: pairs: 3 pairs; at least 4 are needed"):
        cvp_rs.parse_features(_subset(f, ["head_top", "l_hand", "r_hand"]), src, tgt, path="three.json")
    # A static mesh has no skeleton to read the pairs from.
    with pytest.raises(cvp_rs.ArgumentError, match="has none"):
        cvp_rs.complete_features(tgt, src, f)
    # CLI: exit 2, one line, nothing written.
    out = tmp_path / "full.json"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(_subset(f, ["head_top", "l_hand", "r_hand"])))
    r = _cli("features", "complete", s, t, "--features", bad, "-o", out)
    assert r.returncode == 2 and "at least 4 are needed" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()


def test_mirrored_pairs_are_not_completed_and_say_so():
    """Completing a mirror image would spread the mirror over every added pair: the transfer
    warns and uses the given pairs as they are."""
    s, t, f = pair_files("Quaternius_KnightCharacter__SMPL_human_man.json")  # front/back swapped
    logs: list[str] = []
    tr = cvp_rs.transfer(s, t, f, progress=logs.append)
    assert tr.report["warnings"] and "mirror image" in tr.report["warnings"][0]
    assert tr.report["feature_pairs"] == tr.report["feature_pairs_given"] == 21
    assert any("not completing" in m for m in logs)


def test_cli_no_complete_uses_the_given_pairs_exactly(tmp_path):
    s, t, f = pair_files("Fox__Quaternius_Husky_static.json")
    reports = {}
    for flag in ([], ["--no-complete"]):
        out, rep = tmp_path / f"o{len(flag)}.glb", tmp_path / f"r{len(flag)}.json"
        r = _cli("transfer", s, t, "--features", f, "-o", out, "--report", rep, *flag)
        assert r.returncode == 0, r.stderr
        reports[bool(flag)] = json.loads(rep.read_text())
    assert reports[True]["feature_pairs"] == reports[True]["feature_pairs_given"] == 14
    assert reports[False]["feature_pairs"] > 14 and reports[False]["feature_pairs_given"] == 14
    assert reports[True]["times"]["complete"] == 0.0 < reports[False]["times"]["complete"]


def test_a_guide_of_the_wrong_size_is_refused():
    s, t, f = pair_files("Fox__Quaternius_Husky_static.json")
    src, tgt = cvp_rs.load_rig(s), cvp_rs.load_mesh(t)
    with pytest.raises(cvp_rs.ArgumentError, match="guide: 3 points for"):
        cvp_rs.cross_parameterize(src, tgt, f, guide=np.zeros((3, 3)))


def test_base_triangles_turned_inside_out_are_reported():
    """The consistency check of the base domains: patches facing opposite ways flag the
    mirrored Knight file (measured 8 of its 26 flat patches), not the sound pairs (0 of 22-64)."""
    s, t, f = pair_files("Quaternius_KnightCharacter__SMPL_human_man.json")
    mirrored = cvp_rs.transfer(s, t, f).report["patch_normal_mismatch"]
    assert len(mirrored) >= 5 and all(m["angle"] > 90 for m in mirrored)
    s, t, f = pair_files("Quaternius_Husky__koala_low_resolution.json")
    for complete in (False, True):
        assert cvp_rs.transfer(s, t, f, complete=complete).report["patch_normal_mismatch"] == []
    tr = cvp_rs.transfer(s, t, f)
    with pytest.raises(cvp_rs.ArgumentError, match="must be proper"):
        tr.cross_map.patch_normal_mismatch(-np.eye(3))
