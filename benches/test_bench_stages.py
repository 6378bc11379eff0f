"""Every pipeline stage versus mesh size: the four test-data pairs and CesiumMan → SMPL refined to
~5k–200k vertices per surface (issue 6).

Run: python -m pytest benches/test_bench_stages.py --benchmark-enable --benchmark-group-by=group -s
(about 4 minutes on 2 cores). One group per stage, one row per case; the cross-parameterization's
per-stage split goes into extra_info and is printed. Refinement (longest-edge bisection, weights
and UVs interpolated at the midpoints) and the other helpers are in benches/scaling.py, which
runs the whole pipeline per size in fresh subprocesses and measures peak memory.
"""

from __future__ import annotations

import importlib

import cvp_rs
import numpy as np
import pytest
from data_paths import PAIRS
from scaling import load_inputs, make_inputs

# Every bench here reads the real models (data_checks.py fails them with one message without).
pytestmark = pytest.mark.needs_data

SERIES = "CesiumMan__SMPL_human_man.json"
SIZES = (5_000, 20_000, 50_000, 100_000, 200_000)
CASES = [(p, None) for p in PAIRS] + [(SERIES, n) for n in SIZES]
SMOOTHING_ITERATIONS = 3


def _id(case) -> str:
    pair, n = case
    return pair[: -len(".json")] + ("" if n is None else f"@{n // 1000}k")


def _rounds(case, small: int, large: int = 1) -> int:
    n = case[1] or 0
    return small if n <= 20_000 else max(large, 2) if n <= 50_000 else large


@pytest.fixture(scope="module", params=CASES, ids=_id)
def case(request, tmp_path_factory):
    """Inputs written to disk (refined target as OBJ, refined source arrays as .npz), loaded,
    and one whole transfer (its cross map and volume map feed the later stages)."""
    pair, n = request.param
    spec = make_inputs(pair, n, tmp_path_factory.mktemp(_id(request.param).replace("@", "_")))
    rig, mesh = load_inputs(spec["source"], spec["source_arrays"], spec["target"])
    pairs = cvp_rs.load_features(spec["features"], rig, mesh)
    tr = cvp_rs.transfer(rig, mesh, pairs)
    vm = tr.cross_map.map_points(rig.bind_positions)
    yield {"param": request.param, "spec": spec, "rig": rig, "mesh": mesh, "pairs": pairs, "tr": tr, "vm": vm}


def _info(benchmark, c) -> None:
    benchmark.extra_info.update(
        source_vertices=len(c["rig"].surface().main_positions),
        target_vertices=len(c["mesh"].surface().main_positions),
    )


@pytest.mark.benchmark(group="stage 1: load (load_rig + refined arrays + load_mesh)")
def test_load(benchmark, case):
    s = case["spec"]
    rig, mesh = benchmark.pedantic(
        load_inputs, (s["source"], s["source_arrays"], s["target"]), rounds=_rounds(case["param"], 5, 3)
    )
    _info(benchmark, case)
    assert len(rig.positions) == len(case["rig"].positions)
    assert len(mesh.positions) == len(case["mesh"].positions)


@pytest.mark.benchmark(group="stage 2: weld/repair (Surface of source + target)")
def test_prepare_surfaces(benchmark, case):
    rig, mesh = case["rig"], case["mesh"]

    def both():
        return (
            cvp_rs.Surface.from_arrays("s", rig.positions, rig.faces),
            cvp_rs.Surface.from_arrays("t", mesh.positions, mesh.faces),
        )

    s, t = benchmark.pedantic(both, rounds=_rounds(case["param"], 5, 3))
    _info(benchmark, case)
    assert s.genus == 0 and t.genus == 0


@pytest.mark.benchmark(group="stage 3: cross_parameterize")
def test_cross_parameterize(benchmark, case):
    cm = benchmark.pedantic(
        cvp_rs.cross_parameterize,
        (case["rig"], case["mesh"], case["pairs"]),
        rounds=_rounds(case["param"], 3),
    )
    _info(benchmark, case)
    benchmark.extra_info.update({f"{k}_s": v for k, v in cm.stats["times"].items()})
    print(f"\n{_id(case['param'])}: stages {cm.stats['times']}")
    assert cm.stats["flipped_triangles"] == [0, 0]


@pytest.mark.benchmark(group=f"stage 3b: cross_parameterize, migration sweeps={SMOOTHING_ITERATIONS}")
def test_cross_parameterize_smoothing(benchmark, case):
    cm = benchmark.pedantic(
        cvp_rs.cross_parameterize,
        (case["rig"], case["mesh"], case["pairs"]),
        {"migration_smoothing_sweeps": SMOOTHING_ITERATIONS},
        rounds=1,
    )
    _info(benchmark, case)
    benchmark.extra_info.update({f"{k}_s": v for k, v in cm.stats["times"].items()})
    benchmark.extra_info["reverted"] = [s["reverted"] for s in cm.stats["migration_smoothing"]]
    print(
        f"\n{_id(case['param'])}: smoothing {cm.stats['times']['smoothing']:.4f} s, {cm.stats['smoothing']}"
    )


@pytest.mark.benchmark(group="stage 4: MVC volume map (CrossMap.map_points of the joints)")
def test_volume_map(benchmark, case):
    rig, cm = case["rig"], case["tr"].cross_map
    vm = benchmark.pedantic(cm.map_points, (rig.bind_positions,), rounds=_rounds(case["param"], 5, 3))
    _info(benchmark, case)
    benchmark.extra_info["cage_faces"] = len(rig.surface().closed_faces)
    benchmark.extra_info["joints"] = rig.joint_count
    np.testing.assert_array_equal(vm.positions, case["vm"].positions)


@pytest.mark.benchmark(group="stage 5: weights+UV (transfer with the cross map and volume map given)")
def test_weights_uv(benchmark, case, monkeypatch):
    """`transfer` with its two maps replaced by the fixture's: similarity, weights, UVs, seams."""
    cm, vm = case["tr"].cross_map, case["vm"]
    monkeypatch.setattr(importlib.import_module("cvp_rs.transfer"), "cross_parameterize", lambda *a, **k: cm)
    monkeypatch.setattr(cvp_rs.CrossMap, "map_points", lambda self, *a, **k: vm)
    tr = benchmark.pedantic(
        cvp_rs.transfer, (case["rig"], case["mesh"], case["pairs"]), rounds=_rounds(case["param"], 5, 3)
    )
    _info(benchmark, case)
    benchmark.extra_info["weights_uv_s"] = tr.report["times"]["weights_uv"]
    benchmark.extra_info["uv_seam_vertices_split"] = tr.report["uv_seam_vertices_split"]
    np.testing.assert_array_equal(tr.weights, case["tr"].weights)


@pytest.mark.benchmark(group="stage 6: write (Transfer.save)")
def test_write(benchmark, case, tmp_path):
    out = tmp_path / "out.glb"
    benchmark.pedantic(case["tr"].save, (out,), rounds=_rounds(case["param"], 5, 3))
    _info(benchmark, case)
    benchmark.extra_info["bytes"] = out.stat().st_size
    assert out.stat().st_size > 0


@pytest.mark.benchmark(group="whole transfer (cvp_rs.transfer, objects given)")
def test_transfer_whole(benchmark, case):
    tr = benchmark.pedantic(
        cvp_rs.transfer, (case["rig"], case["mesh"], case["pairs"]), rounds=_rounds(case["param"], 3)
    )
    _info(benchmark, case)
    benchmark.extra_info.update({f"{k}_s": v for k, v in tr.report["times"].items()})
    print(f"\n{_id(case['param'])}: transfer {tr.report['times']}")
    assert len(tr.joints) == case["rig"].joint_count
