"""Registration speed (cvp_core::register) on Knight -> SMPL (8 pairs) and Fox -> Husky (6 pairs),
next to a baseline in the same run: the registration's own first stage alone (the thin-plate-spline
warp plus one stiff solve), so the ratio is what the annealed non-rigid ICP costs on top of it.

Run: python -m pytest benches/test_bench_register.py --benchmark-enable --benchmark-group-by=group -s
The issue's budget: ≤ 0.15 s per pair on 2 cores for the full registration.
"""

from __future__ import annotations

import time

import cvp_rs
import pytest
from data_paths import pair_files

pytestmark = pytest.mark.needs_data

KNIGHT8 = ["head_top", "l_hand", "r_hand", "l_elbow", "r_elbow", "l_knee", "r_knee", "belly"]
FOX6 = ["nose", "tail_tip", "l_front_paw", "r_front_paw", "l_hind_paw", "r_hind_paw"]
CASES = [
    ("Quaternius_KnightCharacter__SMPL_human_man.json", KNIGHT8),
    ("Fox__Quaternius_Husky_static.json", FOX6),
]


def _load(name):
    s, t, f = pair_files(name)
    src, tgt = cvp_rs.load_rig(s), cvp_rs.load_mesh(t)
    fp = cvp_rs.load_features(f, src, tgt)
    src.surface(), tgt.surface()  # prepared once, outside the timings
    return src, tgt, fp


def _best(fn, rounds=5):
    times = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


@pytest.mark.benchmark(group="register: test-data pairs, few features")
@pytest.mark.parametrize(("name", "names"), CASES)
def test_register_pair(benchmark, name, names):
    src, tgt, fp = _load(name)
    kw = {"names": names}
    r = benchmark.pedantic(cvp_rs.register, args=(src, tgt, fp), kwargs=kw, rounds=5, iterations=1)
    full = _best(lambda: cvp_rs.register(src, tgt, fp, names=names))
    warp = _best(lambda: cvp_rs.register(src, tgt, fp, names=names, stiffness=[100.0], steps_per_stage=1))
    ns, nt = len(src.surface().main_positions), len(tgt.surface().main_positions)
    print(
        f"\n{name}: {ns} -> {nt} main vertices, {r.stats['steps']} steps: {full * 1e3:.1f} ms; "
        f"warp + one solve {warp * 1e3:.1f} ms; ratio {full / warp:.1f}x"
    )
