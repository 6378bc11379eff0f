"""`cvp-rs batch` on six targets (issue 18), pool start to summary written, next to the same six
transfers in a loop in one process (the baseline: no pool, no process start).

Run: python -m pytest benches/test_bench_batch.py --benchmark-enable --benchmark-group-by=group -s
The 50-target runs at 1 and 2 workers, Dask and the empty-task overhead: benches/batch.py.
"""

from __future__ import annotations

import csv

import cvp_rs
import pytest
from batch_targets import SOURCE, make_targets

pytestmark = pytest.mark.needs_data
GROUP = "six targets, Fox onto the static Husky remeshed and warped"


@pytest.fixture(scope="module")
def six(tmp_path_factory):
    folder = tmp_path_factory.mktemp("six")
    pairs = make_targets(folder, 6)
    m = folder / "manifest.csv"
    with m.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["target", "features"])
        w.writerows([(o.name, f.name) for o, f in pairs])
    return pairs, m


@pytest.mark.benchmark(group=GROUP)
def test_baseline_transfers_in_a_loop(benchmark, six, tmp_path):
    pairs, _ = six

    def run() -> None:
        rig = cvp_rs.load_rig(SOURCE)
        for obj, feats in pairs:
            cvp_rs.transfer(rig, obj, feats).save(tmp_path / f"{obj.stem}.glb")

    benchmark.pedantic(run, rounds=3, iterations=1)


@pytest.mark.benchmark(group=GROUP)
@pytest.mark.parametrize("jobs", [1, 2])
def test_batch_local_engine(benchmark, six, tmp_path, jobs):
    _, manifest = six

    def run() -> None:
        assert cvp_rs.batch(SOURCE, manifest, tmp_path / "out", jobs=jobs).ok

    benchmark.pedantic(run, rounds=3, iterations=1)
