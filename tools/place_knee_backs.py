"""Adds the backs of the knees as feature pairs to a humanoid feature file (the demo's file).

python tools/place_knee_backs.py SOURCE TARGET FEATURES OUT.json

Both characters must stand upright and carry the features ``head_top``, ``face_front``,
``head_back``, ``l_/r_shoulder``, ``l_/r_heel`` and ``l_/r_knee`` (the kneecaps). Rule, per side
and per mesh: among the vertices within 2 % of the character's height (``head_top`` to the
heel) of the knee feature's height and laterally nearer to that knee than to the other one, the
most posterior: the hollow behind the knee. Why: with only the kneecap pinned, nothing ties the
back of the knee, and the base triangles over the calf may close across to the other leg or run
from the knee down to the heel. In Knight → SMPL the knight's left-knee ring then maps to SMPL's
ankle (y 0.13–0.17) and its LowerLeg.L joint lands at y 0.21, with the right one at 0.61.
"""

from __future__ import annotations

import sys

import numpy as np

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from place_armpits import _axes, add_side_pairs  # noqa: E402


def knee_back(positions: np.ndarray, names: dict[str, np.ndarray], side: str) -> np.ndarray:
    """The back-of-knee point for side "l" or "r" by the module's rule."""
    up, lat, depth = _axes(names)
    knee, other = names[side + "_knee"], names[("r" if side == "l" else "l") + "_knee"]
    front = np.sign(names["face_front"][depth] - names["head_back"][depth])
    height = abs(names["head_top"][up] - names[side + "_heel"][up])
    p = positions
    near = (np.abs(p[:, up] - knee[up]) < 0.02 * height) & (
        np.abs(p[:, lat] - knee[lat]) < np.abs(p[:, lat] - other[lat])
    )
    cand = np.flatnonzero(near)
    if len(cand) == 0:
        raise SystemExit(f"no back-of-knee candidate on the {side} side")
    return p[cand[np.argmin(front * p[cand, depth])]]


def main(src_path: str, tgt_path: str, feat_path: str, out: str) -> None:
    add_side_pairs(src_path, tgt_path, feat_path, out, "_knee_back", knee_back)


if __name__ == "__main__":
    main(*sys.argv[1:5])
