"""Seeded mutation fuzz of a real glb: every mutant loads or raises a named CvpError.

The default run does a few thousand mutations; ``-m slow`` (or CVP_FUZZ_ITERATIONS=N) runs more.
A failure names the seed and mutation so it can be replayed with ``mutate(seed, i)``.
"""

from __future__ import annotations

import copy
import functools
import importlib.util
import os
import random
from pathlib import Path

import cvp_rs
import numpy as np
import pytest
from data_paths import SOURCES
from gltf_edit import join_glb, split_glb

# Every test here reads the real models (data_checks.py fails them with one message without).
pytestmark = pytest.mark.needs_data

SEED = 20261213


def _paths(node, prefix=()):
    """All addressable places in the JSON tree (dict keys and list items)."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield (*prefix, k)
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield (*prefix, i)
            yield from _paths(v, (*prefix, i))


@functools.cache
def _base() -> tuple[bytes, dict, bytes, list]:
    """The Fox glb, its JSON and binary chunks, and the JSON places to mutate; read on first use,
    not at import, so that collection works without the test data."""
    raw = (SOURCES / "Fox.glb").read_bytes()
    doc, blob = split_glb(raw)
    return raw, doc, blob, [p for p in _paths(doc) if "images" not in p and p[:1] != ("asset",)]


def _weird_value(rng: random.Random, old):
    if isinstance(old, bool) or not isinstance(old, (int, float)):
        return rng.choice([None, "x", [], {}, 0, -1, 1.5, [0, 0, 0]])
    return rng.choice(
        [
            0,
            -1,
            1,
            old + 1,
            old - 1,
            old * 2,
            2**31,
            2**32 + 1,
            2**53,
            -(2**31),
            3.5,
            float(old) + 0.25,
            "7",
            None,
        ]
    )


def mutate(seed: int, i: int) -> bytes:
    BASE, BASE_DOC, BASE_BIN, DOC_PATHS = _base()
    rng = random.Random(seed * 1_000_003 + i)
    kind = rng.random()
    if kind < 0.6:  # structural: edit the JSON chunk
        doc = copy.deepcopy(BASE_DOC)
        blob = BASE_BIN
        for _ in range(rng.choice([1, 1, 1, 2, 3])):
            path = rng.choice(DOC_PATHS)
            parent = doc
            try:
                for k in path[:-1]:
                    parent = parent[k]
                last = path[-1]
                old = parent[last]
            except (KeyError, IndexError, TypeError):
                continue
            op = rng.random()
            if op < 0.6:
                parent[last] = _weird_value(rng, old)
            elif op < 0.8 and isinstance(parent, dict):
                del parent[last]
            elif isinstance(parent, list) and parent:
                parent.append(copy.deepcopy(rng.choice(parent)))
            else:
                parent[last] = copy.deepcopy(old)
        if rng.random() < 0.1:
            blob = blob[: rng.randrange(len(blob))]
        return join_glb(doc, blob)
    if kind < 0.9:  # values: flip bytes of the binary chunk
        blob = bytearray(BASE_BIN)
        for _ in range(rng.randint(1, 32)):
            blob[rng.randrange(len(blob))] = rng.randrange(256)
        return join_glb(BASE_DOC, bytes(blob))
    data = bytearray(BASE)  # container: truncate or corrupt the raw file
    if rng.random() < 0.5:
        return bytes(data[: rng.randrange(len(data))])
    for _ in range(rng.randint(1, 8)):
        data[rng.randrange(min(len(data), 4096))] = rng.randrange(256)
    return bytes(data)


def _check_loaded(rig: cvp_rs.Rig) -> None:
    assert np.isfinite(rig.positions).all()
    assert rig.faces.min() >= 0 and rig.faces.max() < len(rig.positions)
    assert rig.joints.max() < rig.joint_count
    assert np.isfinite(rig.weights).all() and (rig.weights >= 0).all()
    assert np.isfinite(rig.inverse_bind_matrices).all()


def _run(tmp_path, n: int) -> dict:
    path = tmp_path / "mutant.glb"
    outcomes = {"loaded": 0, "rejected": 0}
    for i in range(n):
        path.write_bytes(mutate(SEED, i))
        for loader in (cvp_rs.load_rig, cvp_rs.load_mesh):
            try:
                obj = loader(path)
            except cvp_rs.InternalError as e:  # a caught Rust panic is a bug
                pytest.fail(f"mutate({SEED}, {i}) with {loader.__name__}: {e}")
            except cvp_rs.CvpError as e:
                assert "mutant.glb" in str(e), f"mutate({SEED}, {i}): message does not name the file: {e}"
                outcomes["rejected"] += 1
                continue
            except Exception as e:  # noqa: BLE001 - anything else escaping is the bug we look for
                pytest.fail(f"mutate({SEED}, {i}) with {loader.__name__}: {type(e).__name__}: {e}")
            if isinstance(obj, cvp_rs.Rig):
                _check_loaded(obj)
            outcomes["loaded"] += 1
    return outcomes


def test_fuzz_fox_glb(tmp_path):
    n = int(os.environ.get("CVP_FUZZ_ITERATIONS", "3000"))
    out = _run(tmp_path, n)
    # The fuzz must exercise both paths, or it tests nothing.
    assert out["loaded"] > 0.05 * n and out["rejected"] > 0.3 * n, out


@pytest.mark.slow
def test_fuzz_fox_glb_long(tmp_path):
    out = _run(tmp_path, int(os.environ.get("CVP_FUZZ_LONG_ITERATIONS", "50000")))
    assert out["rejected"] > 0


def _fuzz_inputs(target: str) -> list[Path]:
    root = Path(__file__).parent / "fuzz"
    files = sorted(
        p
        for kind in ("corpus", "regressions")
        for p in (root / kind / target).glob("*")
        if p.name != "README.md"
    )
    assert len(files) >= 10, f"only {len(files)} fuzz inputs for {target} under {root}"
    return files


def test_feature_fuzz_inputs_load_or_raise_a_cvp_error():
    """The corpus and every crash of the feature-reader fuzz (tests/fuzz/fuzz_features.py) replayed:
    each input loads or raises a CvpError that names the file (the Rust readers' inputs are
    replayed by rust/cvp-core/tests/fuzz_inputs.rs)."""
    spec = importlib.util.spec_from_file_location(
        "fuzz_features", Path(__file__).parent / "fuzz" / "fuzz_features.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    check = mod.Checker()
    loaded = sum(check(p.read_bytes()) for p in _fuzz_inputs("features"))
    assert loaded > 0, "no fuzz input loads: the corpus exercises only the error paths"
