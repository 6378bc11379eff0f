"""Re-places a rigged humanoid source's knee and hip features at its leg joints (the demo's file).

python tools/place_leg_features.py SOURCE.glb FEATURES IN_PLACE_OR_OUT.json

Why: in the test data's Knight → SMPL file the knight's ``l_knee``/``r_knee`` points sit on the top of
the thigh (61 % UpperLeg weight, just under the hip joint) and ``l_hip``/``r_hip`` at the waist
(77 % Abdomen), while SMPL's are at its knees and hips. Each base triangle is mapped onto its
partner, so the knight's hip joints land at SMPL's knees (y ≈ 0.57 instead of ≈ 0.85) and the
legs come out compressed.

Rule, per side, on the source only (the target's points are kept): with L the rest length from
the Foot joint to the UpperLeg joint, ``knee`` = among the vertices whose strongest influence is
that side's UpperLeg or LowerLeg and that lie within 0.1 L of the LowerLeg joint's height, the
most frontal one (towards ``face_front``): the kneecap; ``hip`` = among all vertices within 0.1 L
of the UpperLeg joint's height, the most lateral one on that side: the side of the pelvis, where
the test data's file puts SMPL's hip points. Axes come from the features as in place_armpits.py.
"""

from __future__ import annotations

import json
import sys

import cvp_rs
import numpy as np

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from place_armpits import _axes  # noqa: E402


def leg_points(rig: cvp_rs.Rig, names: dict[str, np.ndarray], side: str) -> tuple[np.ndarray, np.ndarray]:
    """(knee, hip) source points for side "l" or "r" by the module's rule."""
    up, lat, depth = _axes(names)
    p = rig.positions
    joints = list(rig.joint_names)
    s = side.upper()
    bind = {b: rig.bind_positions[joints.index(f"{b}.{s}")] for b in ("UpperLeg", "LowerLeg", "Foot")}
    length = abs(bind["UpperLeg"][up] - bind["Foot"][up])
    front = np.sign(names["face_front"][depth] - names["head_back"][depth])
    other = "r" if side == "l" else "l"
    outward = np.sign(names[side + "_shoulder"][lat] - names[other + "_shoulder"][lat])
    strongest = rig.joints[np.arange(len(p)), np.argmax(rig.weights, axis=1)]
    leg = np.isin(strongest, [joints.index(f"UpperLeg.{s}"), joints.index(f"LowerLeg.{s}")])
    at_knee = np.flatnonzero(leg & (np.abs(p[:, up] - bind["LowerLeg"][up]) < 0.1 * length))
    at_hip = np.flatnonzero(np.abs(p[:, up] - bind["UpperLeg"][up]) < 0.1 * length)
    if len(at_knee) == 0 or len(at_hip) == 0:
        raise SystemExit(f"no knee or hip candidate on the {side} side")
    knee = p[at_knee[np.argmax(front * p[at_knee, depth])]]
    hip = p[at_hip[np.argmax(outward * p[at_hip, lat])]]
    return knee, hip


def main(src_path: str, feat_path: str, out: str) -> None:
    rig = cvp_rs.load_rig(src_path)
    with open(feat_path, encoding="utf-8") as f:
        doc = json.load(f)
    names = {p["name"]: np.asarray(p["source"], dtype=float) for p in doc["pairs"]}
    placed = {}
    for side in "lr":
        placed[side + "_knee"], placed[side + "_hip"] = leg_points(rig, names, side)
    for p in doc["pairs"]:
        if p["name"] in placed:
            p["source"] = [float(x) for x in placed[p["name"]]]
    with open(out, "w", encoding="utf-8") as f:
        json.dump(doc, f, indent=1)
        f.write("\n")
    print(out, ", ".join(f"{k} {np.round(v, 4)}" for k, v in placed.items()))


if __name__ == "__main__":
    main(*sys.argv[1:4])
