"""Per-stage wall time and peak memory of the whole pipeline versus mesh size (issue 6).

Run: python benches/scaling.py [--max-vertices N] [--out benches/results/scaling.md]

For each size N (~5k, 20k, 50k, 100k, 200k main-surface vertices) the source rig and the target
mesh of a test-data pair are refined to N vertices each by longest-edge bisection (the surface does not
move; skin weights, normals and UVs are interpolated at the edge midpoints, UV seams stay seams),
written to a temporary directory (target as OBJ, source arrays as .npz beside the original .glb),
and the whole pipeline runs in a fresh subprocess: load, surface preparation (weld, components,
holes, checks), ``cvp_rs.transfer`` (features, cross-parameterization, volume map, weights + UVs)
and ``Transfer.save``. The child reports the stage times (the transfer report's ``times`` and
``cross_parameterization["times"]``) and its peak resident memory (VmHWM) at the end of the
pipeline. After that it times, outside the pipeline, the MVC of the joints against the cage with
``cvp_rs.mvc_interpolate`` and with the vectorized numpy reference of benches/test_bench_mvc.py,
and one ``cross_parameterize`` with smoothing on. The four test-data pairs run the same way,
unrefined, next to the paper's Table 1. The markdown table goes to ``--out`` and to stdout.

The helpers (``refine_rig``, ``refine_mesh``, ``load_inputs``, ...) are shared with
benches/test_bench_stages.py.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
for _p in (str(ROOT / "tests"), str(HERE)):
    if _p not in sys.path:
        sys.path.insert(0, _p)

import cvp_rs  # noqa: E402
from cvp_rs.proxy import PROXY_ABOVE, PROXY_VERTICES  # noqa: E402
from data_paths import PAIRS, pair_files, require_data  # noqa: E402

SIZES = (5_000, 20_000, 50_000, 100_000, 200_000)
#: Refined pairs: CesiumMan (textured: UV seams) onto SMPL, and the Husky (49 joints) onto the koala.
SERIES = ("CesiumMan__SMPL_human_man.json", "Quaternius_Husky__koala_low_resolution.json")
SMOOTHING_ITERATIONS = 3
MVC_NUMPY_EVALS = 2_000_000  # numpy reference: about this many point-triangle evaluations per size
MEMORY_GOAL_BYTES = 2 * 1024**3
MEMORY_GOAL_SIZE = 200_000
#: Issue 19's time goals: whole pipeline at these sizes (both main surfaces), seconds.
TIME_GOALS = {100_000: 5.0, 200_000: 10.0}
#: Full-resolution baseline rows (no proxy) up to this size by default.
BASELINE_MAX = 100_000
UPPER_FIT = 50_000  # second fit: sizes from here up

#: Chang et al., Table 1 (Pentium 4 3.4 GHz): source/target vertices, features, partitioning s,
#: parameterization s.
PAPER = (
    ("dog → cat", 4070, 2702, 17, 50.0, 67.0),
    ("fat man → Mario", 3426, 2934, 25, 107.0, 17.0),
    ("dog → pig", 4070, 5570, 22, 276.0, 23.0),
)

#: (key in a child's "stages", column label); their sum is the pipeline total.
STAGES = (
    ("load", "load"),
    ("prepare_surfaces", "weld/repair"),
    ("features", "features"),
    ("tr_complete", "complete (registration)"),
    ("cp_prepare", "cp: prepare"),
    ("cp_path_network", "cp: path network"),
    ("cp_patch_maps", "cp: patch maps"),
    ("cp_smoothing", "cp: smoothing (off)"),
    ("cp_surface_map", "cp: surface maps"),
    ("cp_other", "cp: other"),
    ("volume_map", "MVC volume map"),
    ("weights_uv", "weights+UV"),
    ("tr_transfer", "transfer (joints, weights, UVs)"),
    ("write", "write"),
)
CP_STAGES = {
    "prepare": "cp_prepare",
    "path network": "cp_path_network",
    "patch maps": "cp_patch_maps",
    "smoothing": "cp_smoothing",
    "surface map": "cp_surface_map",
}


# --------------------------------------------------------------------------------------------
# Refinement: longest-edge bisection on the welded topology, applied to the raw (file) faces.


def bisect_to(positions, faces, welded_of_raw, n_welded):
    """Splits edges at their midpoints until the mesh has `n_welded` welded vertices.

    Each pass splits every welded edge that is the longest edge (ties: lowest rank in one global
    length order) of all its faces, longest first, up to the vertices still needed; each face
    with a split edge becomes two. The decision is made on welded edges, so a UV seam (two raw
    edges on one welded edge) is split on both sides, each raw edge getting its own midpoint
    vertex (they weld together). Original vertices and faces keep their indices.

    Returns (positions, faces, welded_of_raw, passes), ``passes`` a list of (parents (k, 2) raw
    vertex pairs of the new raw vertices, faces (m,) that were split: the pass appended their
    second halves in this order).
    """
    pos = np.asarray(positions, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).copy()
    w = np.asarray(welded_of_raw, dtype=np.int64).copy()
    nw = int(w.max()) + 1
    passes = []
    while nw < n_welded:
        nraw = len(pos)
        wf = w[f]
        a, b = wf.reshape(-1), np.roll(wf, -1, axis=1).reshape(-1)  # edge k: corner k → k+1
        ukey, inv = np.unique(np.minimum(a, b) * nw + np.maximum(a, b), return_inverse=True)
        inv = inv.reshape(-1, 3)
        rep = np.empty(nw, dtype=np.int64)
        rep[w] = np.arange(len(w))
        length = np.linalg.norm(pos[rep[ukey // nw]] - pos[rep[ukey % nw]], axis=1)
        rank = np.empty(len(ukey), dtype=np.int64)
        rank[np.lexsort((np.arange(len(ukey)), -length))] = np.arange(len(ukey))
        k = np.argmin(rank[inv], axis=1)
        chosen = inv[np.arange(len(f)), k]
        sel = np.bincount(chosen, minlength=len(ukey)) == np.bincount(inv.reshape(-1), minlength=len(ukey))
        ids = np.flatnonzero(sel)
        if len(ids) > n_welded - nw:
            ids = ids[np.argsort(rank[ids])[: n_welded - nw]]
            sel = np.zeros(len(ukey), dtype=bool)
            sel[ids] = True
        new_w = np.full(len(ukey), -1, dtype=np.int64)
        new_w[ids] = nw + np.arange(len(ids))
        split = np.flatnonzero(sel[chosen])
        ks = k[split]
        fa, fb, fc = f[split, ks], f[split, (ks + 1) % 3], f[split, (ks + 2) % 3]
        rkey, rinv = np.unique(np.minimum(fa, fb) * nraw + np.maximum(fa, fb), return_inverse=True)
        mid = nraw + rinv
        parents = np.stack([rkey // nraw, rkey % nraw], axis=1)
        first = np.empty(len(rkey), dtype=np.int64)
        first[rinv] = np.arange(len(split))
        f[split] = np.stack([fa, mid, fc], axis=1)
        f = np.vstack([f, np.stack([mid, fb, fc], axis=1)])
        w = np.concatenate([w, new_w[chosen[split][first]]])
        pos = np.vstack([pos, pos[parents].mean(axis=1)])
        passes.append((parents, split))
        nw += len(ids)
    return pos, f, w, passes


def _midpoint_weights(joints, weights, parents, joint_count, slots):
    """Skin influences at edge midpoints: the average of both ends, strongest `slots`, sum 1."""
    dense = np.zeros((len(parents), joint_count))
    rows = np.repeat(np.arange(len(parents)), joints.shape[1])
    for end in (0, 1):
        js = joints[parents[:, end]].ravel().astype(np.int64)
        np.add.at(dense, (rows, js), 0.5 * weights[parents[:, end]].ravel().astype(np.float64))
    order = np.argsort(-dense, axis=1, kind="stable")[:, :slots]
    w = np.take_along_axis(dense, order, axis=1)
    w /= np.where(w.sum(axis=1, keepdims=True) > 0, w.sum(axis=1, keepdims=True), 1)
    return np.where(w > 0, order, 0).astype(joints.dtype), w.astype(weights.dtype)


def refine_rig(rig: cvp_rs.Rig, n_vertices: int) -> cvp_rs.Rig:
    """The rig with its main surface refined to `n_vertices` welded vertices (same skeleton,
    clips and file path; per-vertex attributes interpolated at the edge midpoints)."""
    pos, faces, _, passes = bisect_to(rig.positions, rig.faces, rig.surface().welded_of_raw, n_vertices)
    nrm, uv0, uv1 = rig.normals, rig.uv0, rig.uv1
    vpart, fpart, jn, wt = rig.vertex_part, rig.face_part, rig.joints, rig.weights
    for parents, split in passes:
        n = nrm[parents].astype(np.float64).sum(axis=1)
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
        nrm = np.vstack([nrm, n.astype(nrm.dtype)])
        uv0 = np.vstack([uv0, uv0[parents].mean(axis=1).astype(uv0.dtype)])
        uv1 = np.vstack([uv1, uv1[parents].mean(axis=1).astype(uv1.dtype)])
        vpart = np.concatenate([vpart, vpart[parents[:, 0]]])
        fpart = np.concatenate([fpart, fpart[split]])
        j2, w2 = _midpoint_weights(jn, wt, parents, rig.joint_count, jn.shape[1])
        jn, wt = np.vstack([jn, j2]), np.vstack([wt, w2])
    sets = max(rig.influence_sets, 2 if wt.shape[1] > 4 and (wt[:, 4:] > 0).any() else 1)
    return dataclasses.replace(
        rig,
        positions=pos,
        faces=faces,
        normals=nrm,
        uv0=uv0,
        uv1=uv1,
        vertex_part=vpart,
        face_part=fpart,
        joints=jn,
        weights=wt,
        influence_sets=sets,
    )


RIG_ARRAYS = ("positions", "faces", "normals", "uv0", "uv1", "vertex_part", "face_part", "joints", "weights")


def save_rig_arrays(path: Path, rig: cvp_rs.Rig) -> None:
    np.savez(path, influence_sets=rig.influence_sets, **{k: getattr(rig, k) for k in RIG_ARRAYS})


def refine_mesh(mesh: cvp_rs.Mesh, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    pos, faces, _, _ = bisect_to(mesh.positions, mesh.faces, mesh.surface().welded_of_raw, n_vertices)
    return pos, faces


def write_obj(path: Path, positions: np.ndarray, faces: np.ndarray) -> None:
    with open(path, "w") as fh:
        np.savetxt(fh, positions, fmt="v %.17g %.17g %.17g")
        np.savetxt(fh, faces + 1, fmt="f %d %d %d")


def load_inputs(source: str, source_arrays: str | None, target: str):
    """The source rig (its .glb, with the refined arrays of `source_arrays` when given) and the
    target mesh, as the pipeline's load stage reads them."""
    rig = cvp_rs.load_rig(source)
    if source_arrays:
        with np.load(source_arrays) as z:
            d = {k: z[k] for k in RIG_ARRAYS}
            rig = dataclasses.replace(rig, influence_sets=int(z["influence_sets"]), **d)
    return rig, cvp_rs.load_mesh(target)


def make_inputs(pair: str, n_vertices: int | None, directory: Path) -> dict:
    """Writes the inputs of one run into `directory`; `n_vertices` None = the pair as it is."""
    s, t, f = pair_files(pair)
    spec = {"pair": pair, "source": str(s), "source_arrays": None, "target": str(t), "features": str(f)}
    if n_vertices is None:
        return spec
    rig, mesh = cvp_rs.load_rig(s), cvp_rs.load_mesh(t)
    if n_vertices > len(rig.surface().main_positions):
        big = refine_rig(rig, n_vertices)
        spec["source_arrays"] = str(directory / "source.npz")
        save_rig_arrays(Path(spec["source_arrays"]), big)
    if n_vertices > len(mesh.surface().main_positions):
        pos, faces = refine_mesh(mesh, n_vertices)
        spec["target"] = str(directory / f"{t.stem}_{n_vertices}.obj")
        write_obj(Path(spec["target"]), pos, faces)
    return spec


# --------------------------------------------------------------------------------------------
# The child: one whole pipeline, then the measurements outside it.


def vm_hwm_bytes() -> int:
    """Peak resident set size of this process so far (Linux /proc; ru_maxrss elsewhere)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def run_pipeline(spec: dict, out_dir: Path) -> dict:
    """The whole job as a user runs it; returns stage times (s), counts and the peak memory."""
    st: dict[str, float] = {}
    t_all = t = time.perf_counter()
    rig, mesh = load_inputs(spec["source"], spec["source_arrays"], spec["target"])
    st["load"] = time.perf_counter() - t
    t = time.perf_counter()
    s_surf, t_surf = rig.surface(), mesh.surface()
    st["prepare_surfaces"] = time.perf_counter() - t
    # The baseline rows map at full resolution; the others as a user's run does (proxies above
    # cvp_rs.proxy.PROXY_ABOVE main-surface vertices).
    proxy_above = None if spec.get("full_resolution") else PROXY_ABOVE
    tr = cvp_rs.transfer(rig, mesh, spec["features"], proxy_above=proxy_above)
    times, cp = tr.report["times"], tr.report["cross_parameterization"]
    st["features"] = times["load"]  # surfaces are cached: feature parsing and snapping only
    for name, value in cp["times"].items():  # a stage the package adds later gets its own column
        st[CP_STAGES.get(name, "cp_" + name.replace(" ", "_"))] = float(value)
    st["cp_other"] = times["cross_parameterize"] - sum(float(v) for v in cp["times"].values())
    for name, value in times.items():
        if name not in ("load", "cross_parameterize"):
            st[name if name in ("volume_map", "weights_uv") else "tr_" + name] = float(value)
    t = time.perf_counter()
    tr.save(out_dir / "out.glb")
    st["write"] = time.perf_counter() - t
    total = time.perf_counter() - t_all
    return {
        "stages": st,
        "total": total,
        "cross_parameterize": times["cross_parameterize"],
        "peak_rss_pipeline": vm_hwm_bytes(),
        "source_raw_vertices": len(rig.positions),
        "source_vertices": len(s_surf.main_positions),
        "target_vertices": len(t_surf.main_positions),
        "source_faces": len(s_surf.main_faces),
        "target_faces": len(t_surf.main_faces),
        "features": len(tr.pairs),
        "proxy": tr.report["proxy"],
        "joints": rig.joint_count,
        "uv_seam_vertices_split": tr.report.get("uv_seam_vertices_split"),
        "working_vertices": cp.get("working_vertices"),
        "report_times": times,
        "cp_times": cp["times"],
        "_objects": (rig, mesh, tr),
    }


def measure_mvc(rig, eval_budget: int) -> dict:
    """MVC of the joints' bind positions against the source cage (the closed main surface, as
    ``CrossMap.map_points`` uses it): Rust vs the numpy reference, evaluations per second."""
    from test_bench_mvc import numpy_mvc_interpolate

    s = rig.surface()
    cv, cf = s.closed_positions, s.closed_faces
    x = rig.bind_positions
    rust = []
    for _ in range(3):
        t = time.perf_counter()
        ref = cvp_rs.mvc_interpolate(cv, cf, x, cv)
        rust.append(time.perf_counter() - t)
    builds, kept = [], []
    for _ in range(3):
        t = time.perf_counter()
        cage = cvp_rs.MvcCage(cv, cf)
        builds.append(time.perf_counter() - t)
        t = time.perf_counter()
        cage.interpolate(x, cv)
        kept.append(time.perf_counter() - t)
    k = int(min(len(x), max(1, math.ceil(eval_budget / len(cf)))))
    t = time.perf_counter()
    out = numpy_mvc_interpolate(cv, cf, x[:k], cv)
    t_np = time.perf_counter() - t
    diag = float(np.linalg.norm(cv.max(0) - cv.min(0)))
    return {
        "cage_faces": len(cf),
        "points": len(x),
        "rust_s": min(rust),
        "rust_evals_per_s": len(x) * len(cf) / min(rust),
        "cage_build_s": min(builds),
        "kept_s": min(kept),
        "numpy_points": k,
        "numpy_s": t_np,
        "numpy_evals_per_s": k * len(cf) / t_np,
        "max_diff_rel_bbox": float(np.abs(out - ref[:k]).max() / diag),
    }


def measure_smoothing(rig, mesh, pairs, iterations: int) -> dict:
    t = time.perf_counter()
    cm = cvp_rs.cross_parameterize(rig, mesh, pairs, migration_smoothing_sweeps=iterations)
    total = time.perf_counter() - t
    return {
        "iterations": iterations,
        "cross_parameterize_s": total,
        "smoothing_s": float(cm.stats["times"].get("smoothing", float("nan"))),
        "reverted": [bool(s.get("reverted")) for s in cm.stats.get("smoothing", [])],
        "migrated": [int(s.get("migrated", 0)) for s in cm.stats.get("smoothing", [])],
    }


def child_main(spec_path: str) -> None:
    spec = json.loads(Path(spec_path).read_text())
    import cvp_rs.gltf_writer  # noqa: F401  imports are not timed (pygltflib: ~80 ms on first save)

    res: dict = {"load_average_before": os.getloadavg()[0], "package": str(Path(cvp_rs.__file__).parent)}
    with tempfile.TemporaryDirectory(prefix="cvp-scaling-out-") as out:
        r = run_pipeline(spec, Path(out))
    rig, mesh, tr = r.pop("_objects")
    res.update(r)
    if spec.get("mvc_eval_budget"):
        res["mvc"] = measure_mvc(rig, spec["mvc_eval_budget"])
    if spec.get("smoothing_iterations"):
        try:
            res["smoothing"] = measure_smoothing(rig, mesh, tr.pairs, spec["smoothing_iterations"])
        except cvp_rs.CvpError as e:
            res["smoothing"] = {"error": f"{type(e).__name__}: {e}"}
    res["load_average_after"] = os.getloadavg()[0]
    print("RESULT " + json.dumps(res, default=float))


# --------------------------------------------------------------------------------------------
# The parent: fresh subprocesses, the table.


def run_child(spec: dict, directory: Path, timeout: float, package_dir: str | None = None) -> dict:
    path = directory / "spec.json"
    path.write_text(json.dumps(spec))
    env = dict(os.environ)
    first = [package_dir] if package_dir else []
    env["PYTHONPATH"] = os.pathsep.join([*first, str(HERE), str(ROOT / "tests"), env.get("PYTHONPATH", "")])
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", str(path)]
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, env=env, cwd=str(directory))
        t0 = time.monotonic()
        while True:
            pid, status, ru = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            if time.monotonic() - t0 > timeout:
                proc.kill()
                pid, status, ru = os.wait4(proc.pid, 0)
                break
            time.sleep(0.05)
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        stdout, stderr = out.read().decode(), err.read().decode()
    lines = [ln for ln in stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode == 0 and lines:
        res = json.loads(lines[-1][len("RESULT ") :])
    else:
        tail = [ln for ln in stderr.strip().splitlines() if ln.strip()]
        why = tail[-1] if tail else f"exit code {proc.returncode}"
        if time.monotonic() - t0 > timeout:
            why = f"timed out after {timeout:.0f} s"
        res = {"error": why, "returncode": proc.returncode}
    res["peak_rss_child"] = ru.ru_maxrss * 1024  # Linux: kB
    return res


def best_of(runs: list[dict]) -> dict:
    """Per-stage minimum over repeated runs (and the largest peak memory); errors win."""
    errors = [r for r in runs if "error" in r]
    if errors:
        return errors[0]
    out = dict(runs[0])
    keys = sorted({k for r in runs for k in r["stages"]})
    out["stages"] = {k: min(r["stages"][k] for r in runs if k in r["stages"]) for k in keys}
    for key in ("total", "cross_parameterize"):
        out[key] = min(r[key] for r in runs)
    for key in ("peak_rss_pipeline", "peak_rss_child"):
        out[key] = max(r[key] for r in runs)
    out["load_average_before"] = max(r["load_average_before"] for r in runs)
    out["load_average_after"] = max(r["load_average_after"] for r in runs)
    if "mvc" in out:
        best = max((r["mvc"] for r in runs), key=lambda m: m["rust_evals_per_s"])
        npb = max((r["mvc"] for r in runs), key=lambda m: m["numpy_evals_per_s"])
        out["mvc"] = dict(best, numpy_s=npb["numpy_s"], numpy_evals_per_s=npb["numpy_evals_per_s"])
    out["repeats"] = len(runs)
    return out


def stage_columns(rows: list[dict]) -> list[tuple[str, str]]:
    """STAGES, plus any stage a row reports that STAGES does not know (cp: before cp: other)."""
    known = {k for k, _ in STAGES}
    present = {k for r in rows if "stages" in r for k in r["stages"]}
    extra = sorted(present - known)
    # A stage no row reports (an older report's key) gets no column; "cp_other" and "write" stay.
    cols = [(k, lab) for k, lab in STAGES if k in present or k in ("cp_other", "write")]
    at = [k for k, _ in cols].index("cp_other")
    cols[at:at] = [(k, "cp: " + k[3:].replace("_", " ")) for k in extra if k.startswith("cp_")]
    at = [k for k, _ in cols].index("write")
    cols[at:at] = [
        (k, k[3:].replace("_", " ") if k.startswith("tr_") else k) for k in extra if k[:3] != "cp_"
    ]
    return cols


def fit_exponent(n, t) -> float:
    """Least-squares slope of log t against log n."""
    x, y = np.log(np.asarray(n, float)), np.log(np.asarray(t, float))
    return float(np.polyfit(x, y, 1)[0])


def fmt_s(x: float) -> str:
    if x != x:
        return "—"
    if x < 1:
        return f"{x * 1000:.1f} ms" if x < 0.1 else f"{x * 1000:.0f} ms"
    return f"{x:.2f} s" if x < 10 else f"{x:.1f} s"


def fmt_mb(b: float) -> str:
    return f"{b / 2**20:.0f} MB"


def short(pair: str) -> str:
    return pair[: -len(".json")].replace("__", " → ")


def render(
    meta: dict, series: dict, pairs: dict, smoothing_iterations: int, baseline: dict | None = None
) -> str:
    L: list[str] = []
    L.append("# Pipeline stages versus mesh size (issue 6)")
    L.append("")
    L.append(
        f"Generated by `{meta['command']}` on {meta['date']}: {meta['cpu']}, {meta['cores']} cores, "
        f"Python {meta['python']}, cvp_rs {meta['version']} (extension built {meta['extension_mtime']}), "
        f"commit {meta['commit']}; package: {meta['package']}. Load average (1 min) before the run "
        f"{meta['load_before']:.2f}, "
        f"after {meta['load_after']:.2f}; the per-row load is the 1-min average when that size's child "
        f"started and ended (the worst of the repeats): other jobs share the 2 cores. Every row is a "
        f"fresh subprocess; times are the per-stage minimum over {meta['repeat']} run(s), memory the "
        "largest. Imports are not timed."
    )
    L.append("")
    L.append(
        "Sizes: both main surfaces refined to N welded vertices by longest-edge bisection (surface "
        "unchanged, skin weights and UVs interpolated at the midpoints); a mesh already larger than N "
        "is used as it is. *load* = `load_rig` of the original .glb + the refined arrays (.npz) + "
        "`load_mesh` of the refined OBJ; *weld/repair* = `Surface` preparation of both meshes; "
        "*features* = feature parsing and snapping; *cp:* = the stages of `cross_parameterize` "
        "(`CrossMap.stats['times']`, *other* = the call minus those: conversion to Python); *MVC "
        "volume map* = `CrossMap.map_points` of the joints' bind positions (cage check, MVC, "
        "inside test, distance); *weights+UV* = the rest of `transfer`; *write* = `Transfer.save`. "
        "Peak memory = VmHWM of the child at the end of the pipeline (interpreter and inputs included)."
    )
    all_rows = [r for rows in series.values() for _, r in rows] + list(pairs.values())
    columns = stage_columns(all_rows)
    labels = [lab for _, lab in columns]
    for pair, rows in series.items():
        L.append("")
        L.append(f"## {short(pair)}, refined")
        L.append("")
        L.append("| N | vertices src / tgt | " + " | ".join(labels) + " | total | peak memory | load avg |")
        L.append("|" + "---|" * (len(labels) + 5))
        for n, r in rows:
            if "error" in r:
                L.append(f"| {n // 1000}k | — | FAILED: `{r['error']}` " + "| " * (len(labels) + 2) + "|")
                continue
            cells = [fmt_s(r["stages"].get(k, float("nan"))) for k, _ in columns]
            L.append(
                f"| {n // 1000}k | {r['source_vertices']} / {r['target_vertices']} | "
                + " | ".join(cells)
                + f" | **{fmt_s(r['total'])}** | {fmt_mb(r['peak_rss_pipeline'])} | "
                f"{r['load_average_before']:.2f}–{r['load_average_after']:.2f} |"
            )
    # Growth exponents.
    L.append("")
    L.append("## Growth exponents")
    L.append("")
    L.append(
        "Least-squares slope b of log t against log N, N = source + target main-surface vertices "
        f"(t ∝ N^b), over all refined sizes that succeeded and over those ≥ {UPPER_FIT // 1000}k (where "
        "fixed costs matter less). *N log N* is the slope a pure N log N cost shows over the same N "
        "(b near it is consistent with N log N, b near 1 with linear). Stages under 5 ms at every "
        "size are timer noise and marked as such."
    )
    L.append("")
    ok_series = {p: [(n, r) for n, r in rows if "error" not in r] for p, rows in series.items()}
    ranges = (("all", 0), (f"≥ {UPPER_FIT // 1000}k", UPPER_FIT))
    heads = [f"b {rng}, {short(p)}" for p in ok_series for rng, _ in ranges]
    L.append("| stage | " + " | ".join(heads) + " |")
    L.append("|---|" + "---|" * len(heads))

    def fit_cells(key: str) -> list[str]:
        cells = []
        for rows in ok_series.values():
            for _, lo in ranges:
                sel = [r for n, r in rows if n >= lo]
                ns = [r["source_vertices"] + r["target_vertices"] for r in sel]
                if key == "nlogn":
                    ts = [x * math.log(x) for x in ns]
                else:
                    ts = [r["total"] if key == "total" else r["stages"].get(key, float("nan")) for r in sel]
                if len(ns) < 2 or not all(t > 0 for t in ts):
                    cells.append("—")
                    continue
                cells.append(f"{fit_exponent(ns, ts):.2f}" + (" (noise)" if max(ts) < 0.005 else ""))
        return cells

    for key, label in [*columns, ("total", "**total**"), ("nlogn", "*N log N* (reference)")]:
        L.append(f"| {label} | " + " | ".join(fit_cells(key)) + " |")
    # Memory goal.
    L.append("")
    L.append("## Memory goal: peak ≤ 2 GB for a 200k-vertex pair")
    L.append("")
    for p, rows in series.items():
        at = [r for n, r in rows if n == MEMORY_GOAL_SIZE]
        if not at:
            L.append(f"- {short(p)}: not measured (no 200k size in this run).")
        elif "error" in at[0]:
            L.append(f"- {short(p)}: not measured, the 200k run failed: `{at[0]['error']}`.")
        else:
            r = at[0]
            met = r["peak_rss_pipeline"] <= MEMORY_GOAL_BYTES
            L.append(
                f"- {short(p)} ({r['source_vertices']} / {r['target_vertices']} vertices): "
                f"{'**met**' if met else '**not met**'}, peak {fmt_mb(r['peak_rss_pipeline'])} "
                f"({r['peak_rss_pipeline'] / 2**30:.2f} GiB) at the end of the pipeline; "
                f"{fmt_mb(r['peak_rss_child'])} for the whole child including the extra measurements."
            )
    L.extend(render_time_goal(series, baseline or {}))
    # MVC against numpy.
    L.append("")
    L.append("## MVC stage against the numpy reference")
    L.append("")
    L.append(
        "Same cage (the source's closed main surface, as `map_points` uses it) and points (the joints' "
        "bind positions), same run. One evaluation = one point against one triangle. *stage* = the "
        "pipeline's volume-map time (includes the cage check, inside test and distance); "
        "*mvc_interpolate* = best of 3 calls (cage checked in each); *MvcCage* = building the kept cage "
        "once, *kept interpolate* = its `interpolate` (best of 3); numpy = `numpy_mvc_interpolate` of "
        "benches/test_bench_mvc.py (closed form vectorized over faces, one point at a time) on the "
        "first k joints. *diff* = max |Rust − numpy| / bbox diagonal on those k points."
    )
    L.append("")
    L.append(
        "| pair | N | cage faces | joints | stage | stage evals/s | mvc_interpolate | evals/s | "
        "MvcCage | kept interpolate | kept evals/s | "
        "numpy (k points) | numpy evals/s | ratio stage / numpy | ratio mvc_interpolate / numpy | "
        "ratio kept / numpy | diff |"
    )
    L.append("|" + "---|" * 17)
    mvc_rows = [(short(p), f"{n // 1000}k", r) for p, rows in series.items() for n, r in rows]
    mvc_rows += [(short(p), "orig.", r) for p, r in pairs.items()]
    for name, n, r in mvc_rows:
        if "error" in r or "mvc" not in r:
            continue
        m = r["mvc"]
        # The volume map is timed on its own only by reports that have it (now inside "transfer").
        stage_s = r["stages"].get("volume_map", float("nan"))
        stage_eps = m["points"] * m["cage_faces"] / stage_s
        kept_eps = m["points"] * m["cage_faces"] / m["kept_s"]
        L.append(
            f"| {name} | {n} | {m['cage_faces']} | {m['points']} | {fmt_s(stage_s)} | "
            f"{stage_eps / 1e6:.1f} M | {fmt_s(m['rust_s'])} | {m['rust_evals_per_s'] / 1e6:.1f} M | "
            f"{fmt_s(m['cage_build_s'])} | {fmt_s(m['kept_s'])} | {kept_eps / 1e6:.1f} M | "
            f"{fmt_s(m['numpy_s'])} ({m['numpy_points']}) | {m['numpy_evals_per_s'] / 1e6:.2f} M | "
            f"{stage_eps / m['numpy_evals_per_s']:.1f}× | "
            f"{m['rust_evals_per_s'] / m['numpy_evals_per_s']:.1f}× | "
            f"{kept_eps / m['numpy_evals_per_s']:.1f}× | {m['max_diff_rel_bbox']:.1e} |"
        )
    # Smoothing.
    if smoothing_iterations:
        L.append("")
        L.append(f"## Smoothing ({smoothing_iterations} iterations, outside the default pipeline)")
        L.append("")
        L.append(
            "One extra `cross_parameterize(..., smoothing_iterations=n)` per size after the pipeline; "
            "*smoothing* = its `stats['times']['smoothing']`, *reverted* = smoothing undone on "
            "(source, target) because it flipped triangles."
        )
        L.append("")
        L.append("| pair | N | smoothing | cross_parameterize with smoothing | migrated | reverted |")
        L.append("|---|---|---|---|---|---|")
        for name, n, r in mvc_rows:
            sm = r.get("smoothing")
            if sm is None:
                continue
            if "error" in sm:
                L.append(f"| {name} | {n} | FAILED: `{sm['error']}` | | | |")
                continue
            L.append(
                f"| {name} | {n} | {fmt_s(sm['smoothing_s'])} | {fmt_s(sm['cross_parameterize_s'])} | "
                f"{sm['migrated']} | {sm['reverted']} |"
            )
    # Test-data pairs against the paper.
    if pairs:
        L.append("")
        L.append("## Test-data pairs against the paper (Chang et al., Table 1)")
        L.append("")
        L.append(
            "The paper: "
            + "; ".join(
                f"{n} {a}/{b} vertices, {u} features, {p:.0f} s partitioning + {q:.0f} s parameterization"
                for n, a, b, u, p, q in PAPER
            )
            + " (Pentium 4 3.4 GHz, one "
            "core). Different models of similar size (2–7k vertices): the ratio is against the paper's "
            "fastest row (dog → cat, 117 s for partitioning + parameterization), so it is a lower "
            "bound over the three rows; the hardware differs by ~20 years and 2 cores."
        )
        L.append("")
        fastest = min(p + q for *_, p, q in PAPER)
        L.append(
            "| pair | vertices src / tgt (main) | features | cross_parameterize | whole pipeline | "
            "peak memory | paper ÷ cross_parameterize | paper ÷ whole pipeline |"
        )
        L.append("|---|---|---|---|---|---|---|---|")
        for p, r in pairs.items():
            if "error" in r:
                L.append(f"| {short(p)} | FAILED: `{r['error']}` | | | | | | |")
                continue
            L.append(
                f"| {short(p)} | {r['source_vertices']} / {r['target_vertices']} | {r['features']} | "
                f"{fmt_s(r['cross_parameterize'])} | {fmt_s(r['total'])} | "
                f"{fmt_mb(r['peak_rss_pipeline'])} | "
                f"≥ {fastest / r['cross_parameterize']:.0f}× | ≥ {fastest / r['total']:.0f}× |"
            )
    L.append("")
    return "\n".join(L)


def render_time_goal(series: dict, baseline: dict) -> list[str]:
    """The time goals of issue 19 and the proxies' speed-up against full resolution (same run)."""
    L = ["", "## Time goal: a 100k pair ≤ 5 s, a 200k pair ≤ 10 s (whole pipeline, 2 cores)", ""]
    L.append(
        f"Above {PROXY_ABOVE} main-surface vertices the completion and the cross-parameterization run on "
        f"{PROXY_VERTICES}-vertex proxies (`docs/method.md` §1.4; *proxy* = decimating both, in parallel), "
        "the joints, weights and UVs on the full meshes. *Full resolution* = the same pipeline with "
        "`proxy_above=None` (`--full-resolution`), in the same run: the baseline."
    )
    L.append("")
    L.append("| pair | N | with proxies | full resolution | full ÷ proxies | goal | |")
    L.append("|---|---|---|---|---|---|---|")
    for p, rows in series.items():
        base = dict(baseline.get(p, []))
        for n, r in rows:
            if "error" in r:
                continue
            b = base.get(n)
            full = fmt_s(b["total"]) if b and "error" not in b else ("failed" if b else "—")
            ratio = f"{b['total'] / r['total']:.1f}×" if b and "error" not in b else "—"
            goal = TIME_GOALS.get(n)
            verdict = "" if goal is None else ("**met**" if r["total"] <= goal else "**not met**")
            L.append(
                f"| {short(p)} | {n // 1000}k | {fmt_s(r['total'])} | {full} | {ratio} | "
                f"{'—' if goal is None else f'≤ {goal:.0f} s'} | {verdict} |"
            )
    return L


def _meta(args) -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", "python", "rust"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
        commit += " (python/ or rust/ modified in the working tree)" if dirty else ""
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    so = next(Path(cvp_rs.__file__).parent.glob("_core*.so"), None)
    return {
        "command": "python benches/scaling.py " + " ".join(args),
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "version": cvp_rs.__version__,
        "extension_mtime": time.strftime("%Y-%m-%d %H:%M", time.localtime(so.stat().st_mtime)) if so else "?",
        "commit": commit,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-vertices", type=int, default=max(SIZES), help="largest size (default 200000)")
    ap.add_argument("--sizes", type=lambda s: [int(x) for x in s.split(",")], default=list(SIZES))
    ap.add_argument("--series", action="append", choices=PAIRS, help="refined pair (repeatable)")
    ap.add_argument("--repeat", type=int, default=2, help="fresh runs per size (per-stage minimum)")
    ap.add_argument("--smoothing-iterations", type=int, default=SMOOTHING_ITERATIONS, help="0: skip")
    ap.add_argument("--skip-pairs", action="store_true", help="skip the unrefined test-data pairs")
    ap.add_argument(
        "--baseline-max",
        type=int,
        default=BASELINE_MAX,
        help="also run the pipeline at full resolution (no proxy) at sizes up to this (0: none)",
    )
    ap.add_argument("--timeout", type=float, default=1800.0, help="seconds per child")
    ap.add_argument(
        "--no-snapshot",
        action="store_true",
        help="children import the installed package (default: a copy taken at start, so that a rebuild "
        "during the run cannot mix two builds)",
    )
    ap.add_argument("--out", type=Path, default=HERE / "results" / "scaling.md")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    raw = sys.argv[1:] if argv is None else argv
    args = ap.parse_args(raw)
    require_data()
    if args.child:
        child_main(args.child)
        return 0
    out = args.out.resolve()
    if HERE / "results" not in out.parents:
        ap.error(f"--out must be under {HERE / 'results'}")
    sizes = sorted(n for n in set(args.sizes) if n <= args.max_vertices)
    series_names = args.series or list(SERIES)
    meta = _meta(raw)
    meta["repeat"] = args.repeat
    meta["load_before"] = os.getloadavg()[0]

    snapshot = None if args.no_snapshot else tempfile.TemporaryDirectory(prefix="cvp-scaling-pkg-")
    if snapshot is not None:
        pkg = Path(cvp_rs.__file__).parent
        shutil.copytree(pkg, Path(snapshot.name) / "cvp_rs", ignore=shutil.ignore_patterns("__pycache__"))
        meta["package"] = f"a copy of {pkg} taken at the start (children import it)"
    else:
        meta["package"] = f"{Path(cvp_rs.__file__).parent} as installed"

    def one(pair: str, n: int | None, full_resolution: bool = False) -> dict:
        runs = []
        with tempfile.TemporaryDirectory(prefix="cvp-scaling-") as d:
            spec = make_inputs(pair, n, Path(d))
            spec.update(mvc_eval_budget=MVC_NUMPY_EVALS, smoothing_iterations=args.smoothing_iterations)
            if full_resolution:
                spec.update(full_resolution=True, mvc_eval_budget=0, smoothing_iterations=0)
            for _ in range(args.repeat):
                runs.append(run_child(spec, Path(d), args.timeout, snapshot and snapshot.name))
                if "error" in runs[-1]:
                    break
        r = best_of(runs)
        label = (f"{n // 1000}k" if n else "original") + (" full resolution" if full_resolution else "")
        msg = f"FAILED {r['error']}" if "error" in r else f"total {fmt_s(r['total'])}"
        print(f"{short(pair)} {label}: {msg}", file=sys.stderr, flush=True)
        return r

    series = {p: [(n, one(p, n)) for n in sizes] for p in series_names}
    baseline = {p: [(n, one(p, n, True)) for n in sizes if n <= args.baseline_max] for p in series_names}
    pairs = {} if args.skip_pairs else {p: one(p, None) for p in PAIRS}
    meta["load_after"] = os.getloadavg()[0]
    if snapshot is not None:
        snapshot.cleanup()
    if _meta(raw)["extension_mtime"] != meta["extension_mtime"]:
        meta["extension_mtime"] += "; the installed package was rebuilt during the run" + (
            ", rows may mix two builds" if snapshot is None else ", the children used the copy"
        )
    text = render(meta, series, pairs, args.smoothing_iterations, baseline)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    out.with_suffix(".json").write_text(
        json.dumps(
            {"meta": meta, "series": series, "baseline": baseline, "pairs": pairs},
            indent=1,
            default=float,
            sort_keys=True,
        )
    )
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
