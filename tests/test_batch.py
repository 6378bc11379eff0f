"""`cvp-rs batch` / cvp_rs.batch (issue 18): one source onto many targets, locally and on Dask.

Six real targets (the static Husky copied, remeshed and warped as the quality benchmark builds its
targets, each moved by a random similarity: tests/batch_targets.py) get the Fox's rig. Every
engine must give the bytes of six single transfers; broken targets fail alone; a worker killed
under a target has the target rerun; --resume after a killed run redoes only what is missing.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import cvp_rs
import pytest
from batch_targets import SOURCE, make_targets
from cvp_rs.batch import CRASH_ENV, read_manifest, sidecar_path
from cvp_rs.cli import main

pytestmark = pytest.mark.needs_data

# Subprocesses (the CLI, dask's scheduler and workers) import cvp_rs as this process does.
PYTHON_ENV = dict(os.environ)


@pytest.fixture(scope="module")
def crowd(tmp_path_factory):
    """The six targets, a CSV manifest over them, and the bytes of a single transfer of each."""
    folder = tmp_path_factory.mktemp("targets")
    pairs = make_targets(folder, 6)
    manifest = folder / "manifest.csv"
    with manifest.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["name", "target", "features"])
        for obj, feats in pairs:
            w.writerow([obj.stem, obj.name, feats.name])
    singles = {}
    for obj, feats in pairs:
        out = folder / "single" / f"{obj.stem}.glb"
        out.parent.mkdir(exist_ok=True)
        singles[obj.stem] = cvp_rs.transfer(SOURCE, obj, feats).save(out).read_bytes()
    return folder, manifest, pairs, singles


def _outputs(out: Path, names) -> dict[str, bytes]:
    return {n: (out / f"{n}.glb").read_bytes() for n in names}


def _check_summary(res, out: Path, count: int) -> None:
    doc = json.loads((out / "summary.json").read_text())
    assert doc["targets"] == count and doc["failed"] == 0
    rows = list(csv.DictReader((out / "summary.csv").open()))
    assert [r["name"] for r in rows] == [r["name"] for r in res.items]
    for r in rows:
        assert r["status"] in ("ok", "resumed") and r["error"] == ""
        assert float(r["time_s"]) > 0 and int(r["joints_outside"]) >= 0 and int(r["loose_triangles"]) >= 0


def test_local_engine_two_workers_gives_the_bytes_of_single_runs(crowd, tmp_path):
    folder, manifest, _, singles = crowd
    res = cvp_rs.batch(SOURCE, manifest, tmp_path / "out", jobs=2, engine="local", preview=True)
    assert res.ok and [r["status"] for r in res.items] == ["ok"] * 6
    assert _outputs(tmp_path / "out", singles) == singles
    # Two worker processes did the work, none of it in this process.
    workers = {r["worker"] for r in res.items}
    assert 1 <= len(workers) <= 2 and f"{socket.gethostname()}:{os.getpid()}" not in workers
    # Each worker loaded the source once, for its first target.
    assert sorted(w for r in res.items if r["source_loaded"] for w in [r["worker"]]) == sorted(workers)
    _check_summary(res, tmp_path / "out", 6)
    for n in singles:
        side = json.loads(sidecar_path(tmp_path / "out" / f"{n}.glb").read_text())
        assert side["report"]["target"].endswith(f"{n}.obj") and len(side["input_hash"]) == 64
    assert res.contact_sheets == [tmp_path / "out" / "contact_sheet.png"]
    png = (tmp_path / "out" / "contact_sheet.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20000
    assert not list(folder.glob("*.glb")), "inputs untouched: nothing written beside the targets"


def test_dask_local_cluster_gives_the_same_bytes(crowd, tmp_path):
    _, manifest, _, singles = crowd
    res = cvp_rs.batch(SOURCE, manifest, tmp_path / "out", jobs=2, engine="dask")
    assert res.ok and res.workers == 2
    loads = [r["worker"] for r in res.items if r["source_loaded"]]
    assert sorted(loads) == sorted({r["worker"] for r in res.items}), "the source once per worker"
    assert _outputs(tmp_path / "out", singles) == singles
    _check_summary(res, tmp_path / "out", 6)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def dask_cluster(tmp_path):
    """A real `dask scheduler` and two `dask worker` processes on localhost, shut down after."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs: list[subprocess.Popen] = []
    logs = []

    def start(*args: str) -> None:
        log = (tmp_path / f"dask{len(procs)}.log").open("w")
        logs.append(log)
        procs.append(
            subprocess.Popen(
                [sys.executable, "-m", "dask", *args],  # the `dask scheduler` / `dask worker` CLI
                stdout=log,
                stderr=subprocess.STDOUT,
                env=PYTHON_ENV,
                start_new_session=True,
            )
        )

    try:
        start("scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard")
        for _ in range(2):
            start("worker", address, "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1")
        from dask.distributed import Client

        with Client(address, timeout="60s") as c:
            c.wait_for_workers(2, timeout=60)
        yield address, procs
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
        for log in logs:
            log.close()


def test_dask_real_scheduler_and_two_workers_give_the_same_bytes(crowd, tmp_path, dask_cluster):
    address, procs = dask_cluster
    _, manifest, _, singles = crowd
    res = cvp_rs.batch(SOURCE, manifest, tmp_path / "out", engine="dask", scheduler=address)
    assert res.ok and res.workers == 2
    assert _outputs(tmp_path / "out", singles) == singles
    # Run by the worker processes the test started (their pids), not here.
    worker_pids = {int(r["worker"].rsplit(":", 1)[1]) for r in res.items}
    assert os.getpid() not in worker_pids and all(p.poll() is None for p in procs)


def test_broken_targets_fail_alone_and_the_cli_says_which(crowd, tmp_path, capsys):
    folder, _, pairs, singles = crowd
    (obj0, f0), (obj1, _f1) = pairs[0], pairs[1]
    bad = tmp_path / "bad.json"
    bad.write_text(
        json.dumps({"format": "cvp-features/1", "pairs": [{"name": "a", "source": 0, "target": 1}]})
    )
    manifest = tmp_path / "m.json"
    manifest.write_text(
        json.dumps(
            {
                "format": "cvp-batch/1",
                "targets": [
                    {"target": str(obj0), "features": str(f0)},
                    {"target": str(obj1), "features": str(bad), "name": "bad_features"},
                    {"target": str(tmp_path / "nowhere.obj"), "features": str(f0), "name": "missing_file"},
                    {"target": str(obj1), "features": "suggest", "name": "suggested"},
                ],
            }
        )
    )
    argv = ["batch", str(SOURCE), "--targets", str(manifest), "-o", str(tmp_path / "out"), "--jobs", "2"]
    code = main([*argv, "--preview"])  # the contact sheet draws the failed ones as empty tiles
    err = capsys.readouterr().err
    assert code == 1
    doc = json.loads((tmp_path / "out" / "summary.json").read_text())
    status = {r["name"]: r for r in doc["items"]}
    assert [
        status[n]["status"] for n in ("husky_00_identity", "bad_features", "missing_file", "suggested")
    ] == [
        "ok",
        "failed",
        "failed",
        "ok",
    ]
    for name, words in (("bad_features", ("bad.json", "4")), ("missing_file", ("nowhere.obj",))):
        msg = status[name]["error"]
        assert "\n" not in msg and "Traceback" not in msg and all(w in msg for w in words), msg
        assert f"failed: {name}: {msg}" in err
        assert not (tmp_path / "out" / f"{name}.glb").exists()
    assert (tmp_path / "out" / "husky_00_identity.glb").read_bytes() == singles["husky_00_identity"]
    assert (tmp_path / "out" / "contact_sheet.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # "suggest": the pairs found automatically, then completed, as transfer does with them.
    rig, mesh = cvp_rs.load_rig(SOURCE), cvp_rs.load_mesh(obj1)
    want = (
        cvp_rs.transfer(rig, mesh, cvp_rs.suggest_features(rig, mesh)).save(tmp_path / "s.glb").read_bytes()
    )
    assert (tmp_path / "out" / "suggested.glb").read_bytes() == want


@pytest.mark.parametrize("engine", ["local", "dask"])
def test_a_worker_killed_mid_run_has_its_target_rerun(crowd, tmp_path, monkeypatch, engine):
    _, manifest, _, singles = crowd
    marker = tmp_path / "crashed"
    victim = "husky_02_belly_remeshed"
    monkeypatch.setenv(CRASH_ENV, f"{victim}={marker}")  # inherited by the spawned workers
    res = cvp_rs.batch(SOURCE, manifest, tmp_path / "out", jobs=2, engine=engine)
    assert marker.exists(), "the hook did kill a worker"
    assert res.ok, [r["error"] for r in res.failed]
    assert _outputs(tmp_path / "out", singles) == singles
    if engine == "local":
        attempts = {r["name"]: r["attempts"] for r in res.items}
        assert attempts.pop(victim) == 2 and set(attempts.values()) == {1}
        # The worker that died is not the one that finished the rerun.
        assert res.items[2]["worker"].rsplit(":", 1)[1] != marker.read_text().rsplit(":", 1)[1]


@pytest.mark.parametrize("engine", ["local", "dask"])
def test_a_target_that_always_kills_its_worker_fails_alone(crowd, tmp_path, monkeypatch, engine):
    _, manifest, pairs, singles = crowd
    victim = "husky_01_limbs_longer"
    monkeypatch.setenv(CRASH_ENV, f"{victim}=always")
    res = cvp_rs.batch(SOURCE, manifest, tmp_path / "out", jobs=2, engine=engine)
    failed = {r["name"]: r for r in res.failed}
    assert list(failed) == [victim]
    if engine == "local":
        assert failed[victim]["attempts"] == 3 and "worker died" in failed[victim]["error"]
    else:  # the scheduler gives up after its allowed-failures: KilledWorker
        assert "KilledWorker" in failed[victim]["error"]
    others = {n: b for n, b in singles.items() if n != victim}
    assert _outputs(tmp_path / "out", others) == others


def test_resume_after_a_killed_run_redoes_only_what_is_missing(crowd, tmp_path):
    _, manifest, _, singles = crowd
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "cvp_rs", "batch", str(SOURCE), "--targets", str(manifest), "-o", str(out)]
    p = subprocess.Popen(
        [*cmd, "--jobs", "1", "--quiet"], env=PYTHON_ENV, start_new_session=True, stderr=subprocess.PIPE
    )
    try:
        deadline = time.monotonic() + 120
        while (
            len(list(out.glob("*" + ".batch.json"))) < 2 and time.monotonic() < deadline and p.poll() is None
        ):
            time.sleep(0.02)
    finally:
        os.killpg(p.pid, signal.SIGKILL)  # the whole run, its worker too
        p.wait()
    done = sorted(q.name[: -len(".batch.json")] for q in out.glob("*.batch.json"))
    assert 2 <= len(done) < 6, done
    assert not (out / "summary.json").exists()
    before = {n: (out / f"{n}.glb").stat().st_mtime_ns for n in done}
    for n in done:
        assert (out / f"{n}.glb").read_bytes() == singles[n]
    res = cvp_rs.batch(SOURCE, manifest, out, jobs=2, resume=True)
    status = {r["name"]: r["status"] for r in res.items}
    assert {n for n, s in status.items() if s == "resumed"} == set(done)
    assert {n for n, s in status.items() if s == "ok"} == set(singles) - set(done)
    assert _outputs(out, singles) == singles
    assert {n: (out / f"{n}.glb").stat().st_mtime_ns for n in done} == before  # not rewritten
    assert not [q.name for q in out.iterdir() if q.name.endswith(".tmp")], "no half file left"
    _check_summary(res, out, 6)
    # A changed option or input file changes the hash: only that target runs again.
    rows = list(csv.DictReader(manifest.open()))
    changed = tmp_path / "changed.csv"
    with changed.open("w", newline="") as fh:
        w = csv.DictWriter(fh, ["name", "target", "features", "max_influences"])
        w.writeheader()
        for i, r in enumerate(rows):
            r = {
                **r,
                "target": str(manifest.parent / r["target"]),
                "features": str(manifest.parent / r["features"]),
            }
            w.writerow({**r, "max_influences": 8 if i == 3 else ""})
    again = cvp_rs.batch(SOURCE, changed, out, jobs=1, resume=True)
    assert [r["status"] for r in again.items] == ["resumed"] * 3 + ["ok"] + ["resumed"] * 2
    # A replaced output (not the bytes the sidecar recorded) is redone too.
    (out / "husky_00_identity.glb").write_bytes(b"not a glb")
    third = cvp_rs.batch(SOURCE, changed, out, jobs=1, resume=True)
    assert [r["status"] for r in third.items] == ["ok"] + ["resumed"] * 5
    assert (out / "husky_00_identity.glb").read_bytes() == singles["husky_00_identity"]
    # A target that now fails leaves no output of an earlier run behind.
    broken = tmp_path / "broken.csv"
    broken.write_text(changed.read_text().replace(rows[1]["features"], "nowhere.json"))
    fourth = cvp_rs.batch(SOURCE, broken, out, jobs=1, resume=True)
    assert [r["status"] for r in fourth.items] == ["resumed", "failed"] + ["resumed"] * 4
    assert "nowhere.json" in fourth.items[1]["error"]
    assert (
        not (out / f"{rows[1]['name']}.glb").exists()
        and not sidecar_path(out / f"{rows[1]['name']}.glb").exists()
    )


def test_manifest_formats_agree(crowd, tmp_path):
    folder, manifest, pairs, _ = crowd
    from_csv = read_manifest(manifest)
    as_json = tmp_path / "m.json"
    as_json.write_text(
        json.dumps([{"target": str(o), "features": str(f), "complete": True} for o, f in pairs])
    )
    from_json = read_manifest(as_json)
    from_folder = read_manifest(folder)
    assert from_csv == from_json == from_folder
    assert [e[0] for e in from_csv] == [o.stem for o, _ in pairs]
    with_defaults = tmp_path / "d.json"
    with_defaults.write_text(
        json.dumps(
            {
                "format": "cvp-batch/1",
                "defaults": {"features": "suggest", "max_influences": 8, "clips": ["Walk"]},
                "targets": [str(pairs[0][0]), {"target": str(pairs[1][0]), "max_influences": 4}],
            }
        )
    )
    csv_opts = tmp_path / "o.csv"
    csv_opts.write_text(f"target,features,clips,complete,kind\n{pairs[0][0]},suggest,Walk;Run,no,quadruped\n")
    ((_, _, feats, opts),) = read_manifest(csv_opts)
    assert feats == "suggest" and (opts["clips"], opts["complete"], opts["kind"]) == (
        ["Walk", "Run"],
        False,
        "quadruped",
    )
    (a, b) = read_manifest(with_defaults)
    assert a[2] == b[2] == "suggest"
    assert (a[3]["max_influences"], b[3]["max_influences"], a[3]["clips"]) == (8, 4, ["Walk"])


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ('[{"target": "a.obj", "features": "a.json", "max_influence": 4}]', ["target 0", "max_influence"]),
        ('[{"target": "a.obj", "features": "a.json", "max_influences": 5}]', ["target 0", "4 or 8"]),
        ('[{"target": "a.obj", "features": "a.json", "envelope": "sometimes"}]', ["target 0", "envelope"]),
        ('[{"target": "a.obj", "features": "a.json", "proxy_above": 0}]', ["target 0", "proxy_above"]),
        (
            '[{"target": "a.obj", "features": "a.json"}, {"target": "x/a.obj", "features": "b.json"}]',
            ["a.glb"],
        ),
        ('[{"target": "a.obj"}]', ["target 0", "features"]),
        ('{"format": "cvp-batch/2", "targets": []}', ["format"]),
        ("[{", ["not valid JSON"]),
    ],
)
def test_bad_manifests_exit_2_naming_the_item(tmp_path, capsys, text, words):
    m = tmp_path / "m.json"
    m.write_text(text)
    assert main(["batch", str(SOURCE), "--targets", str(m), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cvp-rs: error: ") and str(m) in err and all(w in err for w in words), err
    assert len(err.strip().splitlines()) == 1


def test_bad_arguments_exit_2(crowd, tmp_path, capsys):
    _, manifest, _, _ = crowd
    out = str(tmp_path / "out")
    cases = [
        (["batch", str(tmp_path / "none.glb"), "--targets", str(manifest), "-o", out], "none.glb"),
        (["batch", str(SOURCE), "--targets", str(tmp_path / "none.csv"), "-o", out], "none.csv"),
        (["batch", str(SOURCE), "--targets", str(manifest), "-o", out, "--jobs", "0"], "jobs"),
        (
            ["batch", str(SOURCE), "--targets", str(manifest), "-o", out, "--scheduler", "tcp://x:1"],
            "scheduler",
        ),
    ]
    (tmp_path / "csv").mkdir()
    (tmp_path / "csv" / "m.csv").write_text("name,features\nx,a.json\n")
    cases.append(
        (["batch", str(SOURCE), "--targets", str(tmp_path / "csv" / "m.csv"), "-o", out], "'target'")
    )
    # Outputs into the folder of targets named like the outputs: refused before anything runs.
    glb_targets = tmp_path / "glbs"
    glb_targets.mkdir()
    (glb_targets / "a.glb").write_bytes(SOURCE.read_bytes())
    (glb_targets / "a.json").write_text("{}")
    cases.append((["batch", str(SOURCE), "--targets", str(glb_targets), "-o", str(glb_targets)], "overwrite"))
    for argv, word in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert word in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").iterdir())
    assert sorted(q.name for q in glb_targets.iterdir()) == ["a.glb", "a.json"]
    assert (glb_targets / "a.glb").read_bytes() == SOURCE.read_bytes()


def test_the_readme_manifests_read(tmp_path):
    from data_paths import ROOT

    text = (ROOT / "README.md").read_text(encoding="utf-8").split("## Crowds", 1)[1]
    csv_block = text.split("```csv\n", 1)[1].split("```", 1)[0]
    json_block = text.split("```json\n", 1)[1].split("```", 1)[0]
    (tmp_path / "targets.csv").write_text(csv_block)
    (tmp_path / "targets.json").write_text(json_block)
    a = read_manifest(tmp_path / "targets.csv")
    b = read_manifest(tmp_path / "targets.json")
    assert [e[0] for e in a] == ["husky_a", "husky_b"] and a[1][2] == "suggest"
    assert (a[1][3]["max_influences"], a[1][3]["clips"]) == (8, ["Walk", "Run"])
    assert [e[0] for e in b] == ["husky_a", "b"] and b[0][2] == "suggest" and b[1][2].endswith("pairs/b.json")
