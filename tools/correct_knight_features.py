"""Corrects the test data's Knight → SMPL feature file into the demo's.

python tools/correct_knight_features.py [OUT.json]
(default OUT: python/cvp_rs/examples/Quaternius_KnightCharacter__SMPL_human_man.json)

The test data's file (tests/data/features/, the same as the shared one) has two errors on the
knight's side; SMPL's points and every name are kept:

1. **Front and back are swapped.** In its POSITION space the knight faces −y (its IK pole targets
   sit in front of the knees at y −0.0105, its toes reach y −0.0025 from the ankle at +0.0014),
   but the file's face_front, chest, belly and toes lie at +y and head_back, upper_back and the
   heels at −y: with left and right right, the pairs are a mirror image of SMPL's (the affine fit
   of the pairs has det < 0; ``cvp_rs.transfer`` warns). Rule: every knight point is reflected
   front/back, y ↦ 2c − y with c the middle of the knight's bbox along y, and snapped to the
   nearest knight vertex (:func:`reflect_front_back`).
2. **The leg points are at the wrong joints.** ``l_knee``/``r_knee`` sit on the top of the thighs
   (just under the hip joint) and ``l_hip``/``r_hip`` at the waist, while SMPL's are at its knees
   and hips. Rule, per side (:func:`leg_points`), with L the rest length from the Foot joint to the
   UpperLeg joint: knee = among the vertices whose strongest influence is that side's UpperLeg or
   LowerLeg and that lie within 0.1 L of the LowerLeg joint's height, the most frontal one (the
   kneecap); hip = among all vertices within 0.1 L of the UpperLeg joint's height, the most
   lateral one on that side (the side of the pelvis, where the file puts SMPL's hip points).

Everything else the demo needs (armpits, backs of the knees, limb tips) the transfer's feature
completion adds (``cvp_rs.complete_features``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cvp_rs
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
GIVEN = ROOT / "tests" / "data" / "features" / "Quaternius_KnightCharacter__SMPL_human_man.json"
KNIGHT = ROOT / "tests" / "data" / "sources" / "Quaternius_KnightCharacter.glb"
DEMO = ROOT / "python" / "cvp_rs" / "examples" / "Quaternius_KnightCharacter__SMPL_human_man.json"
#: The knight's POSITION-space axes: up z, its left +x, it faces −y.
UP, LATERAL, DEPTH = 2, 0, 1


def _file_positions(rig: cvp_rs.Rig) -> np.ndarray:
    """The rig's vertices in its file's POSITION space (feature files' source coordinates)."""
    m = np.linalg.inv(rig.mesh_to_skin)
    return np.asarray(rig.positions, dtype=np.float64) @ m[:3, :3].T + m[:3, 3]


def reflect_front_back(doc: dict, rig: cvp_rs.Rig) -> dict:
    """`doc` with every source point reflected front/back about the middle of the rig's bbox
    (y ↦ 2c − y) and snapped to the nearest vertex (rule 1 of the module docs)."""
    pos = _file_positions(rig)
    c = 0.5 * (pos[:, DEPTH].min() + pos[:, DEPTH].max())
    out = json.loads(json.dumps(doc))
    for p in out["pairs"]:
        q = np.asarray(p["source"], dtype=float)
        q[DEPTH] = 2 * c - q[DEPTH]
        p["source"] = [float(x) for x in pos[int(np.argmin(((pos - q) ** 2).sum(1)))]]
    return out


def leg_points(rig: cvp_rs.Rig, side: str) -> tuple[np.ndarray, np.ndarray]:
    """(knee, hip) POSITION-space points for side "l" or "r" (rule 2 of the module docs)."""
    p = _file_positions(rig)
    m = np.linalg.inv(rig.mesh_to_skin)
    bind_all = np.asarray(rig.bind_positions) @ m[:3, :3].T + m[:3, 3]
    joints = list(rig.joint_names)
    s = side.upper()
    bind = {b: bind_all[joints.index(f"{b}.{s}")] for b in ("UpperLeg", "LowerLeg", "Foot")}
    length = abs(bind["UpperLeg"][UP] - bind["Foot"][UP])
    strongest = rig.joints[np.arange(len(p)), np.argmax(rig.weights, axis=1)]
    leg = np.isin(strongest, [joints.index(f"UpperLeg.{s}"), joints.index(f"LowerLeg.{s}")])
    at_knee = np.flatnonzero(leg & (np.abs(p[:, UP] - bind["LowerLeg"][UP]) < 0.1 * length))
    at_hip = np.flatnonzero(np.abs(p[:, UP] - bind["UpperLeg"][UP]) < 0.1 * length)
    if len(at_knee) == 0 or len(at_hip) == 0:
        raise SystemExit(f"no knee or hip candidate on the {side} side")
    outward = 1.0 if side == "l" else -1.0
    knee = p[at_knee[np.argmax(-p[at_knee, DEPTH])]]  # front = −y
    hip = p[at_hip[np.argmax(outward * p[at_hip, LATERAL])]]
    return knee, hip


def corrected(doc: dict, rig: cvp_rs.Rig) -> dict:
    """Both corrections of the module docs, in order."""
    out = reflect_front_back(doc, rig)
    placed = {}
    for side in "lr":
        placed[side + "_knee"], placed[side + "_hip"] = leg_points(rig, side)
    for p in out["pairs"]:
        if p["name"] in placed:
            p["source"] = [float(x) for x in placed[p["name"]]]
    out["note"] = (
        f"{GIVEN.name} of the test data with the knight's points reflected front/back and its leg "
        "points re-placed at its leg joints (tools/correct_knight_features.py)"
    )
    return out


def main(out: str = str(DEMO)) -> None:
    rig = cvp_rs.load_rig(KNIGHT)
    doc = corrected(json.loads(GIVEN.read_text(encoding="utf-8")), rig)
    Path(out).write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    print(out, f"{len(doc['pairs'])} pairs")


if __name__ == "__main__":
    main(*sys.argv[1:2])
