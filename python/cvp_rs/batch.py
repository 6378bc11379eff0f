"""Crowd cloning (issue 18): one source onto many targets, on this machine or on a Dask cluster.

:func:`batch` transfers one rigged source onto every target of a *manifest* and writes, into one
output folder, ``NAME.glb`` per target with its sidecar ``NAME.batch.json`` (the hash of its inputs
and options, the output's SHA-256, the transfer's report), and ``summary.json`` /
``summary.csv`` (status, time, joints outside, loose base triangles, the one-line error of each
failed target); ``preview=True`` adds ``contact_sheet.png``, every result in one grid (100 a
sheet: ``contact_sheet_2.png``, ... for more).

Manifests (relative paths are relative to the manifest's folder):

- **JSON**: a list of targets, or ``{"format": "cvp-batch/1", "defaults": {...}, "targets":
  [...]}``; a target is ``{"target": PATH, "features": PATH | "suggest", "name": NAME, OPTION:
  VALUE, ...}``, or just the target's path when the defaults say ``"features": "suggest"``.
- **CSV**: a header row with ``target``, ``features`` and optionally ``name`` and option columns;
  an empty cell takes the default.
- **A folder**: every mesh in it (OBJ, OFF, PLY, STL, glTF) with ``NAME.json`` beside it as its
  feature file.

Options (:data:`OPTIONS`): ``max_influences`` (4 or 8), ``clips`` (a list, or names separated by
``;`` in CSV), ``complete`` (complete the given pairs first, default true), ``envelope``,
``parts``, ``proxy_above`` (a whole number, or ``"never"``: as :func:`cvp_rs.transfer`),
``kind`` (for ``"suggest"``: :func:`cvp_rs.suggest_features`), ``rest`` (``"target"`` or
``"source"``), ``normalize_pose`` (default false), ``rest_correction`` (default true) and
``refine_pose`` (``"never"``, ``"auto"`` or ``"always"``), as
:func:`cvp_rs.transfer`'s. ``"features": "suggest"`` finds
the pairs automatically; given pairs are completed unless ``complete`` is false.

Engines: ``"local"`` runs a pool of ``jobs`` worker processes on this machine; ``"dask"`` submits
one task per target to a Dask distributed scheduler (``scheduler=ADDRESS``; without one, a
``LocalCluster`` of ``jobs`` single-threaded worker processes). Work items carry paths and options,
not arrays: every worker reads the files itself (a cluster needs them on a shared file system)
and loads the source once. Each target is isolated: a failure is recorded with its one-line
message and the others go on; a worker that dies while running a target (killed, out of memory)
is replaced and the target runs again, up to :data:`ATTEMPTS` times in all.

Resume: a target whose ``NAME.glb`` exists, whose sidecar records the same input hash (SHA-256
of the cvp-rs version, the source's, target's and feature file's bytes and the options) and whose
glb still has the recorded SHA-256 is skipped. Outputs and sidecars are written atomically (the
sidecar after the glb), so an interrupted run leaves no half file and resumes where it stopped.
Outputs do not depend on the engine or the number of workers (byte-identical).
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import os
import socket
import sys
import time
import uuid
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypedDict

from ._core import __version__
from .atomic import write_atomic
from .errors import ArgumentError, CvpError

Engine = Literal["local", "dask"]
ENGINES: tuple[Engine, ...] = ("local", "dask")
MANIFEST_FORMAT = "cvp-batch/1"
SIDECAR_FORMAT = "cvp-batch-item/1"
SUMMARY_FORMAT = "cvp-batch-summary/1"
#: Per-target options and their defaults (those of :func:`cvp_rs.transfer` / ``suggest_features``).
OPTIONS: dict[str, Any] = {
    "max_influences": 4,
    "clips": None,
    "complete": True,
    "envelope": "auto",
    "parts": "auto",
    "kind": "auto",
    "proxy_above": 30_000,
    "rest": "target",
    "normalize_pose": False,
    "rest_correction": True,
    "refine_pose": "never",
}
FEATURE_MODES = ("suggest",)
MESH_SUFFIXES = (".obj", ".off", ".ply", ".stl", ".glb", ".gltf")
#: Runs of one target in all when its worker dies under it (the first and two reruns).
ATTEMPTS = 3
SIDECAR_SUFFIX = ".batch.json"
SUMMARY_COLUMNS = [
    "name",
    "status",
    "target",
    "features",
    "output",
    "time_s",
    "joints_outside",
    "loose_triangles",
    "attempts",
    "peak_rss_mb",
    "error",
]
#: Results per contact sheet: contact_sheet.png, then contact_sheet_2.png, ... for more.
SHEET_PAGE = 100
#: Test hook: ``NAME=MARKER`` makes the worker process running target NAME exit abruptly (as if
#: killed) the first time, leaving the MARKER file so that the rerun goes through;
#: ``NAME=always``: every time.
CRASH_ENV = "CVP_RS_BATCH_TEST_CRASH"

Log = Callable[[str], None]


@dataclass(frozen=True)
class WorkItem:
    """One target: paths and options only (small to send to a worker)."""

    index: int
    name: str
    source: str
    target: str
    features: str  # a feature file's path, or "suggest"
    options: dict[str, Any]
    output: str
    key: str = ""  # the input hash (resume); "" when an input cannot be read


class ItemResult(TypedDict):
    """One target's line of the summary."""

    name: str
    status: Literal["ok", "failed", "resumed"]
    target: str
    features: str
    output: str | None
    time_s: float
    joints_outside: int | None
    joints_outside_names: list[str]
    loose_triangles: int | None
    warnings: int
    attempts: int
    worker: str
    #: The worker process's peak resident memory so far (MB; None where the OS does not say).
    peak_rss_mb: float | None
    #: Whether this target's worker loaded the source for it (else it had it already).
    source_loaded: bool
    error: str | None


@dataclass
class BatchResult:
    """What :func:`batch` did: one :class:`ItemResult` per target, in manifest order."""

    items: list[ItemResult]
    out_dir: Path
    summary_json: Path
    summary_csv: Path
    contact_sheets: list[Path]
    time_s: float
    engine: str
    workers: int
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def failed(self) -> list[ItemResult]:
        return [r for r in self.items if r["status"] == "failed"]

    @property
    def ok(self) -> bool:
        return not self.failed


# --- manifest -----------------------------------------------------------------------------------


def _check_options(where: str, opts: dict[str, Any]) -> dict[str, Any]:
    """The options with defaults filled in, checked; `where` names the file and item."""
    from .envelope import ENVELOPE_MODES, PARTS_RULES
    from .rest_pose import REFINE_MODES, REST_MODES
    from .suggest import KINDS as SUGGEST_KINDS

    unknown = sorted(set(opts) - set(OPTIONS))
    if unknown:
        raise ArgumentError(f"{where}: unknown option(s) {', '.join(unknown)} (known: {', '.join(OPTIONS)})")
    out = dict(OPTIONS)
    out.update({k: v for k, v in opts.items() if v is not None})
    for key in ("complete", "normalize_pose", "rest_correction"):
        out[key] = _bool_option(where, key, out[key])
    mi = out["max_influences"]
    if isinstance(mi, str) and mi.strip().isdigit() or isinstance(mi, float) and mi.is_integer():
        mi = int(mi)
    if mi not in (4, 8) or isinstance(mi, bool):
        raise ArgumentError(f"{where}: max_influences must be 4 or 8, not {out['max_influences']!r}")
    out["max_influences"] = mi
    clips = out["clips"]
    if isinstance(clips, str):
        clips = [s.strip() for s in clips.split(";") if s.strip()]
    if clips is not None and (not isinstance(clips, list) or not all(isinstance(s, str) for s in clips)):
        raise ArgumentError(f"{where}: clips must be a list of clip names, not {clips!r}")
    out["clips"] = clips
    pa = out["proxy_above"]
    if isinstance(pa, str) and pa.strip().isdigit():
        pa = int(pa)
    if pa != "never" and (isinstance(pa, bool) or not isinstance(pa, int) or pa < 1):
        raise ArgumentError(f"{where}: proxy_above must be a whole number ≥ 1 or 'never', not {pa!r}")
    out["proxy_above"] = pa
    choices = (
        ("envelope", ENVELOPE_MODES),
        ("parts", PARTS_RULES),
        ("kind", SUGGEST_KINDS),
        ("rest", REST_MODES),
        ("refine_pose", REFINE_MODES),
    )
    for key, allowed in choices:
        if out[key] not in allowed:
            raise ArgumentError(f"{where}: {key} must be one of {', '.join(allowed)}, not {out[key]!r}")
    return out


def _bool_option(where: str, key: str, v: Any) -> bool:
    """A true/false option: a JSON boolean, or in CSV true/false, 1/0, yes/no."""
    if isinstance(v, str):
        low = v.strip().lower()
        if low not in ("true", "false", "1", "0", "yes", "no"):
            raise ArgumentError(f"{where}: {key} must be true or false, not {v!r}")
        v = low in ("true", "1", "yes")
    if not isinstance(v, bool):
        raise ArgumentError(f"{where}: {key} must be true or false, not {v!r}")
    return v


def _entry(where: str, base: Path, raw: Any, defaults: dict[str, Any]) -> tuple[str, str, str, dict]:
    """(name, target path, features, options) of one manifest entry."""
    if isinstance(raw, str):
        raw = {"target": raw}
    if not isinstance(raw, dict):
        raise ArgumentError(f"{where}: a target must be an object or a path, not {type(raw).__name__}")
    d = {**defaults, **{k: v for k, v in raw.items() if v is not None and v != ""}}
    target = d.pop("target", None)
    if not isinstance(target, str) or not target:
        raise ArgumentError(f"{where}: no target path")
    features = d.pop("features", None)
    if not isinstance(features, str) or not features:
        raise ArgumentError(f'{where}: no features (a feature file, or "suggest")')
    name = d.pop("name", None) or Path(target).stem
    if not isinstance(name, str) or not name or "/" in name or "\\" in name or name.startswith("."):
        raise ArgumentError(f"{where}: name {name!r} cannot name an output file")
    opts = _check_options(where, d)
    t = str(base / target)
    f = features if features in FEATURE_MODES else str(base / features)
    return name, t, f, opts


def read_manifest(path: str | os.PathLike[str]) -> list[tuple[str, str, str, dict[str, Any]]]:
    """The targets of a manifest (module docs): (name, target, features, options) each, checked
    for form (options, unique names), not for the files' existence (a missing file fails its
    target alone). Raises :class:`ArgumentError` naming the file and the item."""
    p = Path(path)
    if p.is_dir():
        return _folder_manifest(p)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise ArgumentError(f"{p}: manifest not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ArgumentError(f"{p}: cannot read the manifest: {e}") from None
    base = p.parent
    entries: list[tuple[str, str, str, dict[str, Any]]] = []
    if p.suffix.lower() == ".json":
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as e:
            raise ArgumentError(f"{p}: not valid JSON: {e}") from None
        defaults: dict[str, Any] = {}
        if isinstance(doc, dict):
            if doc.get("format", MANIFEST_FORMAT) != MANIFEST_FORMAT:
                raise ArgumentError(f"{p}: format must be {MANIFEST_FORMAT!r}, not {doc.get('format')!r}")
            extra = sorted(set(doc) - {"format", "defaults", "targets"})
            if extra:
                raise ArgumentError(f"{p}: unknown key(s) {', '.join(extra)} (format, defaults, targets)")
            defaults = doc.get("defaults") or {}
            if not isinstance(defaults, dict):
                raise ArgumentError(f"{p}: defaults must be an object")
            doc = doc.get("targets")
        if not isinstance(doc, list):
            raise ArgumentError(f'{p}: expected a list of targets (or an object with "targets")')
        for i, raw in enumerate(doc):
            entries.append(_entry(f"{p}: target {i}", base, raw, defaults))
    elif p.suffix.lower() == ".csv":
        rows = list(csv.DictReader(io.StringIO(text)))
        if not rows:
            raise ArgumentError(f"{p}: no targets (a header row with target,features and one row per target)")
        header = list(rows[0].keys())
        if "target" not in header:
            raise ArgumentError(f"{p}: the header has no 'target' column (has {', '.join(map(str, header))})")
        for i, row in enumerate(rows):
            if None in row:
                raise ArgumentError(f"{p}: line {i + 2}: more cells than header columns")
            cells = {k.strip(): (v.strip() if isinstance(v, str) else v) for k, v in row.items()}
            entries.append(_entry(f"{p}: line {i + 2}", base, cells, {}))
    else:
        raise ArgumentError(f"{p}: a manifest is a .json or .csv file, or a folder of meshes")
    _check_unique(p, entries)
    return entries


def _folder_manifest(folder: Path) -> list[tuple[str, str, str, dict[str, Any]]]:
    meshes = sorted(q for q in folder.iterdir() if q.is_file() and q.suffix.lower() in MESH_SUFFIXES)
    if not meshes:
        raise ArgumentError(f"{folder}: no meshes in the folder ({', '.join(MESH_SUFFIXES)})")
    entries = [(q.stem, str(q), str(q.with_suffix(".json")), dict(OPTIONS)) for q in meshes]
    _check_unique(folder, entries)
    return entries


def _check_unique(where: Path, entries: Sequence[tuple[str, str, str, dict]]) -> None:
    seen: dict[str, int] = {}
    for i, (name, *_rest) in enumerate(entries):
        if name.lower() in seen:
            raise ArgumentError(
                f'{where}: targets {seen[name.lower()]} and {i} both write {name}.glb: give one a "name"'
            )
        seen[name.lower()] = i


# --- hashing and sidecars -----------------------------------------------------------------------


def _file_digest(path: str) -> str:
    """SHA-256 of a file's bytes; a .gltf's also covers the files its URIs name."""
    h = hashlib.sha256(Path(path).read_bytes())
    if path.lower().endswith(".gltf"):
        from urllib.parse import unquote

        try:
            doc = json.loads(Path(path).read_text())
        except (ValueError, OSError):
            doc = {}
        if not isinstance(doc, dict):
            doc = {}
        for item in [*doc.get("buffers", []), *doc.get("images", [])]:
            uri = item.get("uri") if isinstance(item, dict) else None
            if isinstance(uri, str) and not uri.startswith("data:"):
                ref = Path(path).parent / unquote(uri)
                if ref.is_file():
                    h.update(uri.encode() + b"\0" + ref.read_bytes())
    return h.hexdigest()


def input_hash(source: str, target: str, features: str, options: dict[str, Any]) -> str:
    """The resume key: SHA-256 over the cvp-rs version, the inputs' bytes and the options.
    Raises OSError when an input cannot be read."""
    doc = {
        "cvp_rs": __version__,
        "source": _file_digest(source),
        "target": _file_digest(target),
        "features": features if features in FEATURE_MODES else _file_digest(features),
        "options": options,
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def sidecar_path(output: str | os.PathLike[str]) -> Path:
    p = Path(output)
    return p.with_name(p.stem + SIDECAR_SUFFIX)


def _up_to_date(item: WorkItem) -> ItemResult | None:
    """The recorded result when the item's output is current, else None."""
    if not item.key:
        return None
    out, side = Path(item.output), sidecar_path(item.output)
    if not out.is_file() or not side.is_file():
        return None
    try:
        doc = json.loads(side.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("format") != SIDECAR_FORMAT or doc.get("input_hash") != item.key:
        return None
    if doc.get("output_sha256") != hashlib.sha256(out.read_bytes()).hexdigest():
        return None
    res = doc.get("result")
    if not isinstance(res, dict):
        return None
    r: ItemResult = {
        **_result(item, worker=""),
        **res,
        "status": "resumed",
        "attempts": 0,
        "target": item.target,
        "features": item.features,
        "output": item.output,
    }
    return r


# --- one target (runs in a worker) --------------------------------------------------------------

_SOURCES: dict[tuple[str, int, int], Any] = {}


def _source(path: str) -> tuple[Any, bool]:
    """The source rig, loaded once per worker process (and again only if the file changes), and
    whether this call loaded it."""
    from .rig import load_rig

    st = os.stat(path)
    key = (os.path.abspath(path), st.st_mtime_ns, st.st_size)
    loaded = key not in _SOURCES
    if loaded:
        _SOURCES.clear()
        _SOURCES[key] = load_rig(path)
    return _SOURCES[key], loaded


def _one_line(e: BaseException) -> str:
    msg = str(e).strip().splitlines()[0] if str(e).strip() else ""
    if isinstance(e, CvpError):
        return msg or type(e).__name__
    if isinstance(e, FileNotFoundError):
        return f"{e.filename}: file not found"
    return f"{type(e).__name__}: {msg}" if msg else type(e).__name__


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _peak_rss_mb() -> float | None:
    try:
        import resource
    except ImportError:  # not on Windows
        return None
    kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KB on Linux, bytes on macOS
    return round(kb / (2**20 if sys.platform == "darwin" else 2**10), 1)


def _maybe_crash(item: WorkItem) -> None:
    spec = os.environ.get(CRASH_ENV)
    if not spec or "=" not in spec:
        return
    name, marker = spec.split("=", 1)
    if name != item.name:
        return
    if marker == "always":
        os._exit(17)
    if not os.path.exists(marker):
        Path(marker).write_text(_worker_name())
        os._exit(17)


def _result(item: WorkItem, **kw: Any) -> ItemResult:
    r: ItemResult = {
        "name": item.name,
        "status": "failed",
        "target": item.target,
        "features": item.features,
        "output": None,
        "time_s": 0.0,
        "joints_outside": None,
        "joints_outside_names": [],
        "loose_triangles": None,
        "warnings": 0,
        "attempts": 1,
        "worker": _worker_name(),
        "peak_rss_mb": _peak_rss_mb(),
        "source_loaded": False,
        "error": None,
    }
    r.update(kw)  # type: ignore[typeddict-item]
    if not r["worker"]:  # made here for a worker that died: its memory is not ours
        r["peak_rss_mb"] = None
    return r


def run_item(item: WorkItem) -> ItemResult:
    """Transfers the source onto one target and writes its glb and sidecar (atomically). Never
    raises for a bad target: the result says "failed" with the one-line error."""
    _maybe_crash(item)
    t0 = time.perf_counter()
    try:
        from .rig import load_mesh
        from .suggest import suggest_features
        from .transfer import transfer

        src, loaded = _source(item.source)
        o = item.options
        features: Any = item.features
        target: Any = item.target
        if item.features == "suggest":
            target = load_mesh(item.target)
            features = suggest_features(src, target, kind=o["kind"])
        tr = transfer(
            src,
            target,
            features,
            max_influences=o["max_influences"],
            clips=o["clips"],
            complete=o["complete"],
            envelope=o["envelope"],
            parts=o["parts"],
            proxy_above=None if o["proxy_above"] == "never" else o["proxy_above"],
            rest=o["rest"],
            normalize_pose=o["normalize_pose"],
            rest_correction=o["rest_correction"],
            refine_pose=o["refine_pose"],
        )
        data = _glb_bytes(tr)
        write_atomic(item.output, data)
        rep = tr.report
        res = _result(
            item,
            status="ok",
            output=item.output,
            time_s=round(time.perf_counter() - t0, 4),
            joints_outside=len(rep["joints_outside_target"]),
            joints_outside_names=list(rep["joints_outside_target"]),
            loose_triangles=len(rep["patch_area_mismatch"]),
            warnings=len(rep["warnings"]),
            source_loaded=loaded,
        )
        if item.key:
            side = {
                "format": SIDECAR_FORMAT,
                "input_hash": item.key,
                "output_sha256": hashlib.sha256(data).hexdigest(),
                "result": res,
                "report": rep,
            }
            write_atomic(sidecar_path(item.output), json.dumps(side, indent=1, default=float).encode())
        return res
    except Exception as e:  # noqa: BLE001 - every failure of one target is recorded, the batch goes on
        return _result(item, time_s=round(time.perf_counter() - t0, 4), error=_one_line(e))


def _glb_bytes(tr: Any) -> bytes:
    from .gltf_writer import write_transfer

    return write_transfer(tr)


# --- engines ------------------------------------------------------------------------------------


def noop(item: WorkItem) -> ItemResult:
    """An empty task: what the benchmark sends to measure an engine's overhead per task."""
    return _result(item, status="ok")


def _threads_env(jobs: int) -> dict[str, str]:
    """Rust threads per worker (RAYON_NUM_THREADS): the cores shared out, unless already set."""
    if os.environ.get("RAYON_NUM_THREADS"):
        return {}
    return {"RAYON_NUM_THREADS": str(max(1, (os.cpu_count() or 1) // jobs))}


def _local_worker(conn: Any, env: dict[str, str]) -> None:  # pragma: no cover - in the workers
    os.environ.update(env)  # before the first parallel call starts the thread pool
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        fn, item = msg
        conn.send(fn(item))


class _LocalPool:
    """`jobs` worker processes (spawned), one item at a time each, so that a worker that dies is
    known with the item it ran: it is replaced and the item goes back to the queue."""

    def __init__(self, jobs: int, fn: Callable[[WorkItem], ItemResult] = run_item):
        import multiprocessing as mp

        self.ctx = mp.get_context("spawn")
        self.jobs = jobs
        self.fn = fn
        self.env = _threads_env(jobs)
        self.workers: list[tuple[Any, Any]] = []
        for _ in range(jobs):
            self.workers.append(self._start())

    def _start(self) -> tuple[Any, Any]:
        parent, child = self.ctx.Pipe()
        p = self.ctx.Process(target=_local_worker, args=(child, self.env), daemon=True)
        p.start()
        child.close()
        return p, parent

    def run(self, items: Sequence[WorkItem]) -> Iterator[ItemResult]:
        from multiprocessing.connection import wait

        queue = deque(items)
        attempts = {it.index: 0 for it in items}
        busy: dict[int, WorkItem] = {}  # worker slot → item
        while queue or busy:
            for slot in range(self.jobs):
                if slot not in busy and queue:
                    it = queue.popleft()
                    attempts[it.index] += 1
                    try:
                        self.workers[slot][1].send((self.fn, it))
                        busy[slot] = it
                    except (OSError, EOFError):  # died while idle: replace it, retry the send
                        queue.appendleft(it)
                        attempts[it.index] -= 1
                        self._replace(slot)
            ready = wait([self.workers[s][1] for s in busy] + [self.workers[s][0].sentinel for s in busy])
            for slot in list(busy):
                proc, conn = self.workers[slot]
                if conn not in ready and proc.sentinel not in ready:
                    continue
                got: ItemResult | None = None
                try:
                    if conn.poll():
                        got = conn.recv()
                    elif proc.is_alive():
                        continue
                except (EOFError, OSError):
                    proc.join(timeout=10)  # the pipe closed: the process is going
                it = busy.pop(slot)
                if got is not None:
                    got["attempts"] = attempts[it.index]
                    yield got
                    continue
                code = proc.exitcode
                self._replace(slot)
                if attempts[it.index] < ATTEMPTS:
                    queue.appendleft(it)
                else:
                    yield _result(
                        it,
                        attempts=attempts[it.index],
                        worker="",
                        error=f"{it.target}: the worker died running it {ATTEMPTS} times (exit code {code})",
                    )

    def _replace(self, slot: int) -> None:
        proc, conn = self.workers[slot]
        conn.close()
        if proc.is_alive():
            proc.kill()
        proc.join()
        self.workers[slot] = self._start()

    def close(self) -> None:
        for _proc, conn in self.workers:
            with contextlib.suppress(OSError, EOFError):
                conn.send(None)
        for proc, conn in self.workers:
            proc.join(timeout=5)
            if proc.is_alive():
                proc.kill()
                proc.join()
            conn.close()


def _run_local(
    items: Sequence[WorkItem], jobs: int, fn: Callable[[WorkItem], ItemResult] = run_item
) -> Iterator[ItemResult]:
    pool = _LocalPool(min(jobs, max(1, len(items))), fn)
    try:
        yield from pool.run(items)
    finally:
        pool.close()


def _dask_connect(jobs: int, scheduler: str | None, count: int) -> tuple[Any, Any]:
    """(client, LocalCluster or None): to the scheduler at `scheduler`, else to a LocalCluster of
    `jobs` single-threaded worker processes (no more than `count`, the tasks)."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise ArgumentError(
            "engine dask: dask.distributed is not installed (pip install 'cvp-rs[dask]')"
        ) from None
    if scheduler:
        try:
            return Client(scheduler, timeout="10s"), None
        except (OSError, TimeoutError) as e:
            raise ArgumentError(f"--scheduler {scheduler}: cannot connect: {_one_line(e)}") from None
    jobs = min(jobs, max(1, count))
    cluster = LocalCluster(
        n_workers=jobs,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        silence_logs=40,
        env=_threads_env(jobs),
    )
    return Client(cluster), cluster


def _run_dask(
    items: Sequence[WorkItem],
    jobs: int,
    scheduler: str | None,
    info: dict,
    fn: Callable[[WorkItem], ItemResult] = run_item,
    connection: tuple[Any, Any] | None = None,
) -> Iterator[ItemResult]:
    from dask.distributed import KilledWorker, as_completed

    client, cluster = connection or _dask_connect(jobs, scheduler, len(items))
    try:
        info["dask_workers"] = len(client.scheduler_info().get("workers", {}))
        run = uuid.uuid4().hex[:8]
        # One call for every task (client.map batches the submissions to the scheduler).
        # retries: a task whose worker dies is rescheduled by the scheduler (up to its
        # allowed-failures); retries rerun one that raised (run_item itself does not).
        keys = [f"cvp-batch-{run}-{it.index}-{it.name}" for it in items]
        futures = client.map(fn, list(items), key=keys, pure=False, retries=2)
        by_key = {f.key: it for f, it in zip(futures, items)}
        for fut in as_completed(futures):
            it = by_key[fut.key]
            try:
                yield fut.result()
            except KilledWorker:
                yield _result(
                    it, worker="", error=f"{it.target}: the workers running it died (dask KilledWorker)"
                )
            except Exception as e:  # noqa: BLE001
                yield _result(it, worker="", error=_one_line(e))
            finally:
                fut.release()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _check_no_overwrite(items: Sequence[WorkItem]) -> None:
    """Inputs are only read: no output (glb, sidecar, summary, sheet) may be an input file."""
    inputs: dict[Path, str] = {}
    for it in items:
        for what, p in (("source", it.source), ("target", it.target), ("features", it.features)):
            if p not in FEATURE_MODES:
                inputs.setdefault(Path(p).resolve(), f"the {what} of {it.name}")
    out_dir = Path(items[0].output).parent if items else Path(".")
    written = [out_dir / n for n in ("summary.json", "summary.csv")]
    written += [out_dir / _sheet_name(k + 1) for k in range(len(items) // SHEET_PAGE + 1)]
    for it in items:
        written += [Path(it.output), sidecar_path(it.output)]
    for w in written:
        if w.resolve() in inputs:
            raise ArgumentError(
                f"{w}: the batch would overwrite {inputs[w.resolve()]}: write the outputs to another folder"
            )


def _sheet_name(page: int) -> str:
    return "contact_sheet.png" if page == 1 else f"contact_sheet_{page}.png"


def _remove_stale_output(item: WorkItem) -> None:
    """A failed target's output from an earlier run (ours: it has our sidecar) is removed, so
    that the folder holds no glb the summary does not stand for."""
    side = sidecar_path(item.output)
    try:
        doc = json.loads(side.read_text())
    except (OSError, ValueError):
        return
    if isinstance(doc, dict) and doc.get("format") == SIDECAR_FORMAT:
        for q in (Path(item.output), side):
            with contextlib.suppress(OSError):
                q.unlink()


def _remove_stale_temporaries(out: Path, items: Sequence[WorkItem]) -> None:
    """Temporary files a killed run left beside our outputs (write_atomic's ``.NAME.*.tmp``)."""
    names = {Path(it.output).name for it in items} | {sidecar_path(it.output).name for it in items}
    names |= {"summary.json", "summary.csv"} | {
        _sheet_name(k + 1) for k in range(len(items) // SHEET_PAGE + 1)
    }
    for q in out.glob(".*.tmp"):
        if any(q.name.startswith(f".{n}.") for n in names):
            with contextlib.suppress(OSError):
                q.unlink()


# --- the batch ----------------------------------------------------------------------------------


def batch(
    source: str | os.PathLike[str],
    targets: str | os.PathLike[str] | Sequence[dict[str, Any]],
    out_dir: str | os.PathLike[str],
    *,
    jobs: int | None = None,
    engine: Engine = "local",
    scheduler: str | None = None,
    resume: bool = False,
    preview: bool = False,
    progress: Log | None = None,
    progress_bar: bool = False,
) -> BatchResult:
    """Transfers `source` onto every target of `targets` (a manifest path or folder, or a list
    of manifest entries, paths relative to the working directory) into `out_dir` (module docs).

    `jobs`: worker processes (default: the core count; for ``engine="dask"`` with a `scheduler`,
    the cluster's workers decide). `resume`: skip targets whose output is up to date. `preview`:
    also write ``contact_sheet.png``. `progress` receives log lines; `progress_bar` shows a tqdm
    bar on stderr. Raises :class:`ArgumentError` / :class:`FileFormatError` for a bad manifest,
    source or argument; per-target failures are in the result (``BatchResult.failed``).
    """
    from .rig import load_rig

    log = progress or (lambda _m: None)
    t0 = time.perf_counter()
    if engine not in ENGINES:
        raise ArgumentError(f"engine: must be one of {', '.join(ENGINES)}, not {engine!r}")
    if scheduler and engine != "dask":
        raise ArgumentError("scheduler: only with engine dask")
    if jobs is None:
        jobs = os.cpu_count() or 1
    if not isinstance(jobs, int) or isinstance(jobs, bool) or jobs < 1:
        raise ArgumentError(f"jobs: must be a positive integer, not {jobs!r}")
    src_path = str(Path(source))
    rig = load_rig(src_path)  # a bad source stops the batch before anything runs
    if rig.joint_count == 0:
        raise ArgumentError(f"{src_path}: has no skin: the source must be a rigged glTF")
    if isinstance(targets, (str, os.PathLike)):
        entries = read_manifest(targets)
        manifest = str(targets)
    else:
        entries = [_entry(f"targets[{i}]", Path("."), raw, {}) for i, raw in enumerate(targets)]
        _check_unique(Path("targets"), entries)
        manifest = "<list>"
    if not entries:
        raise ArgumentError(f"{manifest}: no targets")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ArgumentError(f"{out}: the output folder is a file")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ArgumentError(f"{out}: cannot create the output folder: {e.strerror}") from None
    items = []
    for i, (name, tgt, feats, opts) in enumerate(entries):
        try:
            key = input_hash(src_path, tgt, feats, opts)
        except OSError:
            key = ""  # the worker reports the missing or unreadable file
        items.append(WorkItem(i, name, src_path, tgt, feats, opts, str(out / f"{name}.glb"), key))
    _check_no_overwrite(items)
    log(f"{manifest}: {len(items)} targets, source {os.path.basename(src_path)} ({rig.joint_count} joints)")
    _remove_stale_temporaries(out, items)

    results: dict[int, ItemResult] = {}
    todo = []
    for it in items:
        done = _up_to_date(it) if resume else None
        if done is not None:
            results[it.index] = done
        else:
            todo.append(it)
    if resume:
        log(f"resume: {len(results)} up to date, {len(todo)} to run")
    info: dict[str, Any] = {}
    workers = min(jobs, len(todo)) if todo else 0
    bar = None
    if todo:
        log(
            f"engine {engine}: "
            + (f"scheduler {scheduler}" if scheduler else f"{min(jobs, len(todo))} worker process(es)")
        )
    connection = _dask_connect(jobs, scheduler, len(todo)) if todo and engine == "dask" else None
    if progress_bar:
        from tqdm import tqdm

        bar = tqdm(total=len(items), initial=len(results), unit="target", desc="batch", dynamic_ncols=True)
    failed = 0
    try:
        if todo:
            if engine == "local":
                stream = _run_local(todo, jobs)
            else:
                stream = _run_dask(todo, jobs, scheduler, info, connection=connection)
            index = {it.name: it for it in todo}
            for r in stream:
                results[index[r["name"]].index] = r
                if r["status"] == "failed":
                    _remove_stale_output(index[r["name"]])
                failed += r["status"] == "failed"  # listed at the end (lines would break the bar)
                if bar is not None:
                    bar.set_postfix_str(f"done {len(results) - failed}, failed {failed}", refresh=False)
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    if engine == "dask" and scheduler:
        workers = int(info.get("dask_workers", 0))
    ordered = [results[i] for i in range(len(items))]
    elapsed = time.perf_counter() - t0
    sheets: list[Path] = []
    if preview:
        from .crowd import contact_sheet

        for k in range(0, len(ordered), SHEET_PAGE):
            page = k // SHEET_PAGE + 1
            sheets.append(contact_sheet(ordered[k : k + SHEET_PAGE], out / _sheet_name(page)))
        log(f"wrote {', '.join(str(p) for p in sheets)}")
    summary = {
        "format": SUMMARY_FORMAT,
        "source": src_path,
        "manifest": manifest,
        "engine": engine,
        "scheduler": scheduler,
        "workers": workers,
        "targets": len(ordered),
        "ok": sum(r["status"] == "ok" for r in ordered),
        "resumed": sum(r["status"] == "resumed" for r in ordered),
        "failed": sum(r["status"] == "failed" for r in ordered),
        "time_s": round(elapsed, 3),
        "items": ordered,
    }
    sj, sc = out / "summary.json", out / "summary.csv"
    write_atomic(sj, json.dumps(summary, indent=1).encode())
    buf = io.StringIO()
    w = csv.DictWriter(buf, SUMMARY_COLUMNS, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in ordered:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in SUMMARY_COLUMNS})
    write_atomic(sc, buf.getvalue().encode())
    return BatchResult(ordered, out, sj, sc, sheets, elapsed, engine, workers, info)
