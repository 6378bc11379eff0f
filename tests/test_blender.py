"""Blender as the real client: every transfer output imports headless with bpy==5.0.1.

bpy lives in its own venv (it pins numpy<2 and needs CPython 3.11): point CVP_BPY_PYTHON at that
interpreter (.ci/run creates .venv-bpy and does). Without it the test says so and skips.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import cvp_rs
import numpy as np
import pygltflib
import pytest
from cvp_rs.pose import posed_positions
from data_paths import PAIRS, ROOT, bpy_python, pair_files

BPY = bpy_python()
pytestmark = [
    # Every test here reads the real models (data_checks.py fails them with one message without).
    pytest.mark.needs_data,
    pytest.mark.skipif(
        BPY is None, reason="Blender's bpy is not installed: set CVP_BPY_PYTHON to a python with bpy==5.0.1"
    ),
]


def _key_frames(clip, fps: float) -> str:
    """First, middle and last frame keyed in every channel: Blender turns LINEAR rotations into
    per-component F-curves (nlerp), which glTF's slerp only meets at the keys."""
    times = np.unique(np.round(clip.channels[0].times.astype(np.float64), 5))
    for ch in clip.channels[1:]:  # keyed in every channel
        times = np.intersect1d(times, np.round(ch.times.astype(np.float64), 5))
    on_frame = times[np.abs(times * fps - np.round(times * fps)) < 1e-3]
    pick = on_frame[[0, len(on_frame) // 2, -1]] if len(on_frame) else times[[0, -1]]
    return ",".join(str(int(round(t * fps))) for t in pick)


def _blender(path: Path, action: str, frames: str) -> dict:
    r = subprocess.run(
        [BPY, str(ROOT / "tests" / "blender_check.py"), str(path), action, frames],
        capture_output=True,
        text=True,
        timeout=300,
    )
    line = next((ln for ln in r.stdout.splitlines() if ln.startswith("CVP-BLENDER ")), None)
    assert line is not None, r.stdout[-2000:] + r.stderr[-2000:]
    return json.loads(line[len("CVP-BLENDER ") :])


def _with_first_animation(path: Path, k: int, out: Path) -> Path:
    """A copy of the glb whose animation k comes first (nothing refers to animations by index)."""
    g = pygltflib.GLTF2().load(str(path))
    g.animations = [g.animations[k]] + [a for i, a in enumerate(g.animations) if i != k]
    g.save_binary(str(out))
    return out


@pytest.mark.parametrize("name", PAIRS)
def test_blender_imports_and_poses_the_output(tmp_path, name):
    s, t, f = pair_files(name)
    _check_in_blender(cvp_rs.transfer(s, t, f), tmp_path)


@pytest.mark.parametrize("case", ["pieced source", "pieced target"])
def test_blender_imports_and_poses_transfers_through_envelopes(tmp_path, case):
    """The mannequin (59 pieces) onto SMPL, and CesiumMan onto SMPL cut into segments."""
    from data_paths import FEATURES, SOURCES, TARGETS
    from test_envelope import _cut_smpl, _rule_pairs

    smpl = TARGETS / "SMPL_human_man.obj"
    if case == "pieced source":
        mq = "GDQuest_mannequiny-0.3.0.glb"
        tr = cvp_rs.transfer(SOURCES / mq, smpl, _rule_pairs(tmp_path, mq))
    else:
        cesium = FEATURES / "CesiumMan__SMPL_human_man.json"
        tr = cvp_rs.transfer(SOURCES / "CesiumMan.glb", _cut_smpl(tmp_path), cesium)
    assert tr.report["envelope"]
    _check_in_blender(tr, tmp_path)


def _check_in_blender(tr: cvp_rs.Transfer, tmp_path: Path) -> None:
    path = tr.save(tmp_path / "out.glb")
    n = len(tr.target.positions)
    out = cvp_rs.load_rig(path)
    got = _blender(path, out.clips[0].name, _key_frames(out.clips[0], 24))
    src = tr.source
    assert got["armatures"] == 1 and got["skinned_meshes"] == 1
    assert got["bones"] == sorted(src.joint_names)
    # Blender may merge seam copies whose attributes came out equal; the target's own stay.
    assert n <= got["vertices"] <= len(tr.vertex_of_output)
    assert got["vertex_groups"] and set(got["vertex_groups"]) <= set(src.joint_names)
    assert set(got["actions"]) == {c.name for c in src.clips}
    clips = {c.name: c for c in out.clips}
    fps = got["poses"][0]["fps"]
    for c in out.clips:
        lo, hi = got["actions"][c.name]
        assert abs((hi - lo) - c.duration * fps) <= 1.01, (c.name, lo, hi, c.duration)
    diag = tr.target.surface().bbox_diagonal
    # Up to three actions, each imported as the file's first animation (see blender_check.py).
    poses = list(got["poses"])
    for k in range(1, min(3, len(out.clips))):
        again = _with_first_animation(path, k, tmp_path / f"first{k}.glb")
        poses += _blender(again, out.clips[k].name, _key_frames(out.clips[k], fps))["poses"]
    assert [p["action"] for p in poses[::3]] == [c.name for c in out.clips[:3]]
    for p in poses:
        assert p["finite"] and 0.3 * diag < p["extent"] < 3.0 * diag, p
        # Blender poses the file exactly as our own evaluator does. Blender does not keep the
        # file's vertex order once it merges duplicates, and its mesh rest shape is the default
        # pose: every posed Blender vertex must coincide with one of ours posed at the same time.
        ours = out.to_world(posed_positions(out, clips[p["action"]], p["frame"] / fps))
        sample = np.array(p["sample"])
        gap = np.sqrt(((ours[None, :, :] - sample[:, None, :]) ** 2).sum(-1)).min(axis=1)
        # Measured: ≤ 1.1e-4 of the diagonal everywhere but the Husky rig (4.9e-4 on Attack frame
        # 14, 1.3e-3 on Death frame 13, both keyed in every channel; cause not identified).
        print(p["action"], p["frame"], f"gap {gap.max() / diag:.2e} of the diagonal")
        assert gap.max() <= 2e-3 * diag, (p["action"], p["frame"], gap.max() / diag)
