"""Cross-parameterization speed: the four test-data pairs and subdivided targets.

Run: python -m pytest benches/test_bench_cross.py --benchmark-enable --benchmark-group-by=group -s
The per-stage split (from CrossMap.stats["times"]) is printed for each case.
"""

from __future__ import annotations

import cvp_rs
import numpy as np
import pytest
from data_paths import PAIRS, pair_files
from mesh_ops import midpoint_subdivide

# Every bench here reads the real models (data_checks.py fails them with one message without).
pytestmark = pytest.mark.needs_data


@pytest.mark.benchmark(group="cross_parameterize: test-data pairs")
@pytest.mark.parametrize("name", PAIRS)
def test_cross_parameterize_pair(benchmark, name):
    s, t, f = pair_files(name)
    src, tgt = cvp_rs.load_rig(s), cvp_rs.load_mesh(t)
    pairs = cvp_rs.load_features(f, src, tgt)
    cm = benchmark.pedantic(cvp_rs.cross_parameterize, args=(src, tgt, pairs), rounds=5, iterations=1)
    print(f"\n{name}: {len(src.positions)}/{len(tgt.positions)} vertices, stages {cm.stats['times']}")


@pytest.mark.benchmark(group="cross_parameterize: CesiumMan -> subdivided SMPL")
@pytest.mark.parametrize("levels", [0, 1, 2, 3])
def test_cross_parameterize_scaling(benchmark, levels):
    s, t, f = pair_files("CesiumMan__SMPL_human_man.json")
    src, tgt = cvp_rs.load_rig(s), cvp_rs.load_mesh(t)
    pairs = cvp_rs.load_features(f, src, tgt)
    v, fc = tgt.positions, tgt.faces
    for _ in range(levels):
        v, fc = midpoint_subdivide(v, fc)
    big = cvp_rs.Mesh(f"smpl_x{4**levels}.obj", v, fc, np.zeros(len(v), int), ["s"])
    # Subdivision keeps the original vertices first, so the feature indices stay valid.
    fp = cvp_rs.FeaturePairs(
        pairs.path,
        pairs.names,
        pairs.source_vertex,
        pairs.target_vertex,
        pairs.source_main,
        big.surface().main_vertex_of_raw[pairs.target_vertex],
        pairs.source_snap_distance,
        pairs.target_snap_distance,
    )
    cm = benchmark.pedantic(
        cvp_rs.cross_parameterize, args=(src, big, fp), rounds=2 if levels < 3 else 1, iterations=1
    )
    print(f"\nSMPL x{4**levels}: {len(v)} target vertices, stages {cm.stats['times']}")
