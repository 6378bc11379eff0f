"""Consistent surface parameterization on the real test-data pairs: invariants, exactness, bounds."""

from __future__ import annotations

import dataclasses
import os
import pickle
import subprocess
import sys

import cvp_rs
import numpy as np
import pytest
from data_paths import PAIRS, ROOT, SOURCES, TARGETS, pair_files


@pytest.fixture(scope="module", params=PAIRS)
def pair(request):
    s, t, f = pair_files(request.param)
    src, tgt = cvp_rs.load_rig(s), cvp_rs.load_mesh(t)
    return request.param, src, tgt, cvp_rs.cross_parameterize(src, tgt, f)


@pytest.mark.needs_data
def test_networks_are_identical_triangulations_of_the_sphere(pair):
    _, src, tgt, cm = pair
    u = len(cm.pairs)
    assert cm.base_triangles.shape == (2 * u - 4, 3)
    assert cm.path_ends.shape == (3 * u - 6, 2)
    assert len(cm.source_paths) == len(cm.target_paths) == 3 * u - 6
    # Closed, consistently oriented: every directed base edge once, and its reverse once.
    directed = [(int(t[k]), int(t[(k + 1) % 3])) for t in cm.base_triangles for k in range(3)]
    assert len(directed) == len(set(directed))
    assert all((b, a) in set(directed) for a, b in directed)
    assert sorted(set(cm.base_triangles.ravel().tolist())) == list(range(u))
    assert u - (3 * u - 6) + (2 * u - 4) == 2
    # Each path joins two different features and runs between their positions on both meshes.
    for k, (a, b) in enumerate(cm.path_ends):
        assert a != b
        for obj, paths, verts in (
            (src, cm.source_paths, cm.pairs.source_vertex),
            (tgt, cm.target_paths, cm.pairs.target_vertex),
        ):
            np.testing.assert_array_equal(paths[k][0], obj.positions[verts[a]])
            np.testing.assert_array_equal(paths[k][-1], obj.positions[verts[b]])


@pytest.mark.needs_data
def test_network_statistics_add_up(pair):
    """Every path is either a judged candidate that won or a fallback trace after local splits."""
    st = pair[3].stats
    assert st["tree_paths"] + st["split_paths"] == st["paths_traced"] == 3 * len(pair[3].pairs) - 6
    won = st["candidates_evaluated"] - st["rejected_detour"]
    fallbacks = st["paths_traced"] - won
    # A fallback follows a window with no valid candidate, so it splits at least one mesh locally.
    assert 0 <= fallbacks <= sum(st["local_splits"])
    assert st["rejected_no_consistent_path"] >= 0 and st["rejected_detour"] >= 0


@pytest.mark.needs_data
def test_every_main_face_in_exactly_one_patch_and_no_flips(pair):
    _, src, tgt, cm = pair
    st = cm.stats
    assert st["flipped_triangles"] == [0, 0]
    assert st["degenerate_triangles"] == [0, 0]
    for obj, patch in ((src, cm.source_patch), (tgt, cm.target_patch)):
        s = obj.surface()
        on_main = s.main_face_of_raw >= 0
        assert (patch[on_main] >= 0).all() and (patch[~on_main] == -1).all()
        # A face cut by paths reports the patch holding most of its area, so a patch smaller than
        # the file's faces (the 290-vertex Fox) may own no whole face; all ids are valid patches.
        seen = set(patch[on_main].tolist())
        assert seen <= set(range(len(cm.base_triangles))) and len(seen) >= 0.8 * len(cm.base_triangles)


@pytest.mark.needs_data
def test_path_length_shaped_base_triangles_keep_maps_bijective():
    s, t, f = pair_files("Quaternius_Husky__koala_low_resolution.json")
    cm = cvp_rs.cross_parameterize(s, t, f, base_shape="path_lengths", migration_smoothing_sweeps=10)
    assert cm.stats["flipped_triangles"] == [0, 0]
    assert all(x["flipped_after"] == 0 or x["reverted"] for x in cm.stats["migration_smoothing"])


@pytest.mark.needs_data
def test_features_map_exactly_onto_their_partners(pair):
    _, src, tgt, cm = pair
    p = cm.pairs
    np.testing.assert_array_equal(
        cm.target_to_source.positions()[p.target_vertex], src.positions[p.source_vertex]
    )
    np.testing.assert_array_equal(
        cm.source_to_target.positions()[p.source_vertex], tgt.positions[p.target_vertex]
    )


@pytest.mark.needs_data
def test_images_lie_on_the_other_surface(pair):
    """Every main-surface vertex has an image on a main face of the other mesh, barycentrics valid."""
    _, src, tgt, cm = pair
    for smap, frm, to in ((cm.target_to_source, tgt, src), (cm.source_to_target, src, tgt)):
        on = frm.surface().main_vertex_of_raw >= 0
        assert (smap.face[on] >= 0).all() and (smap.face[~on] == -1).all()
        assert (to.surface().main_face_of_raw[smap.face[on]] >= 0).all()
        b = smap.bary[on]
        assert (b >= 0).all() and np.abs(b.sum(axis=1) - 1).max() < 1e-12


# Measured round-trip means (the output is deterministic) with about 15-25 % margin: CesiumMan →
# SMPL 0.86 %, Fox → Husky 1.33 %, Husky → koala 0.66 %, Knight → SMPL 3.08 %.
ROUND_TRIP_MEAN_BOUND = {
    "CesiumMan__SMPL_human_man.json": 0.011,
    "Fox__Quaternius_Husky_static.json": 0.016,
    "Quaternius_Husky__koala_low_resolution.json": 0.008,
    "Quaternius_KnightCharacter__SMPL_human_man.json": 0.035,
}


def round_trip_error(cm, tgt):
    """target → source → target per target vertex, in bbox diagonals of the target: each target
    vertex's image on the source, then the source vertices' images interpolated there."""
    back = cm.target_to_source.interpolate(cm.source_to_target.positions())
    return np.linalg.norm(back - tgt.positions, axis=1) / tgt.surface().bbox_diagonal


@pytest.mark.needs_data
def test_round_trip(pair):
    """target → source → target: measured on the real pairs (different characters).

    The issue's goal is ≤ 0.5 % mean; these pairs of different characters give 0.66–3.1 %, about
    what resampling alone costs an exactly consistent pair (next test); the per-pair bounds guard
    against regressions. On a remeshed copy, where the map is representable, it is 0.023 %.
    """
    name, src, tgt, cm = pair
    err = round_trip_error(cm, tgt)
    print(f"{name}: round trip mean {err.mean():.4f} max {err.max():.4f}")
    assert err.mean() < ROUND_TRIP_MEAN_BOUND[name]


@pytest.mark.needs_data
def test_round_trip_is_at_the_resampling_floor(pair):
    """Between different characters the round trip measures resampling, not inconsistency.

    Without the reprojection both directions are composed through one common base domain, so
    they are exact inverses as maps; sampled at the vertices and interpolated linearly across
    the other mesh's faces they still lose 0.81 / 1.65 / 1.03 / 2.81 % (CesiumMan, Fox, Husky,
    Knight): a coarse face's corner images span a curved, unevenly stretched region (a quarter of
    SMPL's vertices lie in knight faces whose images span > 10 % of SMPL's diagonal, and there
    the loss averages 6 %). The
    refined maps must stay at that floor (measured 1.06 / 0.81 / 0.64 / 1.10 times it).
    """
    name, src, tgt, cm = pair
    exact_inverses = cvp_rs.cross_parameterize(src, tgt, cm.pairs, reproject_rounds=0)
    floor = round_trip_error(exact_inverses, tgt).mean()
    got = round_trip_error(cm, tgt).mean()
    print(f"{name}: round trip {got:.4f}, resampling floor {floor:.4f} ({got / floor:.2f}x)")
    assert got <= 1.15 * floor


@pytest.mark.parametrize("name", ["CesiumMan.glb", "Fox.glb", "Quaternius_KnightCharacter.glb"])
@pytest.mark.needs_data
def test_identity(name):
    rig = cvp_rs.load_rig(SOURCES / name)
    s, t, f = pair_files(next(p for p in PAIRS if p.startswith(name[:-4] + "__")))
    pairs = cvp_rs.load_features(f, rig, cvp_rs.load_mesh(t))
    same = dataclasses.replace(pairs, target_vertex=pairs.source_vertex, target_main=pairs.source_main)
    cm = cvp_rs.cross_parameterize(rig, rig, same)
    err = (
        np.linalg.norm(cm.target_to_source.positions() - rig.positions, axis=1) / rig.surface().bbox_diagonal
    )
    assert err.max() <= 1e-3 * 1e-3, err.max()  # far below the 0.1 % the issue asks


def remeshed_copy(v, f, keep, rng, amount=0.15):
    """Midpoint subdivision plus a tangential jitter of every vertex but `keep` (a different
    connectivity and density of the same surface)."""
    edges = {}
    verts = list(v)

    def mid(a, b):
        k = (min(a, b), max(a, b))
        if k not in edges:
            edges[k] = len(verts)
            verts.append((v[a] + v[b]) / 2)
        return edges[k]

    faces = []
    for a, b, c in f:
        ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
        faces += [[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]
    nv, nf = np.array(verts), np.array(faces)
    fn = np.cross(nv[nf[:, 1]] - nv[nf[:, 0]], nv[nf[:, 2]] - nv[nf[:, 0]])
    nrm = np.zeros_like(nv)
    for k in range(3):
        np.add.at(nrm, nf[:, k], fn)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    el = np.linalg.norm(nv[nf[:, 0]] - nv[nf[:, 1]], axis=1).mean()
    off = rng.normal(size=nv.shape) * amount * el
    off -= (off * nrm).sum(1, keepdims=True) * nrm
    off[keep] = 0
    return nv + off, nf


@pytest.mark.needs_data
def test_remeshed_copy_of_cesium_man():
    """A mesh mapped to a remeshed copy of itself. Measured: mean 0.18 %, max 0.90 % of the bbox
    diagonal with the reprojection, 0.24 % / 2.48 % without (the issue's goal: ≤ 0.5 % mean,
    ≤ 2 % max)."""
    rig = cvp_rs.load_rig(SOURCES / "CesiumMan.glb")
    s, t, f = pair_files("CesiumMan__SMPL_human_man.json")
    pairs = cvp_rs.load_features(f, rig, cvp_rs.load_mesh(t))
    surf = rig.surface()
    v, fc = surf.main_positions, surf.main_faces
    src = cvp_rs.Mesh("orig.obj", v, fc, np.zeros(len(v), int), ["o"])
    raw = src.surface().raw_of_main_vertex[pairs.source_main]
    nv, nf = remeshed_copy(v, fc, raw, np.random.default_rng(1))
    tgt = cvp_rs.Mesh("remeshed.obj", nv, nf, np.zeros(len(nv), int), ["r"])
    fp = cvp_rs.FeaturePairs(
        "remesh",
        pairs.names,
        raw,
        raw,
        src.surface().main_vertex_of_raw[raw],
        tgt.surface().main_vertex_of_raw[raw],
        np.zeros(len(raw)),
        np.zeros(len(raw)),
    )
    errors = {}
    for rounds in (0, 6):
        cm = cvp_rs.cross_parameterize(src, tgt, fp, reproject_rounds=rounds)
        err = np.linalg.norm(cm.target_to_source.positions() - nv, axis=1) / surf.bbox_diagonal
        print(f"remesh, reproject_rounds={rounds}: mean {err.mean():.5f} max {err.max():.5f}")
        errors[rounds] = err
        # Features stay exactly on their partners through the reprojection.
        assert np.abs(cm.target_to_source.positions()[raw] - v[raw]).max() <= 1e-12 * surf.bbox_diagonal
        if rounds:
            # Here a map between the meshes is representable on both, so the round trip
            # measures consistency: the goal is ≤ 0.5 % mean; measured 0.023 % mean,
            # 0.22 % max (without the reprojection 0.053 % / 2.19 %).
            rt = round_trip_error(cm, tgt) * tgt.surface().bbox_diagonal / surf.bbox_diagonal
            print(f"remesh round trip: mean {rt.mean():.5f} max {rt.max():.5f}")
            assert rt.mean() < 0.001 and rt.max() < 0.005
    # Issue goal: mean ≤ 0.5 %, max ≤ 2 %; measured 0.18 % / 0.90 %.
    assert errors[6].mean() < 0.005 and errors[6].max() < 0.02
    # The reprojection must pay for itself on a case with a known answer.
    assert errors[6].mean() < 0.9 * errors[0].mean() and errors[6].max() < errors[0].max()


@pytest.mark.needs_data
def test_inputs_and_results_pickle_for_worker_processes():
    """A crowd pipeline sends rigs, meshes and results between processes: they pickle (the
    Rust-side halves are caches, rebuilt on use) and give the same maps after the round trip."""
    s, t, f = pair_files("Fox__Quaternius_Husky_static.json")
    src, tgt = cvp_rs.load_rig(s), cvp_rs.load_mesh(t)
    tr = cvp_rs.transfer(src, tgt, f)  # fills every cache: surfaces, cages
    src2, tgt2, tr2 = pickle.loads(pickle.dumps((src, tgt, tr)))
    # The transfer completed the pairs and guided its paths by their registration.
    cm = cvp_rs.cross_parameterize(src2, tgt2, tr2.pairs, guide=tr2.pairs.registered)
    for a, b in (
        (cm.target_to_source, tr.cross_map.target_to_source),
        (cm.source_to_target, tr.cross_map.source_to_target),
    ):
        np.testing.assert_array_equal(a.face, b.face)
        np.testing.assert_array_equal(a.bary, b.bary)
    np.testing.assert_array_equal(tr2.weights, tr.weights)
    joints = tr.source.bind_positions
    np.testing.assert_array_equal(
        tr2.cross_map.map_points(joints).positions, tr.cross_map.map_points(joints).positions
    )


DETERMINISM = """
import hashlib, sys, numpy as np, cvp_rs
s, t, f = sys.argv[1:4]
cm = cvp_rs.cross_parameterize(s, t, f)
h = hashlib.sha256()
arrays = [cm.base_triangles, cm.path_ends, cm.source_patch, cm.target_patch, cm.target_to_source.face,
          cm.target_to_source.bary, cm.source_to_target.face, cm.source_to_target.bary]
for a in arrays + cm.source_paths + cm.target_paths:
    h.update(np.ascontiguousarray(a).tobytes())
print(h.hexdigest())
"""


# Knight → SMPL splits both meshes locally during the network, so it exercises the kept traces being
# dropped; Fox → Husky is the smallest pair.
@pytest.mark.parametrize(
    "name", ["Fox__Quaternius_Husky_static.json", "Quaternius_KnightCharacter__SMPL_human_man.json"]
)
@pytest.mark.needs_data
def test_deterministic_across_runs_and_thread_counts(name):
    s, t, f = pair_files(name)
    out = []
    for threads in ("1", "2", "2"):
        env = dict(os.environ, RAYON_NUM_THREADS=threads)
        r = subprocess.run(
            [sys.executable, "-c", DETERMINISM, str(s), str(t), str(f)],
            capture_output=True,
            text=True,
            env=env,
            cwd=ROOT,
        )
        assert r.returncode == 0, r.stderr
        out.append(r.stdout.strip())
    assert out[0] == out[1] == out[2] and len(out[0]) == 64


def _octa_sphere(n_sub=2):
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    f = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    for _ in range(n_sub):
        v, f = remeshed_copy(v, f, np.arange(len(v)), np.random.default_rng(0), amount=0.0)
        v /= np.linalg.norm(v, axis=1, keepdims=True)
    return v, f


def _torus(n=24, m=12):
    i, j = np.meshgrid(np.arange(n), np.arange(m), indexing="ij")
    a, b = 2 * np.pi * i / n, 2 * np.pi * j / m
    v = np.stack([(2 + np.cos(b)) * np.cos(a), (2 + np.cos(b)) * np.sin(a), np.sin(b)], -1).reshape(-1, 3)
    idx = lambda x, y: (x % n) * m + (y % m)  # noqa: E731
    f = []
    for x in range(n):
        for y in range(m):
            f += [
                [idx(x, y), idx(x + 1, y), idx(x + 1, y + 1)],
                [idx(x, y), idx(x + 1, y + 1), idx(x, y + 1)],
            ]
    return v, np.array(f)


def _pairs_on(names, sv, tv):
    return cvp_rs.FeaturePairs(
        "bad.json",
        names,
        np.array(sv),
        np.array(tv),
        np.array(sv),
        np.array(tv),
        np.zeros(len(sv)),
        np.zeros(len(sv)),
    )


def test_bad_inputs_are_named_errors():
    v, f = _octa_sphere()
    sphere = cvp_rs.Mesh("sphere.obj", v, f, np.zeros(len(v), int), ["s"])
    feats = list(range(6))
    names = [f"f{i}" for i in feats]
    main = sphere.surface().main_vertex_of_raw[feats]
    ok = cvp_rs.cross_parameterize(sphere, sphere, _pairs_on(names, main, main))
    assert ok.stats["paths_traced"] == 12
    tv, tf = _torus()
    torus = cvp_rs.Mesh("torus.obj", tv, tf, np.zeros(len(tv), int), ["t"])
    with pytest.raises(cvp_rs.MeshError, match="genus"):
        cvp_rs.cross_parameterize(sphere, torus, _pairs_on(names, main, list(range(0, 60, 10))))
    with pytest.raises(cvp_rs.ArgumentError, match="at least 4"):
        cvp_rs.cross_parameterize(sphere, sphere, _pairs_on(names[:3], main[:3], main[:3]))
    dup = main.copy()
    dup[4] = dup[1]
    with pytest.raises(cvp_rs.ArgumentError, match="'f1' and 'f4'.*coincide on sphere.obj"):
        cvp_rs.cross_parameterize(sphere, sphere, _pairs_on(names, main, dup))
    # A fin makes an edge with three faces: not a 2-manifold even after hole filling.
    fin_v = np.vstack([v, [[2.0, 2.0, 2.0]]])
    fin_f = np.vstack([f, [[f[0][0], f[0][1], len(v)]]])
    fin = cvp_rs.Mesh("fin.obj", fin_v, fin_f, np.zeros(len(fin_v), int), ["x"])
    fmain = fin.surface().main_vertex_of_raw[feats]
    with pytest.raises(cvp_rs.MeshError, match="fin.obj: edge .* non-manifold"):
        cvp_rs.cross_parameterize(fin, sphere, _pairs_on(names, fmain, main))


@pytest.mark.needs_data
def test_exhausted_split_budget_is_a_named_error():
    """A network that needs local splits (CesiumMan → SMPL: 5–7 split rounds over its paths),
    given no split budget, fails fast with an error naming the mesh and both features."""
    s, t, f = pair_files("CesiumMan__SMPL_human_man.json")
    src, tgt = cvp_rs.load_rig(s), cvp_rs.load_mesh(t)
    pairs = cvp_rs.load_features(f, src, tgt)
    assert sum(cvp_rs.cross_parameterize(src, tgt, pairs, reproject_rounds=0).stats["local_splits"]) > 2
    for rounds in (0,):
        with pytest.raises(cvp_rs.MeshError) as e:
            cvp_rs.cross_parameterize(src, tgt, pairs, split_rounds=rounds)
        msg = str(e.value)
        assert f"local split budget ({rounds} rounds)" in msg
        assert "CesiumMan.glb" in msg or "SMPL_human_man.obj" in msg
        named = [n for n in pairs.names if f"'{n}'" in msg]
        assert len(named) == 2, msg


@pytest.mark.needs_data
def test_map_points_reproduces_identity_and_reports_inside():
    s, t, f = pair_files("Fox__Quaternius_Husky_static.json")
    rig = cvp_rs.load_rig(s)
    pairs = cvp_rs.load_features(f, rig, cvp_rs.load_mesh(t))
    same = dataclasses.replace(pairs, target_vertex=pairs.source_vertex, target_main=pairs.source_main)
    cm = cvp_rs.cross_parameterize(rig, rig, same)
    r = cm.map_points(rig.bind_positions)
    diag = rig.surface().bbox_diagonal
    assert np.abs(r.positions - rig.bind_positions).max() < 1e-6 * diag
    with pytest.raises(cvp_rs.ArgumentError, match="direction"):
        cm.map_points(rig.bind_positions, direction="sideways")
    # The checked cage is kept: a second call reuses it and gives the same bits.
    kept = cm._cages["source_to_target"]
    again = cm.map_points(rig.bind_positions)
    assert cm._cages["source_to_target"] is kept
    assert np.array_equal(again.positions, r.positions)


def numpy_mesh_edges(faces: np.ndarray) -> np.ndarray:
    """(E, 2) unique undirected edges, lower index first (the order the Rust core uses)."""
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    n = int(faces.max()) + 1
    key = np.unique(e[:, 0].astype(np.int64) * n + e[:, 1])
    return np.stack([key // n, key % n], axis=1)


def numpy_lowpass(values: np.ndarray, edges: np.ndarray, iterations: int) -> np.ndarray:
    """v ← v/2 + (mean of the neighbours)/2, `iterations` times: the reference formulation."""
    n = len(values)
    a, b = edges[:, 0], edges[:, 1]
    src, dst = np.concatenate([a, b]), np.concatenate([b, a])
    inv_deg = 1.0 / np.maximum(np.bincount(src, minlength=n), 1)
    v = np.array(values, dtype=np.float64)
    d = v.shape[1]
    bins = (dst[:, None] * d + np.arange(d)).ravel()
    for _ in range(iterations):
        total = np.bincount(bins, weights=v[src].ravel(), minlength=n * d).reshape(n, d)
        v = 0.5 * v + 0.5 * total * inv_deg[:, None]
    return v


def numpy_reproject(x, x_faces, onto, onto_faces, face, bary, fixed, rounds, smoothing, radius):
    """The reprojection rounds in numpy (the reference for `cvp_core::cross::reproject::reproject_map`)."""
    edges = numpy_mesh_edges(x_faces)
    corners = onto[onto_faces]
    hom = np.c_[x - x.mean(axis=0), np.ones(len(x))]
    gram = hom.T @ hom
    face, bary = face.copy(), bary.copy()
    for _ in range(rounds):
        p = np.einsum("nk,nkd->nd", bary, corners[face])
        ax = hom @ np.linalg.solve(gram, hom.T @ p)
        query = ax - numpy_lowpass(ax - p, edges, smoothing)
        nf, nb = cvp_rs._core.local_closest_points(onto, onto_faces, face, p, query, radius)
        move = np.linalg.norm(np.einsum("nk,nkd->nd", nb, corners[nf]) - p, axis=1)
        keep = fixed | (move > radius)
        nf[keep], nb[keep] = face[keep], bary[keep]
        face, bary = nf, nb
    return face, bary


@pytest.mark.needs_data
def test_reprojection_lowpass_in_rust_gives_the_numpy_bits():
    s = cvp_rs.load_mesh(TARGETS / "SMPL_human_man.obj").surface()
    edges = numpy_mesh_edges(s.main_faces)
    rng = np.random.default_rng(11)
    values = rng.normal(size=(len(s.main_positions), 3))
    got = cvp_rs._core.smooth_over_edges(values, edges, 5)
    assert np.array_equal(got, numpy_lowpass(values, edges, 5))
    assert np.abs(got).max() < np.abs(values).max()  # it does smooth
    with pytest.raises(cvp_rs.ArgumentError, match="out of range"):
        cvp_rs._core.smooth_over_edges(values[:10], edges, 1)
    with pytest.raises(cvp_rs.ArgumentError, match=r"\(E, 2\)"):
        cvp_rs._core.smooth_over_edges(values, edges[:, :1], 1)


@pytest.mark.needs_data
def test_reprojection_in_rust_matches_the_numpy_formulation(pair):
    """The same rounds as numpy: only the 4×4 affine solve rounds differently."""
    _, src, tgt, cm = pair
    fs, ts = tgt.surface(), src.surface()  # target_to_source: tgt's vertices land on src
    raw = fs.raw_of_main_vertex
    face = ts.main_face_of_raw[cm.target_to_source.face[raw]]
    bary = cm.target_to_source.bary[raw]
    fixed = np.zeros(len(raw), dtype=bool)
    fixed[fs.main_vertex_of_raw[cm.pairs.target_vertex]] = True
    args = (fs.main_positions, fs.main_faces, ts.main_positions, ts.main_faces, face, bary, fixed)
    radius = 0.03 * ts.bbox_diagonal
    f_rust, b_rust, moves = cvp_rs._core.reproject_map(*args, 3, 5, radius)
    f_np, b_np = numpy_reproject(*args, 3, 5, radius)
    corners = ts.main_positions[ts.main_faces]
    p_rust = np.einsum("nk,nkd->nd", b_rust, corners[f_rust])
    p_np = np.einsum("nk,nkd->nd", b_np, corners[f_np])
    gap = np.linalg.norm(p_rust - p_np, axis=1) / ts.bbox_diagonal
    print(f"rust vs numpy reprojection: max gap {gap.max():.2e}, {np.mean(gap > 1e-9):.2%} above 1e-9")
    assert gap.max() < 1e-9  # measured ≤ 1.5e-15 on the four pairs
    assert len(moves) == 3 and (moves <= radius).all()
    # Features keep their images to the bit.
    assert np.array_equal(f_rust[fixed], face[fixed]) and np.array_equal(b_rust[fixed], bary[fixed])


@pytest.mark.needs_data
def test_patch_area_shares_cover_each_surface_once(pair):
    _, src, tgt, cm = pair
    shares = [np.asarray(x) for x in cm.stats["patch_area_share"]]
    for s in shares:
        assert s.shape == (len(cm.base_triangles),) and (s > 0).all()
        assert abs(s.sum() - 1) < 1e-12
    loose = cm.patch_area_mismatch(min_ratio=2.0, min_share=0.0)
    ratios = [m["ratio"] for m in loose]
    assert ratios == sorted(ratios, reverse=True) and all(r >= 2.0 for r in ratios)
    for m in loose:
        big, small = max(m["source_share"], m["target_share"]), min(m["source_share"], m["target_share"])
        assert m["ratio"] == pytest.approx(big / small)


@pytest.mark.needs_data
def test_paths_run_nearly_straight(pair):
    """Paths are taken straight first (path_network's STRAIGHT rule): length over the straight
    distance between the two features, per path. Measured medians 1.18–1.43 and 90th
    percentiles 1.43–3.93 over the four pairs and both meshes (Knight's source the worst)."""
    name, _, _, cm = pair
    for side, paths in (("source", cm.source_paths), ("target", cm.target_paths)):
        ratio = np.array(
            [np.linalg.norm(np.diff(p, axis=0), axis=1).sum() / np.linalg.norm(p[-1] - p[0]) for p in paths]
        )
        print(f"{name} {side}: detour median {np.median(ratio):.2f} p90 {np.quantile(ratio, 0.9):.2f}")
        assert np.median(ratio) < 1.55 and np.quantile(ratio, 0.9) < 4.5
