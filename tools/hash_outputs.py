"""Hashes of every output array of cvp_rs.transfer (and its cross map) on the test-data pairs, and of
the demo's glb: the check that a refactor changed no bit.

Usage: ``python tools/hash_outputs.py OUT.json`` before and after, then ``diff`` the two files; the
arrays themselves go to ``OUT.npz`` for measuring a difference that is expected.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import tempfile
from pathlib import Path

import cvp_rs
import numpy as np
from cvp_rs.examples import example_path

DATA = Path(os.environ.get("CVP_TEST_DATA") or Path(__file__).resolve().parents[1] / "tests" / "data")


def digest(a: np.ndarray | None) -> str | None:
    if a is None:
        return None
    a = np.ascontiguousarray(a)
    return hashlib.sha256(a.dtype.str.encode() + str(a.shape).encode() + a.tobytes()).hexdigest()[:16]


def glb_digest(tr: cvp_rs.Transfer) -> str:
    with tempfile.TemporaryDirectory() as td:
        return hashlib.sha256(tr.save(Path(td) / "out.glb").read_bytes()).hexdigest()[:16]


def outputs(tr: cvp_rs.Transfer) -> dict[str, np.ndarray | None]:
    cm = tr.cross_map
    return {
        "base_triangles": cm.base_triangles,
        "path_ends": cm.path_ends,
        "source_paths": np.concatenate(cm.source_paths),
        "target_paths": np.concatenate(cm.target_paths),
        "source_patch": cm.source_patch,
        "target_patch": cm.target_patch,
        "t2s_face": cm.target_to_source.face,
        "t2s_bary": cm.target_to_source.bary,
        "s2t_face": cm.source_to_target.face,
        "s2t_bary": cm.source_to_target.bary,
        "joints": tr.joints,
        "inside": tr.joint_inside,
        "dist": tr.joint_distance,
        "armature": tr.armature,
        "bind": tr.bind,
        "wj": tr.weight_joints,
        "w": tr.weights,
        "uv": tr.uv,
        "faces": tr.faces,
        "vout": tr.vertex_of_output,
    }


def main(out: str) -> None:
    hashes: dict[str, object] = {}
    arrays: dict[str, np.ndarray] = {}
    for f in sorted((DATA / "features").glob("*.json")):
        s, t = f.stem.split("__")
        src = next((DATA / "sources").glob(s + ".*"))
        tgt = next((DATA / "targets").glob(t + ".*"))
        tr = cvp_rs.transfer(src, tgt, f)
        arr = outputs(tr)
        hashes[f.name] = {k: digest(v) for k, v in arr.items()} | {"glb": glb_digest(tr)}
        arrays |= {f"{f.stem}/{k}": v for k, v in arr.items() if v is not None}
    demo = cvp_rs.transfer(example_path("source"), example_path("target"), example_path("features"))
    hashes["demo_glb"] = glb_digest(demo)
    np.savez(out.removesuffix(".json") + ".npz", **arrays)
    Path(out).write_text(json.dumps(hashes, indent=1, sort_keys=True))
    print("wrote", out)


if __name__ == "__main__":
    main(sys.argv[1])
