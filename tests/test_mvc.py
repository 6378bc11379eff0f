"""3D mean value coordinates and the volume map on real closed meshes from the test data."""

from __future__ import annotations

import functools
import os
import subprocess
import sys

import cvp_rs
import numpy as np
import pytest
from data_paths import SOURCES, TARGETS

# Every test here reads the real models (data_checks.py fails them with one message without).
pytestmark = pytest.mark.needs_data

RNG_SEED = 20261213


@functools.cache
def _cages():
    # Loaded on first use, not at import, so that collection works without the test data.
    spot = cvp_rs.load_mesh(TARGETS / "spot_low_resolution.obj")
    knight = cvp_rs.load_rig(SOURCES / "Quaternius_KnightCharacter.glb").surface()
    man = cvp_rs.load_mesh(TARGETS / "SMPL_human_man.obj").surface()
    return {
        "spot": (spot.positions, spot.faces),
        "knight": (knight.main_positions, knight.main_faces),
        "smpl": (man.main_positions, man.main_faces),
    }


CAGE_NAMES = ("knight", "smpl", "spot")


def _diag(p):
    return float(np.linalg.norm(p.max(0) - p.min(0)))


def _surface_samples(p, f, n, rng):
    """Random points on the triangles, their faces' unit normals and barycentric coordinates."""
    fi = rng.integers(0, len(f), n)
    b = rng.dirichlet([1.0, 1.0, 1.0], n)
    tri = p[f[fi]]
    x = np.einsum("nk,nkd->nd", b, tri)
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    return x, nrm / np.linalg.norm(nrm, axis=1, keepdims=True), fi, b


def _point_sets(p, f, rng):
    lo, hi = p.min(0), p.max(0)
    diag = _diag(p)
    inside_bbox = lo + rng.random((300, 3)) * (hi - lo)
    # Outside: up to 2 bbox diagonals from the box centre.
    d = rng.normal(size=(300, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    outside = 0.5 * (lo + hi) + d * diag * rng.uniform(0.6, 2.0, (300, 1))
    on, nrm, _, _ = _surface_samples(p, f, 400, rng)
    sign = np.where(rng.random((400, 1)) < 0.5, -1.0, 1.0)
    near = on + sign * 1e-7 * diag * nrm
    return {"bbox": inside_bbox, "outside": outside, "near": near}


# Measured worst cases of |Σλp − x| / diag over these seeded sets (spot / knight / SMPL):
#   bbox 2.0e-11 / 1.3e-10 / 1.2e-11, near the surface (±1e-7 diag) 1.1e-15 / 1.3e-15 / 5.4e-15,
#   outside (0.6–2 diag from the centre) 4.2e-11 / 3.8e-10 / 6.8e-13.
# Far faces take the cancellation-free quadrature of 2h∫λ_i/r⁴ dA (see cvp_core::mvc); what is
# left comes from near faces seen almost edge-on in the closed form. The bounds are the issue's.
LINEAR_BOUND = {"bbox": 1e-9, "near": 1e-9, "outside": 1e-9}


@pytest.mark.parametrize("cage", CAGE_NAMES)
def test_linear_precision_and_partition_of_unity(cage):
    p, f = _cages()[cage]
    rng = np.random.default_rng(RNG_SEED)
    diag = _diag(p)
    for kind, x in _point_sets(p, f, rng).items():
        w = cvp_rs.mvc_weights(p, f, x)
        assert w.shape == (len(x), len(p))
        pos = np.linalg.norm(w @ p - x, axis=1).max() / diag
        unity = np.abs(w.sum(axis=1) - 1.0).max()
        assert pos <= LINEAR_BOUND[kind], (kind, pos)
        assert unity <= 1e-12, (kind, unity)


@pytest.mark.parametrize("cage", CAGE_NAMES)
def test_points_on_the_surface_give_the_linear_surface_interpolation(cage):
    p, f = _cages()[cage]
    rng = np.random.default_rng(RNG_SEED + 1)
    values = np.column_stack([np.sin(3 * p[:, 0]) + p[:, 1] ** 2, rng.normal(size=len(p))])
    scale = np.abs(values).max()
    # Vertices.
    vs = rng.choice(np.unique(f), 50, replace=False)
    got = cvp_rs.mvc_interpolate(p, f, p[vs], values)
    assert np.abs(got - values[vs]).max() <= 1e-12 * scale
    # Edge midpoints.
    fe = rng.integers(0, len(f), 50)
    a, b = f[fe, 0], f[fe, 1]
    got = cvp_rs.mvc_interpolate(p, f, 0.5 * (p[a] + p[b]), values)
    assert np.abs(got - 0.5 * (values[a] + values[b])).max() <= 1e-12 * scale
    # Face interiors.
    x, _, fi, bary = _surface_samples(p, f, 100, rng)
    expected = np.einsum("nk,nkd->nd", bary, values[f[fi]])
    got = cvp_rs.mvc_interpolate(p, f, x, values)
    assert np.abs(got - expected).max() <= 1e-12 * scale
    w = cvp_rs.mvc_weights(p, f, p[vs[:5]])
    assert np.array_equal(w, np.eye(len(p))[vs[:5]])


def _random_affine(rng):
    while True:
        a = rng.normal(size=(3, 3)) + 2 * np.eye(3)
        if np.linalg.det(a) > 0.1:
            return a, rng.normal(size=3)


@pytest.mark.parametrize("cage", CAGE_NAMES)
def test_volume_map_reproduces_affine_maps(cage):
    p, f = _cages()[cage]
    rng = np.random.default_rng(RNG_SEED + 2)
    a, t = _random_affine(rng)
    images = p @ a.T + t
    sets = _point_sets(p, f, rng)
    x = np.vstack([sets["bbox"], sets["outside"]])
    m = cvp_rs.volume_map(p, f, images, x, images, f)
    assert isinstance(m, cvp_rs.VolumeMapResult)
    err = np.linalg.norm(m.positions - (x @ a.T + t), axis=1).max() / _diag(images)
    n_in = len(sets["bbox"])
    err_in = np.linalg.norm(m.positions[:n_in] - (sets["bbox"] @ a.T + t), axis=1).max() / _diag(images)
    # Measured (knight / SMPL / spot): inside the bbox 6.7e-11 / 1.5e-11 / 3.5e-11, outside
    # 2.8e-9 / 1.1e-12 / 7e-11 (relative to the image's diagonal, which the affine map distorts).
    assert err_in <= 3e-10, err_in
    assert err <= 1e-8, err


def _numpy_mvc(p, f, x):
    """Independent reference: Ju et al. 2005 Fig. 4 as printed (2·asin, √(1 − c²)), over faces."""
    w = np.zeros(len(p))
    r = p - x
    d = np.linalg.norm(r, axis=1)
    u = r / d[:, None]
    uf = u[f]  # (F, 3, 3)
    th = np.stack(
        [
            2 * np.arcsin(np.linalg.norm(uf[:, (i + 1) % 3] - uf[:, (i + 2) % 3], axis=1) / 2)
            for i in range(3)
        ],
        1,
    )
    h = th.sum(1) / 2
    sin_t = np.sin(th)
    c = np.stack(
        [
            2 * np.sin(h) * np.sin(h - th[:, i]) / (sin_t[:, (i + 1) % 3] * sin_t[:, (i + 2) % 3]) - 1
            for i in range(3)
        ],
        1,
    )
    sign = np.sign(np.linalg.det(uf))
    s = sign[:, None] * np.sqrt(np.maximum(0.0, 1 - c**2))
    keep = ~(np.abs(s) <= 1e-8).any(1)
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        wi = (th[:, i] - c[:, j] * th[:, k] - c[:, k] * th[:, j]) / (d[f[:, i]] * sin_t[:, j] * s[:, k])
        np.add.at(w, f[keep, i], wi[keep])
    return w / w.sum()


@pytest.mark.parametrize("cage", ["spot", "knight"])
def test_agrees_with_an_independent_numpy_implementation(cage):
    p, f = _cages()[cage]
    rng = np.random.default_rng(RNG_SEED + 3)
    lo, hi = p.min(0), p.max(0)
    x = lo + rng.random((200, 3)) * (hi - lo)
    got = cvp_rs.mvc_weights(p, f, x)
    ref = np.array([_numpy_mvc(p, f, xi) for xi in x])
    # Measured max |Δλ|: 1.1e-10 (spot), 1.7e-10 (knight). The printed formulas (√(1 − c²) for s,
    # 2·asin) lose digits where c ≈ ±1 or θ ≈ π, which the Rust side avoids; 1e-10 is not met.
    assert np.abs(got - ref).max() <= 1e-9


def test_interpolate_equals_weights_times_values():
    p, f = _cages()["knight"]
    rng = np.random.default_rng(RNG_SEED + 4)
    x = _point_sets(p, f, rng)["bbox"][:100]
    values = rng.normal(size=(len(p), 4))
    w = cvp_rs.mvc_weights(p, f, x)
    got = cvp_rs.mvc_interpolate(p, f, x, values)
    assert got.shape == (100, 4)
    assert np.abs(got - w @ values).max() <= 1e-12 * np.abs(values).max()
    one = cvp_rs.mvc_interpolate(p, f, x, values[:, 2])
    assert one.shape == (100,)
    assert np.array_equal(one, cvp_rs.mvc_interpolate(p, f, x, values[:, 2:3])[:, 0])


_THREAD_SCRIPT = """
import sys, numpy as np, cvp_rs
sys.path.insert(0, {tests!r})
from data_paths import TARGETS

m = cvp_rs.load_mesh(TARGETS / "SMPL_human_man.obj").surface()
p, f = m.main_positions, m.main_faces
rng = np.random.default_rng(5)
lo, hi = p.min(0), p.max(0)
x = lo + rng.random(({n}, 3)) * (hi - lo)
x[0] = p[f[7, 0]]
x[1] = 0.5 * (p[f[9, 1]] + p[f[9, 2]])
vals = np.column_stack([p, rng.normal(size=len(p))])
sys.stdout.buffer.write(cvp_rs.mvc_weights(p, f, x).tobytes())
sys.stdout.buffer.write(cvp_rs.mvc_interpolate(p, f, x, vals).tobytes())
v = cvp_rs.volume_map(p, f, p * 1.1, x, p, f)
sys.stdout.buffer.write(v.positions.tobytes() + v.inside.tobytes() + v.distance.tobytes())
"""


@pytest.mark.parametrize("n_points", [3, 64])
def test_results_are_bit_identical_for_one_and_two_threads(n_points):
    """3 points take the parallel-over-faces path on both; 64 the parallel-over-points path."""
    script = _THREAD_SCRIPT.format(tests=os.path.dirname(__file__), n=n_points)
    out = []
    for threads in ("1", "2"):
        env = dict(os.environ, RAYON_NUM_THREADS=threads)
        r = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, check=True)
        out.append(r.stdout)
    assert len(out[0]) > 8 * n_points * 6890
    assert out[0] == out[1]


def test_few_and_many_points_give_the_same_bits():
    """The two parallel paths sum in the same fixed chunk order."""
    p, f = _cages()["smpl"]
    rng = np.random.default_rng(RNG_SEED + 5)
    x = p.min(0) + rng.random((40, 3)) * (p.max(0) - p.min(0))
    many = cvp_rs.mvc_interpolate(p, f, x, p)
    few = np.vstack([cvp_rs.mvc_interpolate(p, f, x[i : i + 1], p) for i in range(3)])
    assert np.array_equal(many[:3], few)
    assert np.array_equal(cvp_rs.mvc_weights(p, f, x)[:2], cvp_rs.mvc_weights(p, f, x[:2]))


@pytest.mark.parametrize("cage", ["knight", "smpl"])
def test_a_kept_cage_gives_the_one_shot_bits(cage):
    """MvcCage checks once and is then reused: same bits as the functions, call after call."""
    p, f = _cages()[cage]
    rng = np.random.default_rng(RNG_SEED + 6)
    x = _point_sets(p, f, rng)["bbox"][:50]
    x[0] = p[f[3, 1]]  # on a vertex: the surface value, found by the near faces
    vals = rng.normal(size=(len(p), 3))
    kept = cvp_rs.MvcCage(p, f)
    assert (kept.vertex_count, kept.face_count) == (len(p), len(f))
    assert repr(kept) == f"MvcCage({len(p)} vertices, {len(f)} faces)"
    w = kept.weights(x)
    assert np.array_equal(w, cvp_rs.mvc_weights(p, f, x))
    assert w[0, f[3, 1]] == 1.0 and w[0].sum() == 1.0
    for _ in range(2):
        got = kept.interpolate(x, vals)
        assert np.array_equal(got, cvp_rs.mvc_interpolate(p, f, x, vals))
    assert np.array_equal(got[0], vals[f[3, 1]])
    assert np.array_equal(kept.interpolate(x, vals[:, 1]), got[:, 1])


def test_a_kept_cage_maps_points_like_volume_map():
    p, f = _cages()["smpl"]
    rng = np.random.default_rng(RNG_SEED + 7)
    x = _point_sets(p, f, rng)["bbox"][:30]
    images = p * 1.1 + np.sin(p[:, [1, 2, 0]])
    kept = cvp_rs.MvcCage(p, f)
    got = kept.map_points(images, x, images, f)
    want = cvp_rs.volume_map(p, f, images, x, images, f)
    for name in ("positions", "inside", "distance"):
        assert np.array_equal(getattr(got, name), getattr(want, name)), name
    with pytest.raises(cvp_rs.ArgumentError, match="cage_images"):
        kept.map_points(images[:-1], x, images, f)


def test_a_kept_cage_rejects_bad_input_by_name():
    p, f = _cages()["spot"]
    with pytest.raises(cvp_rs.MeshError, match="not closed"):
        cvp_rs.MvcCage(p, f[1:])
    kept = cvp_rs.MvcCage(p, f)
    with pytest.raises(cvp_rs.ArgumentError, match="points"):
        kept.weights(np.full((2, 3), np.nan))
    with pytest.raises(cvp_rs.ArgumentError, match="points"):
        kept.interpolate(np.zeros((0, 3)), p)
    with pytest.raises(cvp_rs.ArgumentError, match="values"):
        kept.interpolate(p[:2], p[:-1])


def _octahedron():
    p = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    f = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    return p, f


def _bad_inputs():
    p, f = _cages()["spot"]
    x = np.zeros((2, 3)) + p.mean(0)
    fin_p = np.vstack([p, p[f[0]].mean(0) + 0.1])
    fin_f = np.vstack([f, [[f[0, 0], f[0, 1], len(p)], [f[0, 1], f[0, 0], len(p)]]])
    bad_index = f.copy()
    bad_index[5, 1] = len(p) + 3
    nan_x = x.copy()
    nan_x[1, 2] = np.nan
    flipped = f.copy()
    flipped[3] = flipped[3, ::-1]
    vals = np.ones((len(p), 2))
    return [
        ("open", lambda: cvp_rs.mvc_weights(p, f[1:], x), cvp_rs.MeshError, "not closed"),
        ("non-manifold", lambda: cvp_rs.mvc_weights(fin_p, fin_f, x), cvp_rs.MeshError, "non-manifold"),
        ("misoriented", lambda: cvp_rs.mvc_weights(p, flipped, x), cvp_rs.MeshError, "oriented"),
        ("nan point", lambda: cvp_rs.mvc_weights(p, f, nan_x), cvp_rs.ArgumentError, "points"),
        ("no points", lambda: cvp_rs.mvc_weights(p, f, np.zeros((0, 3))), cvp_rs.ArgumentError, "points"),
        ("no faces", lambda: cvp_rs.mvc_weights(p, f[:0], x), cvp_rs.MeshError, "faces"),
        ("no vertices", lambda: cvp_rs.mvc_weights(p[:0], f[:0], x), cvp_rs.MeshError, "vertices"),
        ("points (P,2)", lambda: cvp_rs.mvc_weights(p, f, x[:, :2]), cvp_rs.ArgumentError, "points"),
        ("points 1-D", lambda: cvp_rs.mvc_weights(p, f, x[0]), cvp_rs.ArgumentError, "points"),
        ("face index", lambda: cvp_rs.mvc_weights(p, bad_index, x), cvp_rs.ArgumentError, "face 5"),
        (
            "values rows",
            lambda: cvp_rs.mvc_interpolate(p, f, x, vals[:-1]),
            cvp_rs.ArgumentError,
            "values",
        ),
        (
            "nan value",
            lambda: cvp_rs.mvc_interpolate(p, f, x, np.where(np.arange(len(p))[:, None] == 4, np.nan, vals)),
            cvp_rs.ArgumentError,
            "values",
        ),
        (
            "images rows",
            lambda: cvp_rs.volume_map(p, f, p[:-1], x, p, f),
            cvp_rs.ArgumentError,
            "cage_images",
        ),
        (
            "target index",
            lambda: cvp_rs.volume_map(p, f, p, x, p, bad_index),
            cvp_rs.ArgumentError,
            "target: face 5",
        ),
        (
            "two components",
            lambda: cvp_rs.mvc_weights(*_two_octahedra(), x),
            cvp_rs.MeshError,
            "components",
        ),
    ]


def _two_octahedra():
    p, f = _octahedron()
    return np.vstack([p, p + 5.0]), np.vstack([f, f + 6])


# The case names, so that collection does not load the spot cage the cases are built on.
BAD_INPUTS = (
    "open",
    "non-manifold",
    "misoriented",
    "nan point",
    "no points",
    "no faces",
    "no vertices",
    "points (P,2)",
    "points 1-D",
    "face index",
    "values rows",
    "nan value",
    "images rows",
    "target index",
    "two components",
)


@pytest.mark.parametrize("name", BAD_INPUTS)
def test_bad_input_raises_a_named_error(name):
    cases = {c[0]: c for c in _bad_inputs()}
    assert sorted(cases) == sorted(BAD_INPUTS)
    _, call, exc, fragment = cases[name]
    with pytest.raises(exc) as info:
        call()
    assert not isinstance(info.value, cvp_rs.InternalError)
    assert fragment in str(info.value), str(info.value)


@pytest.mark.parametrize("cage", ["spot", "smpl"])
def test_volume_map_inside_and_distance_through_the_identity(cage):
    p, f = _cages()[cage]
    diag = _diag(p)
    rng = np.random.default_rng(RNG_SEED + 6)
    on, nrm, _, _ = _surface_samples(p, f, 200, rng)
    # Outward-oriented meshes: stepping against the normal goes inside.
    interior = on - 1e-5 * diag * nrm
    far = p.mean(0) + rng.normal(size=(50, 3)) * 0.1 * diag + np.array([3.0 * diag, 0.0, 0.0])
    vs = np.unique(f)[:40]
    x = np.vstack([interior, far, p[vs]])
    m = cvp_rs.volume_map(p, f, p, x, p, f)
    n = len(interior)
    assert m.inside.dtype == bool and m.inside[:n].all()
    assert (m.distance[:n] > 0).all() and (m.distance[:n] <= 1.01e-5 * diag).all()
    assert not m.inside[n : n + 50].any()
    assert (m.distance[n : n + 50] >= 2.0 * diag).all()
    assert m.distance[n + 50 :].max() <= 1e-12 * diag
