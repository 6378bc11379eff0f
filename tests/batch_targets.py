"""Crowd targets for the batch tests and benchmark: copies of one real target, remeshed and warped
as the quality benchmark builds its targets (benches/quality.py), each written as an OBJ with a
feature file whose target endpoints follow the target's vertices (integer indices)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from data_paths import FEATURES, SOURCES, TARGETS

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benches"))

#: The small real pair the crowd tests and benchmark clone: Fox (24 joints, 3 clips) onto the
#: static Husky (962 vertices), about 0.3 s a transfer.
SOURCE = SOURCES / "Fox.glb"
TARGET = TARGETS / "Quaternius_Husky_static.obj"
PAIR_FEATURES = FEATURES / "Fox__Quaternius_Husky_static.json"
# (warp, strength parameter, remeshed): the kinds of target cycled through.
KINDS = [
    ("identity", 0.0, False),
    ("limbs_longer", 0.25, False),
    ("belly", 0.3, True),
    ("head", 0.3, False),
    ("legs_shorter", 0.2, True),
    ("identity", 0.0, True),
]


def write_obj(path: Path, v: np.ndarray, f: np.ndarray) -> None:
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in v.tolist()]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f.tolist()]
    path.write_text("\n".join(lines) + "\n")


def _frame_coords(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The Husky stands Z-up facing −Y: (x, y, z) → (x, z, −y) puts it Y-up facing +Z, where the
    quality benchmark's warps are defined, and back."""
    to = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])
    return to, to.T


def make_targets(folder: Path, count: int, seed: int = 7) -> list[tuple[Path, Path]]:
    """`count` targets (OBJ, feature file) in `folder`, cycling through :data:`KINDS`; target k
    is also moved by a random similarity (seed + k). Deterministic."""
    import cvp_rs
    import quality

    rig = cvp_rs.load_rig(SOURCE)
    mesh = cvp_rs.load_mesh(TARGET)
    pairs = cvp_rs.load_features(PAIR_FEATURES, rig, mesh)
    doc = json.loads(PAIR_FEATURES.read_text())
    to, back = _frame_coords(mesh.positions)
    v0 = mesh.positions @ to.T
    f0 = np.asarray(mesh.faces, dtype=np.int64)
    fr = quality.Frame(v0)
    remeshed = None
    out = []
    for k in range(count):
        warp, s, remesh = KINDS[k % len(KINDS)]
        if remesh:
            if remeshed is None:
                remeshed = quality.remesh(v0, f0)
            v, f = remeshed
        else:
            v, f = v0, f0
        phi = quality.WARPS[warp][0](fr, s)
        rng = np.random.default_rng(seed + k)
        sim = quality.random_similarity(rng, fr.h)
        moved = quality.apply(sim, phi(v)) @ back.T
        # Feature endpoints: the vertex nearest to where each original target endpoint went.
        images = quality.apply(sim, phi(v0[pairs.target_vertex])) @ back.T
        idx = [int(np.argmin(((moved - p) ** 2).sum(1))) for p in images]
        name = f"husky_{k:02d}_{warp}{'_remeshed' if remesh else ''}"
        obj = folder / f"{name}.obj"
        write_obj(obj, moved, f)
        feats = folder / f"{name}.json"
        data = {
            "format": "cvp-features/1",
            "pairs": [
                {"name": p["name"], "source": p["source"], "target": t} for p, t in zip(doc["pairs"], idx)
            ],
        }
        feats.write_text(json.dumps(data, indent=1))
        out.append((obj, feats))
    return out
