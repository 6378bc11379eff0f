"""3D mean value coordinates: Rust (1 and 2 threads) against a vectorized numpy implementation of
the same formula, in point-triangle evaluations per second; and joint-sized queries on a dense mesh.

Run: python -m pytest benches --benchmark-enable --benchmark-group-by=group
The rayon pool reads RAYON_NUM_THREADS once, so the single-thread figure comes from a subprocess
that times the call itself (timeit, best of 5) and reports it in extra_info.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import cvp_rs
import numpy as np
import pytest
from data_paths import SOURCES, TARGETS
from mesh_ops import midpoint_subdivide

# Every bench here reads the real models (data_checks.py fails them with one message without).
pytestmark = pytest.mark.needs_data

SMPL = TARGETS / "SMPL_human_man.obj"


def _smpl():
    s = cvp_rs.load_mesh(SMPL).surface()
    return s.main_positions, s.main_faces


def _points(p, n, seed=1):
    rng = np.random.default_rng(seed)
    lo, hi = p.min(0), p.max(0)
    return lo + rng.random((n, 3)) * (hi - lo)


def numpy_mvc_interpolate(p, f, x, values):
    """Ju et al. 2005 Fig. 4 vectorized over faces (one point at a time), same formulas as Rust."""
    out = np.empty((len(x), values.shape[1]))
    for n, xi in enumerate(x):
        r = p - xi
        d = np.linalg.norm(r, axis=1)
        u = (r / d[:, None])[f]
        sh = np.stack(
            [0.5 * np.linalg.norm(u[:, (i + 1) % 3] - u[:, (i + 2) % 3], axis=1) for i in range(3)], 1
        )
        ch = np.stack(
            [0.5 * np.linalg.norm(u[:, (i + 1) % 3] + u[:, (i + 2) % 3], axis=1) for i in range(3)], 1
        )
        th = 2 * np.arctan2(sh, ch)
        st = 2 * sh * ch
        h = th.sum(1) / 2
        sin_h = np.sin(h)
        det = np.linalg.det(u)
        w = np.zeros_like(th)
        e = np.stack(
            [2 * sin_h * np.sin(h - th[:, i]) / (st[:, (i + 1) % 3] * st[:, (i + 2) % 3]) for i in range(3)],
            1,
        )
        for i in range(3):
            j, k = (i + 1) % 3, (i + 2) % 3
            w[:, i] = (2 * h - e[:, j] * th[:, k] - e[:, k] * th[:, j]) * st[:, i] / (d[f[:, i]] * det)
        out[n] = np.einsum("fk,fkd->d", w, values[f]) / w.sum()
    return out


_SINGLE = """
import sys, timeit, numpy as np, cvp_rs
sys.path.insert(0, {tests!r})
from test_bench_mvc import _smpl, _points

p, f = _smpl()
x = _points(p, {n})
t = min(timeit.repeat(lambda: cvp_rs.mvc_interpolate(p, f, x, p), number=1, repeat=5))
print(t)
"""


def _subprocess_seconds(threads, n):
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    here = os.path.dirname(__file__)
    tests = os.path.join(os.path.dirname(here), "tests")
    env["PYTHONPATH"] = os.pathsep.join([here, tests, env.get("PYTHONPATH", "")])
    script = _SINGLE.format(tests=tests, n=n)
    r = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True)
    return float(r.stdout.strip().splitlines()[-1])


GROUP = "MVC evaluations: SMPL main surface (13776 faces)"


@pytest.mark.benchmark(group=GROUP)
def test_mvc_rust_all_threads(benchmark):
    p, f = _smpl()
    x = _points(p, 200)
    out = benchmark(cvp_rs.mvc_interpolate, p, f, x, p)
    benchmark.extra_info["evaluations_per_call"] = len(x) * len(f)
    assert out.shape == (200, 3)


@pytest.mark.benchmark(group=GROUP)
@pytest.mark.parametrize("threads", [1, 2])
def test_mvc_rust_threads_subprocess(benchmark, threads):
    """The subprocess's own best-of-5 timing goes into extra_info (the benchmark time includes startup)."""
    result = {}

    def run():
        result["s"] = _subprocess_seconds(threads, 200)

    benchmark.pedantic(run, rounds=1, iterations=1)
    evals = 200 * len(_smpl()[1])
    benchmark.extra_info.update(threads=threads, seconds=result["s"], evaluations_per_s=evals / result["s"])
    print(json.dumps({"threads": threads, "seconds": result["s"], "evals_per_s": evals / result["s"]}))


@pytest.mark.benchmark(group=GROUP)
def test_mvc_numpy_baseline(benchmark):
    p, f = _smpl()
    x = _points(p, 10)
    out = benchmark.pedantic(numpy_mvc_interpolate, (p, f, x, p), rounds=3, iterations=1)
    benchmark.extra_info["evaluations_per_call"] = len(x) * len(f)
    ref = cvp_rs.mvc_interpolate(p, f, x, p)
    assert np.abs(out - ref).max() <= 1e-6 * np.linalg.norm(p.max(0) - p.min(0))


@pytest.fixture(scope="module")
def dense():
    p, f = _smpl()
    once = midpoint_subdivide(p, f)
    return {"55k": once, "220k": midpoint_subdivide(*once)}


def _joints(p, f, n):
    """n points strictly inside the mesh (a step inward from random surface points)."""
    rng = np.random.default_rng(3)
    fi = rng.integers(0, len(f), n)
    tri = p[f[fi]]
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    return tri.mean(1) - 1e-4 * np.linalg.norm(p.max(0) - p.min(0)) * nrm


@pytest.mark.parametrize("size", ["55k", "220k"])
@pytest.mark.parametrize("joints", [20, 40, 60])
def test_mvc_joints_on_dense_mesh(benchmark, dense, size, joints):
    benchmark.group = f"MVC joints: SMPL subdivided to {size} faces"
    p, f = dense[size]
    x = _joints(p, f, joints)
    out = benchmark.pedantic(cvp_rs.mvc_interpolate, (p, f, x, p), rounds=5, iterations=1)
    benchmark.extra_info["faces"] = len(f)
    assert np.abs(out - x).max() <= 1e-6 * np.linalg.norm(p.max(0) - p.min(0))


@pytest.fixture(scope="module")
def rig_cages():
    """Real joints inside real cages of about 100k faces: CesiumMan's closed main surface
    subdivided twice (74,752 faces, 19 joints) and the Husky's three times (122,880 faces, 49
    joints). Midpoint subdivision leaves the surface where it is, so the joints stay inside."""
    out = {}
    for name, levels in (("CesiumMan.glb", 2), ("Quaternius_Husky.glb", 3)):
        rig = cvp_rs.load_rig(SOURCES / name)
        s = rig.surface()
        p, f = s.closed_positions, s.closed_faces
        for _ in range(levels):
            p, f = midpoint_subdivide(p, f)
        out[name] = (p, f, rig.bind_positions)
    return out


@pytest.mark.parametrize("name", ["CesiumMan.glb", "Quaternius_Husky.glb"])
@pytest.mark.parametrize("mode", ["kept cage", "one-shot"])
def test_mvc_rig_joints_on_100k_cage(benchmark, rig_cages, name, mode):
    """The issue's case: 20–60 joints against a ~100k-face cage. *kept cage* = MvcCage built once
    (outside the timing), `interpolate` timed; *one-shot* = `mvc_interpolate`, which checks the
    cage on every call (the baseline)."""
    p, f, x = rig_cages[name]
    benchmark.group = "MVC: rig joints against a ~100k-face cage"
    if mode == "kept cage":
        cage = cvp_rs.MvcCage(p, f)
        out = benchmark.pedantic(cage.interpolate, (x, p), rounds=10, iterations=1)
    else:
        out = benchmark.pedantic(cvp_rs.mvc_interpolate, (p, f, x, p), rounds=5, iterations=1)
    benchmark.extra_info.update(faces=len(f), joints=len(x), evaluations=len(x) * len(f))
    assert np.abs(out - x).max() <= 1e-9 * np.linalg.norm(p.max(0) - p.min(0))


@pytest.mark.parametrize("name", ["CesiumMan.glb", "Quaternius_Husky.glb"])
def test_mvc_cage_build_100k(benchmark, rig_cages, name):
    """What a kept cage saves per call: the checks and tables of MvcCage(...)."""
    p, f, _ = rig_cages[name]
    benchmark.group = "MVC: rig joints against a ~100k-face cage"
    cage = benchmark.pedantic(cvp_rs.MvcCage, (p, f), rounds=5, iterations=1)
    benchmark.extra_info["faces"] = len(f)
    assert cage.face_count == len(f)
