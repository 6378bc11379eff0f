"""The envelope of a pieced character (issue 19), against building the prepared surface of the same
file in the same run (the baseline every transfer pays anyway).

Run: python -m pytest benches/test_bench_envelope.py --benchmark-enable --benchmark-group-by=group
"""

from __future__ import annotations

import cvp_rs
import numpy as np
import pytest
from cvp_rs import _core
from cvp_rs.envelope import envelope_of
from data_paths import SOURCES

pytestmark = pytest.mark.needs_data
PIECED = ["GDQuest_mannequiny-0.3.0.glb", "RobotExpressive.glb"]


@pytest.mark.parametrize("name", PIECED)
def test_bench_build_envelope(benchmark, name):
    rig = cvp_rs.load_rig(SOURCES / name)
    keep = rig.surface().component_of_face >= 0
    p = np.ascontiguousarray(rig.positions, dtype=np.float64)
    f = np.ascontiguousarray(rig.faces[keep], dtype=np.int64)
    benchmark.group = "envelope: core build (96 voxels, closing 1)"
    env = benchmark(_core.build_envelope, p, f)
    benchmark.extra_info["vertices"] = int(len(env["positions"]))


@pytest.mark.parametrize("name", PIECED)
def test_bench_envelope_stand_in(benchmark, name):
    """The whole stand-in: envelope, closest points, weights and UVs carried over."""
    rig = cvp_rs.load_rig(SOURCES / name)
    benchmark.group = "envelope: stand-in rig (build + attributes)"
    out = benchmark(envelope_of, rig)
    benchmark.extra_info["vertices"] = int(len(out.positions))


@pytest.mark.parametrize("name", PIECED)
def test_bench_prepare_surface_baseline(benchmark, name):
    rig = cvp_rs.load_rig(SOURCES / name)
    benchmark.group = "envelope: baseline, prepared surface of the same file"
    benchmark(cvp_rs.surface.Surface.from_arrays, name, rig.positions, rig.faces)
