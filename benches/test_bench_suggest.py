"""Automatic feature pairs (issue 16): ``cvp_rs.suggest_features`` per pair, against loading and
preparing the same two meshes in the same run (the baseline every transfer pays anyway).

Run: python -m pytest benches/test_bench_suggest.py --benchmark-enable --benchmark-group-by=group
Goal: ≤ 0.3 s for a paper-size pair (CesiumMan → SMPL: 2338 / 6890 vertices) on 2 cores.
"""

from __future__ import annotations

import cvp_rs
import pytest
from data_paths import SOURCES, TARGETS

pytestmark = pytest.mark.needs_data
PAIRS = [
    ("CesiumMan.glb", "SMPL_human_man.obj"),
    ("Quaternius_Husky.glb", "koala_low_resolution.obj"),
    ("Fox.glb", "cat-low-resolution.obj"),
]


def _loaded(source: str, target: str):
    rig, mesh = cvp_rs.load_rig(SOURCES / source), cvp_rs.load_mesh(TARGETS / target)
    rig.surface(), mesh.surface()
    return rig, mesh


@pytest.mark.parametrize("source,target", PAIRS)
def test_bench_suggest(benchmark, source, target):
    rig, mesh = _loaded(source, target)
    benchmark.group = "suggest_features (surfaces prepared)"
    fp = benchmark(cvp_rs.suggest_features, rig, mesh)
    benchmark.extra_info["pairs"] = len(fp)


@pytest.mark.parametrize("source,target", PAIRS)
def test_bench_load_and_prepare_baseline(benchmark, source, target):
    benchmark.group = "baseline: load and prepare both meshes"
    benchmark(_loaded, source, target)
