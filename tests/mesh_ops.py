"""Mesh operations shared by tests and benches."""

from __future__ import annotations

import numpy as np


def midpoint_subdivide(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Splits every triangle into 4 at its edge midpoints: the surface does not move, the original
    vertices keep their indices, closed oriented meshes stay closed and oriented."""
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    uniq, inv = np.unique(e, axis=0, return_inverse=True)
    mids = len(v) + inv.reshape(3, -1).T  # (F, 3): midpoints of (01, 12, 20)
    nv = np.vstack([v, (v[uniq[:, 0]] + v[uniq[:, 1]]) / 2])
    a, b, c = f.T
    ab, bc, ca = mids.T
    nf = np.concatenate([np.stack(x, 1) for x in ([a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca])])
    return nv, nf
