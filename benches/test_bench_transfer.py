"""End to end `cvp-rs transfer` (process start to file written) for every test-data pair (issue 5).

Run: python -m pytest benches/test_bench_transfer.py --benchmark-enable --benchmark-group-by=group -s

The baseline in the same run is the fixed cost of any such command: a Python process that
starts, imports cvp_rs and exits. The paper (Chang et al., Table 1) needed 30 s – 5 min per pair.
"""

from __future__ import annotations

import subprocess
import sys

import pytest
from data_paths import PAIRS, pair_files


def _run(args: list[str]) -> None:
    r = subprocess.run(args, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]


@pytest.mark.benchmark(group="cvp-rs transfer, process start to file written")
def test_baseline_process_start_and_import(benchmark):
    benchmark.pedantic(_run, args=([sys.executable, "-c", "import cvp_rs"],), rounds=5, iterations=1)


#: The rest-pose choices on the paper-size pair: the correction off is the baseline (issue 25:
#: the correction may cost ≤ 10 ms end to end); the second pass is the price of --refine-pose.
REST_FLAGS = {
    "no-rest-correction": ["--no-rest-correction"],
    "default": [],
    "normalize-pose": ["--normalize-pose"],
    "refine-pose": ["--refine-pose", "always"],
}


@pytest.mark.benchmark(group="cvp-rs transfer CesiumMan -> SMPL, rest-pose choices")
@pytest.mark.parametrize("flags", REST_FLAGS, ids=list(REST_FLAGS))
@pytest.mark.needs_data
def test_transfer_rest_pose_choices(benchmark, tmp_path, flags):
    s, t, f = pair_files("CesiumMan__SMPL_human_man.json")
    out = tmp_path / "out.glb"
    cmd = [sys.executable, "-m", "cvp_rs", "transfer", str(s), str(t), "--features", str(f), "-o", str(out)]
    benchmark.pedantic(_run, args=([*cmd, "--quiet", *REST_FLAGS[flags]],), rounds=7, iterations=1)
    assert out.stat().st_size > 0


@pytest.mark.benchmark(group="cvp-rs transfer, process start to file written")
@pytest.mark.parametrize("name", PAIRS)
@pytest.mark.needs_data
def test_transfer_command(benchmark, tmp_path, name):
    s, t, f = pair_files(name)
    out = tmp_path / "out.glb"
    cmd = [
        sys.executable,
        "-m",
        "cvp_rs",
        "transfer",
        str(s),
        str(t),
        "--features",
        str(f),
        "-o",
        str(out),
        "--quiet",
    ]
    benchmark.pedantic(_run, args=(cmd,), rounds=5, iterations=1)
    assert out.stat().st_size > 0
