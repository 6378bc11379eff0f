"""Large characters through decimated proxies (issue 19, size): the decimation's invariants on
real meshes, the lifted maps, and transfers through proxies against the same transfer at full
resolution.

The shared models are small (≤ 7k vertices), so the proxies are forced here with a low
``proxy_above``; benches/scaling.py runs the real sizes (refined to 200k vertices).
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import cvp_rs
import numpy as np
import pytest
from cvp_rs import _core, cli
from cvp_rs.errors import ArgumentError, MeshError
from cvp_rs.proxy import PROXY_ABOVE, PROXY_VERTICES, proxied, proxy_of
from data_paths import FEATURES, SOURCES, TARGETS

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benches"))

pytestmark = pytest.mark.needs_data
SMPL = TARGETS / "SMPL_human_man.obj"
CESIUM = SOURCES / "CesiumMan.glb"
CESIUM_PAIRS = FEATURES / "CesiumMan__SMPL_human_man.json"
#: Both sides proxied: CesiumMan's 2338 main vertices and SMPL's 6890 to 1500 each.
FORCED = {"proxy_above": 2000, "proxy_vertices": 1500}


@pytest.fixture(scope="module")
def full_and_proxied():
    src, tgt = cvp_rs.load_rig(CESIUM), cvp_rs.load_mesh(SMPL)
    return (
        src,
        tgt,
        cvp_rs.transfer(src, tgt, CESIUM_PAIRS, proxy_above=None),
        cvp_rs.transfer(src, tgt, CESIUM_PAIRS, **FORCED),
    )


def test_cli_defaults_agree_with_the_module():
    assert (cli.PROXY_ABOVE, cli.PROXY_VERTICES) == (PROXY_ABOVE, PROXY_VERTICES)


def test_proxy_of_a_real_mesh_is_a_closed_genus_0_subset_keeping_features():
    m = cvp_rs.load_mesh(SMPL)
    keep = np.array([0, 3500, 6889])
    p = proxy_of(m, 2000, keep)
    info = proxied(p)
    assert info is not None and info.original is m
    assert len(p.positions) == 2000 and info.summary["vertices"] == 2000
    # Every proxy vertex is an original vertex, in ascending order, and the kept ones are there.
    assert np.all(np.diff(info.raw_of_proxy) > 0)
    np.testing.assert_array_equal(p.positions, m.positions[info.raw_of_proxy])
    assert set(keep) <= set(info.raw_of_proxy.tolist())
    s = p.surface()
    assert len(s.components) == 1
    c = s.main
    assert c.closed and c.manifold and c.consistently_oriented and c.genus == 0
    # Close to the original: every original vertex within 1 % of the diagonal of the proxy.
    assert info.summary["max_distance"] < 0.01, info.summary
    # Deterministic.
    q = proxy_of(m, 2000, keep)
    np.testing.assert_array_equal(q.faces, p.faces)


def test_proxy_of_a_rig_carries_its_vertices_data():
    rig = cvp_rs.load_rig(CESIUM)
    p = proxy_of(rig, 1200)
    info = proxied(p)
    assert isinstance(p, cvp_rs.Rig) and info is not None
    raw = info.raw_of_proxy
    np.testing.assert_array_equal(p.joints, rig.joints[raw])
    np.testing.assert_array_equal(p.weights, rig.weights[raw])
    np.testing.assert_array_equal(p.uv0, rig.uv0[raw])
    assert p.joint_names == rig.joint_names and len(p.clips) == len(rig.clips)


def test_decimate_bad_input_is_named():
    m = cvp_rs.load_mesh(SMPL)
    s = m.surface()
    pos = np.ascontiguousarray(s.main_positions, dtype=np.float64)
    faces = np.ascontiguousarray(s.main_faces, dtype=np.int64)
    bad = np.concatenate([faces, faces[:1], faces[:1]])
    with pytest.raises(MeshError, match=r"smpl: edge \d+-\d+: in more than two faces"):
        _core.decimate(pos, bad, 1000, np.zeros(0, np.int64), "smpl")
    with pytest.raises(ArgumentError, match="locked vertex"):
        _core.decimate(pos, faces, 1000, np.array([10**6]), "smpl")
    with pytest.raises(ArgumentError, match="proxy_vertices: must be at least 100"):
        cvp_rs.transfer(CESIUM, SMPL, CESIUM_PAIRS, proxy_above=2000, proxy_vertices=50)


def test_lifted_maps_cover_every_vertex_and_take_features_onto_features(full_and_proxied):
    src, tgt, _, tr = full_and_proxied
    assert set(tr.report["proxy"]) == {"source", "target"}
    assert tr.report["times"]["proxy"] > 0
    cm = tr.cross_map
    # The maps are the full meshes' (not the proxies').
    assert cm.source is src and cm.target is tgt
    for smap, frm in ((cm.target_to_source, tgt), (cm.source_to_target, src)):
        main = frm.surface().main_vertex_of_raw >= 0
        assert np.all(smap.face[main] >= 0) and np.all(smap.face[~main] < 0)
        b = smap.bary[main]
        assert np.all(b >= -1e-9) and np.allclose(b.sum(axis=1), 1.0)
    # Feature vertices are kept in the proxies, so the lifted maps take them exactly onto each other.
    pr = tr.pairs
    diag = src.surface().bbox_diagonal
    err = np.linalg.norm(
        cm.target_to_source.positions()[pr.target_vertex] - src.positions[pr.source_vertex], axis=1
    )
    assert err.max() <= 1e-9 * diag
    diag_t = tgt.surface().bbox_diagonal
    err = np.linalg.norm(
        cm.source_to_target.positions()[pr.source_vertex] - tgt.positions[pr.target_vertex], axis=1
    )
    assert err.max() <= 1e-9 * diag_t
    # Every raw face of the main surfaces lies in a patch.
    for patch, obj in ((cm.source_patch, src), (cm.target_patch, tgt)):
        on = obj.surface().main_face_of_raw >= 0
        assert np.all(patch[on] >= 0) and np.all(patch[on] < len(cm.base_triangles))


def _dense(tr: cvp_rs.Transfer) -> np.ndarray:
    n, k = tr.weights.shape
    out = np.zeros((n, tr.source.joint_count))
    np.add.at(out, (np.repeat(np.arange(n), k), tr.weight_joints.ravel()), tr.weights.ravel())
    return out


def test_transfer_through_proxies_is_close_to_full_resolution(full_and_proxied):
    """Measured (1500-vertex proxies of 2338 / 6890): joints 0.9 % of the diagonal apart (median,
    max 4.1 %), weights L1 0.17, the dominant joint the same at 89.5 % of the vertices."""
    _, tgt, full, tr = full_and_proxied
    assert full.report["proxy"] == {}
    diag = tgt.surface().bbox_diagonal
    d = np.linalg.norm(full.joints - tr.joints, axis=1) / diag
    assert np.median(d) < 0.02 and d.max() < 0.08, (np.median(d), d.max())
    a, b = _dense(full), _dense(tr)
    assert np.abs(a - b).sum(axis=1).mean() < 0.25
    assert (a.argmax(axis=1) == b.argmax(axis=1)).mean() > 0.85
    assert tr.report["joints_outside_target"] == []


def test_cli_proxy_flags_and_determinism(tmp_path):
    cmd = [
        sys.executable,
        "-m",
        "cvp_rs",
        "transfer",
        str(CESIUM),
        str(SMPL),
        "--features",
        str(CESIUM_PAIRS),
    ]
    forced = ["--proxy-above", "2000", "--proxy-vertices", "1500"]
    digests = []
    for threads in ("1", "2"):
        out = tmp_path / f"out_{threads}.glb"
        env = dict(os.environ, RAYON_NUM_THREADS=threads)
        r = subprocess.run([*cmd, *forced, "-o", str(out)], capture_output=True, text=True, env=env)
        assert r.returncode == 0, r.stderr
        assert "mapped through a proxy of 1500" in r.stderr
        digests.append(hashlib.sha256(out.read_bytes()).hexdigest())
    assert digests[0] == digests[1]
    r = subprocess.run(
        [*cmd, *forced, "--full-resolution", "-o", str(tmp_path / "full.glb")], capture_output=True, text=True
    )
    assert r.returncode == 0 and "through a proxy" not in r.stderr, r.stderr
    r = subprocess.run(
        [*cmd, "--proxy-above", "0", "-o", str(tmp_path / "x.glb")], capture_output=True, text=True
    )
    assert r.returncode == 2 and "--proxy-above: must be at least 1" in r.stderr
    assert not (tmp_path / "x.glb").exists()


def test_info_says_when_a_proxy_will_be_used(tmp_path):
    from scaling import refine_mesh, write_obj  # benches/scaling.py

    big = tmp_path / "smpl_big.obj"
    write_obj(big, *refine_mesh(cvp_rs.load_mesh(SMPL), PROXY_ABOVE + 1000))
    r = subprocess.run(
        [sys.executable, "-m", "cvp_rs", "info", str(big), str(SMPL)], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    big_part, small_part = r.stdout.split("SMPL_human_man.obj")
    assert f"a decimated proxy of {PROXY_VERTICES}" in big_part
    assert "proxy" not in small_part


def test_pairs_on_seam_copies_reach_the_proxy(full_and_proxied):
    """A pair given on any raw copy of a welded vertex (CesiumMan's UV seams split vertices; 3 of
    the shared file's source ends are on one) is kept in the proxy and maps onto its partner."""
    src, tgt, _, _ = full_and_proxied
    s = src.surface()
    base = cvp_rs.load_features(CESIUM_PAIRS, src, tgt)
    w = s.welded_of_raw
    # Each source end moved to the last raw copy of its welded vertex.
    ends = [int(np.flatnonzero(w == w[r]).max()) for r in base.source_vertex]
    moved = [e for e, r in zip(ends, base.source_vertex) if e != r]
    assert len(moved) >= 1 and all(s.raw_of_main_vertex[s.main_vertex_of_raw[e]] != e for e in moved)
    data = {
        "format": "cvp-features/1",
        "pairs": [
            {"name": n, "source": e, "target": int(b)}
            for n, e, b in zip(base.names, ends, base.target_vertex)
        ],
    }
    pairs = cvp_rs.parse_features(data, src, tgt, "seams.json")
    tr = cvp_rs.transfer(src, tgt, pairs, complete=False, **FORCED)
    img = tr.cross_map.source_to_target.positions()[tr.pairs.source_vertex]
    err = np.linalg.norm(img - tgt.positions[tr.pairs.target_vertex], axis=1)
    assert err.max() <= 1e-9 * tgt.surface().bbox_diagonal
    # ... and the report lists them on the copies they were given on.
    np.testing.assert_array_equal(tr.pairs.source_vertex, ends)


def test_complete_features_through_proxies_gives_full_mesh_pairs():
    src, tgt = cvp_rs.load_rig(CESIUM), cvp_rs.load_mesh(SMPL)
    given = cvp_rs.load_features(CESIUM_PAIRS, src, tgt)
    done = cvp_rs.complete_features(src, tgt, given, **FORCED)
    assert len(done) > len(given)
    # The given pairs come back as given; the added ones are vertices of the full meshes.
    np.testing.assert_array_equal(done.source_vertex[: len(given)], given.source_vertex)
    np.testing.assert_array_equal(done.target_vertex[: len(given)], given.target_vertex)
    ss, ts = src.surface(), tgt.surface()
    np.testing.assert_array_equal(ss.main_vertex_of_raw[done.source_vertex], done.source_main)
    np.testing.assert_array_equal(ts.main_vertex_of_raw[done.target_vertex], done.target_main)
    assert done.registered is not None and done.registered.shape == (len(ss.main_positions), 3)
    # The lifted registration lies on or near the target (within 3 % of its diagonal).
    reg = np.ascontiguousarray(done.registered)
    _, _, dist = _core.closest_points(reg, np.ascontiguousarray(tgt.positions, dtype=np.float64), tgt.faces)
    assert np.median(dist) < 0.03 * ts.bbox_diagonal
