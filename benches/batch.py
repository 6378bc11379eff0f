"""Crowd batches (issue 18): targets per minute and memory per worker, local pool and Dask.

50 targets (the static Husky remeshed and warped as the quality benchmark builds its targets,
each moved by a random similarity: tests/batch_targets.py) get the Fox's rig, at 1 and 2
workers, with the local process pool and with Dask (a LocalCluster of single-threaded worker
processes). Baselines in the same run: one `cvp-rs transfer` process per target, run one after
the other (what a user did before `batch`), and the same transfers in one Python process
(`cvp_rs.transfer` in a loop: no process start, no pool).

Measured per run: wall time from the call to the summary written (the pool's or cluster's start
included), targets per minute, peak RSS of each worker process (psutil, sampled every 50 ms),
and every output's bytes against the single transfers (all must be identical). The engines'
overhead per task: 2000 empty tasks (cvp_rs.batch.noop) through the local pool and through
Dask, over 2 workers, minus nothing (the time per task is the overhead).

Run: ``python benches/batch.py [--targets 50] [--out benches/results/batch.md]``; needs
``pip install ".[bench]"`` (fast-simplification, dask[distributed], psutil).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import cvp_rs
import psutil

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from batch_targets import SOURCE, make_targets  # noqa: E402
from data_paths import require_data  # noqa: E402

EMPTY_TASKS = 2000


class RssSampler:
    """Peak RSS of every descendant process of this one, sampled in a thread."""

    def __init__(self, period: float = 0.05):
        self.period = period
        self.peak: dict[int, int] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        me = psutil.Process()
        while not self._stop.is_set():
            for p in me.children(recursive=True):
                try:
                    rss = p.memory_info().rss
                except psutil.Error:
                    continue
                self.peak[p.pid] = max(self.peak.get(p.pid, 0), rss)
            self._stop.wait(self.period)

    def __enter__(self) -> RssSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def _manifest(folder: Path, pairs: list[tuple[Path, Path]]) -> Path:
    m = folder / "manifest.csv"
    with m.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["target", "features"])
        for obj, feats in pairs:
            w.writerow([obj.name, feats.name])
    return m


def run_engine(engine: str, jobs: int, manifest: Path, out: Path, want: dict[str, bytes]) -> dict:
    with RssSampler() as rss:
        t = time.perf_counter()
        res = cvp_rs.batch(SOURCE, manifest, out, jobs=jobs, engine=engine)  # type: ignore[arg-type]
        wall = time.perf_counter() - t
    pids = {int(r["worker"].rsplit(":", 1)[1]) for r in res.items if r["worker"]}
    peaks = [rss.peak[p] for p in pids if p in rss.peak]
    same = all((out / f"{n}.glb").read_bytes() == b for n, b in want.items())
    own = [r["peak_rss_mb"] for r in res.items if r["peak_rss_mb"] is not None]
    return {
        "engine": engine,
        "workers": jobs,
        "targets": len(res.items),
        "failed": len(res.failed),
        "wall_s": wall,
        "targets_per_min": 60 * len(res.items) / wall,
        "task_s_mean": sum(r["time_s"] for r in res.items) / len(res.items),
        "peak_rss_mb_max": max(peaks) / 2**20 if peaks else float("nan"),
        "peak_rss_mb_min": min(peaks) / 2**20 if peaks else float("nan"),
        "worker_processes": len(pids),
        # As the workers report it (getrusage's ru_maxrss after each target): exact, not sampled.
        "worker_peak_rss_mb": max(own) if own else float("nan"),
        "identical_to_single_runs": same,
    }


def empty_task_overhead(engine: str, jobs: int) -> dict:
    from cvp_rs.batch import WorkItem, _run_dask, _run_local, noop

    items = [WorkItem(i, f"t{i}", "", "", "", {}, "") for i in range(EMPTY_TASKS)]
    t = time.perf_counter()
    if engine == "local":
        stream = _run_local(items, jobs, fn=noop)
    else:
        stream = _run_dask(items, jobs, None, {}, fn=noop)
    first = None
    n = 0
    for _ in stream:
        n += 1
        if first is None:
            first = time.perf_counter()  # the pool or cluster is up once the first comes back
    end = time.perf_counter()
    assert n == EMPTY_TASKS and first is not None
    return {
        "engine": engine,
        "workers": jobs,
        "tasks": n,
        "startup_s": first - t,
        "per_task_ms": 1000 * (end - first) / (n - 1),
    }


def baseline_cli(pairs: list[tuple[Path, Path]], out: Path, want: dict[str, bytes]) -> dict:
    env = dict(os.environ)  # the CLI imports cvp_rs as this process does
    t = time.perf_counter()
    same = True
    for obj, feats in pairs:
        o = out / f"{obj.stem}.glb"
        cmd = [sys.executable, "-m", "cvp_rs", "transfer", str(SOURCE), str(obj), "--features", str(feats)]
        subprocess.run([*cmd, "-o", str(o), "--quiet"], check=True, env=env)
        same &= o.read_bytes() == want[obj.stem]
    wall = time.perf_counter() - t
    return {
        "engine": "one `cvp-rs transfer` process per target",
        "workers": 1,
        "targets": len(pairs),
        "wall_s": wall,
        "targets_per_min": 60 * len(pairs) / wall,
        "identical_to_single_runs": same,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--targets", type=int, default=50)
    ap.add_argument("--cli-targets", type=int, default=10, help="targets for the one-process-each baseline")
    ap.add_argument(
        "--repeat", type=int, default=3, help="runs per engine and worker count (the best is shown)"
    )
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "batch.md"))
    args = ap.parse_args(argv)
    require_data()
    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "targets"
        folder.mkdir()
        t = time.perf_counter()
        pairs = make_targets(folder, args.targets)
        print(f"{len(pairs)} targets made in {time.perf_counter() - t:.1f} s", flush=True)
        manifest = _manifest(folder, pairs)
        # Baseline 1: the same transfers in this one process (also the reference bytes).
        want = {}
        t = time.perf_counter()
        rig = cvp_rs.load_rig(SOURCE)
        for obj, feats in pairs:
            want[obj.stem] = (
                cvp_rs.transfer(rig, obj, feats).save(Path(tmp) / f"ref_{obj.stem}.glb").read_bytes()
            )
        wall = time.perf_counter() - t
        serial = {
            "engine": "cvp_rs.transfer in a loop, one process",
            "workers": 1,
            "targets": len(pairs),
            "wall_s": wall,
            "targets_per_min": 60 * len(pairs) / wall,
        }
        print(serial, flush=True)
        cli_out = Path(tmp) / "cli"
        cli_out.mkdir()
        cli = baseline_cli(pairs[: args.cli_targets], cli_out, want)
        print(cli, flush=True)
        for engine in ("local", "dask"):
            for jobs in (1, 2):
                runs = []
                for k in range(args.repeat):
                    runs.append(run_engine(engine, jobs, manifest, Path(tmp) / f"{engine}{jobs}_{k}", want))
                    print(runs[-1], flush=True)
                best = min(runs, key=lambda r: r["wall_s"])
                best["wall_s_all"] = [r["wall_s"] for r in runs]
                best["identical_to_single_runs"] = all(r["identical_to_single_runs"] for r in runs)
                best["worker_peak_rss_mb"] = max(r["worker_peak_rss_mb"] for r in runs)
                rows.append(best)
        overhead = [empty_task_overhead(e, 2) for e in ("local", "dask")]
        for o in overhead:
            print(o, flush=True)
    load = os.getloadavg()
    estimate = _estimate(rows, overhead)
    doc = {
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "cpu_count": os.cpu_count(),
        "load_average": load,
        "baselines": [serial, cli],
        "runs": rows,
        "empty_tasks": overhead,
        "estimate_10000_on_100": estimate,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(doc, indent=1))
    out.write_text(markdown(doc))
    print(markdown(doc))
    return 0


def _estimate(rows: list[dict], overhead: list[dict]) -> dict:
    """10,000 targets on 100 workers, from the measured numbers (how: in the text)."""
    d1 = next(r for r in rows if r["engine"] == "dask" and r["workers"] == 1)
    d2 = next(r for r in rows if r["engine"] == "dask" and r["workers"] == 2)
    dask_over = next(o for o in overhead if o["engine"] == "dask")
    # One worker's time per target on one core, process and cluster start excluded: the times the
    # workers measured themselves in the 2-worker run (one Rust thread each, both cores busy),
    # plus the scheduler's overhead per task.
    task = d2["task_s_mean"] + dask_over["per_task_ms"] / 1000
    per_worker = 10_000 / 100
    # The scheduler hands out tasks one after the other: 10,000 × its overhead per task at most,
    # overlapping the work; the work itself: 100 rounds of one target per worker.
    work = per_worker * task
    scheduler = 10_000 * dask_over["per_task_ms"] / 1000
    # Startup: the cluster's start (the 1-worker run's wall time minus its 50 tasks' work).
    startup = max(0.0, d1["wall_s"] - d1["targets"] * d1["task_s_mean"])
    return {
        "task_s": task,
        "work_s": work,
        "scheduler_s": scheduler,
        "startup_s": startup,
        "total_s": startup + max(work, scheduler),
        "two_worker_efficiency": d1["wall_s"] / (2 * d2["wall_s"]),
    }


def markdown(doc: dict) -> str:
    lines = [
        f"# Crowd batches (generated by benches/batch.py, {doc['date']})",
        "",
        f"cvp-rs {cvp_rs.__version__}; {doc['cpu_count']} cores; load average "
        f"{', '.join(f'{x:.1f}' for x in doc['load_average'])} at the end. Source Fox.glb (24 joints, "
        "3 clips); targets: the static Husky remeshed and warped (tests/batch_targets.py).",
        "",
        "| engine | workers | targets | wall (best of the runs) | targets/min "
        "| per target (worker's own time) "
        "| peak RSS per worker | bytes = single runs |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for b in doc["baselines"]:
        same = b.get("identical_to_single_runs")
        lines.append(
            f"| baseline: {b['engine']} | 1 | {b['targets']} | {b['wall_s']:.1f} s "
            f"| {b['targets_per_min']:.0f} | — | — | "
            f"{'yes' if same else 'reference' if same is None else 'NO'} |"
        )
    for r in doc["runs"]:
        lines.append(
            f"| `--engine {r['engine']}` | {r['workers']} | {r['targets']} ({r['failed']} failed) "
            f"| {r['wall_s']:.1f} s (of {', '.join(f'{w:.1f}' for w in r['wall_s_all'])}) | "
            f"{r['targets_per_min']:.0f} | {1000 * r['task_s_mean']:.0f} ms | "
            f"{r['worker_peak_rss_mb']:.0f} MB ({r['worker_processes']} processes; sampled "
            f"{r['peak_rss_mb_min']:.0f}–{r['peak_rss_mb_max']:.0f} MB) | "
            f"{'yes' if r['identical_to_single_runs'] else 'NO'} |"
        )
    lines += [
        "",
        f"Empty tasks ({EMPTY_TASKS}, 2 workers; `cvp_rs.batch.noop`): the engine's overhead per "
        "task (after the first result), and its start.",
        "",
        "| engine | start (first result back) | overhead per task |",
        "|---|---|---|",
    ]
    for o in doc["empty_tasks"]:
        lines.append(f"| {o['engine']} | {o['startup_s']:.2f} s | {o['per_task_ms']:.3f} ms |")
    e = doc["estimate_10000_on_100"]
    lines += [
        "",
        "**10,000 targets on 100 workers (on paper)**, from the numbers above: each worker runs "
        f"100 targets at {1000 * e['task_s']:.0f} ms each (the 2-worker Dask run's mean time per "
        "target, one core and one Rust thread per worker, plus the overhead per empty task) = "
        f"{e['work_s']:.0f} s of work; the scheduler hands out the 10,000 tasks one after the other, "
        f"10,000 × its overhead per empty task = {e['scheduler_s']:.0f} s, overlapping the work; the "
        f"cluster's start as measured here, {e['startup_s']:.1f} s. Total ≈ start + the larger of the "
        f"two = **{e['total_s']:.0f} s** (≈ {e['total_s'] / 60:.1f} min; "
        + ("the scheduler is the bound" if e["scheduler_s"] > e["work_s"] else "the work is the bound")
        + "), if the 100 workers have a core each and the shared file system keeps up (10,000 × "
        "~300 KB written). The overhead per task was measured with the scheduler sharing these two "
        "cores with the workers and other jobs; two workers ran at "
        f"{100 * e['two_worker_efficiency']:.0f} % of twice one worker's rate here.",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
