"""Adds armpit feature pairs to a humanoid feature file (how the bundled demo's file was made).

python tools/place_armpits.py SOURCE TARGET FEATURES OUT.json

Both characters must stand upright with their arms raised sideways (T- or A-pose) and carry the
features ``chest``, ``upper_back``, ``l_/r_shoulder`` and ``l_/r_elbow``. Rule, per side and per
mesh: in the slab halfway in depth between ``chest`` and ``upper_back`` (±20 % of their
half-distance), among the vertices below the elbow feature and lateral of 30 % of the shoulder's
offset, take the one maximizing height − 0.3 · lateral offset: the concave corner where the
torso's side meets the underside of the arm. Without a feature there, the base triangles that
join the arm to the torso differ in area between characters of different build (Knight vs.
SMPL: 1.6 % vs 9.5 % of the surface), and the arm's weights spread onto the chest.
"""

from __future__ import annotations

import json
import sys

import cvp_rs
import numpy as np


def _axes(names: dict[str, np.ndarray]) -> tuple[int, int, int]:
    """(up, lateral, depth) axes from the features: up = head_top − feet, lateral = l − r."""
    up_v = names["head_top"] - 0.5 * (names["l_heel"] + names["r_heel"])
    lat_v = names["l_shoulder"] - names["r_shoulder"]
    up, lat = int(np.argmax(np.abs(up_v))), int(np.argmax(np.abs(lat_v)))
    depth = ({0, 1, 2} - {up, lat}).pop()
    return up, lat, depth


def armpit(positions: np.ndarray, names: dict[str, np.ndarray], side: str) -> np.ndarray:
    up, lat, depth = _axes(names)
    up_sign = np.sign(names["head_top"][up] - names["l_heel"][up])
    lat_sign = np.sign(names["l_shoulder"][lat] - names["r_shoulder"][lat]) * (1 if side == "l" else -1)
    chest, back = names["chest"], names["upper_back"]
    elbow, shoulder = names[side + "_elbow"], names[side + "_shoulder"]
    mid = 0.5 * (chest[depth] + back[depth])
    half = 0.5 * abs(chest[depth] - back[depth])
    height = up_sign * positions[:, up]
    lateral = lat_sign * positions[:, lat]
    ok = (
        (np.abs(positions[:, depth] - mid) < 0.2 * half)
        & (height < up_sign * elbow[up] - 0.05 * abs(elbow[lat]))
        & (lateral > 0.3 * abs(shoulder[lat]))
    )
    cand = np.flatnonzero(ok)
    if len(cand) == 0:
        raise SystemExit(f"no armpit candidate on the {side} side")
    return positions[cand[np.argmax(height[cand] - 0.3 * lateral[cand])]]


def add_side_pairs(src_path: str, tgt_path: str, feat_path: str, out: str, suffix: str, rule) -> None:
    """Appends ``l<suffix>`` and ``r<suffix>`` pairs, each endpoint ``rule(positions, named
    feature points, side)`` on its mesh, to the feature file and writes it to `out`."""
    src, tgt = cvp_rs.load_rig(src_path), cvp_rs.load_mesh(tgt_path)
    with open(feat_path, encoding="utf-8") as f:
        doc = json.load(f)
    if any(p["name"].endswith(suffix) for p in doc["pairs"]):
        raise SystemExit(f"{feat_path}: already has {suffix} features")
    points = {}
    for key, mesh in (("source", src), ("target", tgt)):
        names = {p["name"]: np.asarray(p[key], dtype=float) for p in doc["pairs"]}
        for side in "lr":
            points[side, key] = [float(x) for x in rule(mesh.positions, names, side)]
    for side in "lr":
        doc["pairs"].append(
            {"name": side + suffix, "source": points[side, "source"], "target": points[side, "target"]}
        )
    with open(out, "w", encoding="utf-8") as f:
        json.dump(doc, f, indent=1)
        f.write("\n")
    print(out, len(doc["pairs"]), "pairs")


def main(src_path: str, tgt_path: str, feat_path: str, out: str) -> None:
    add_side_pairs(src_path, tgt_path, feat_path, out, "_armpit", armpit)


if __name__ == "__main__":
    main(*sys.argv[1:5])
