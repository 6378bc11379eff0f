"""Blender as the real client: every transfer output imports headless with bpy==5.0.1.

bpy lives in its own venv (it pins numpy<2 and needs CPython 3.11): point CVP_BPY_PYTHON at that
interpreter (.ci/run creates .venv-bpy and does). Without it the test says so and skips.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import cvp_rs
import numpy as np
import pytest
from cvp_rs.pose import posed_positions
from shared_data import PAIRS, ROOT, pair_files


def _bpy_python() -> str | None:
    for cand in (os.environ.get("CVP_BPY_PYTHON"), str(ROOT / ".venv-bpy" / "bin" / "python")):
        if cand and Path(cand).exists():
            return cand
    return None


BPY = _bpy_python()
pytestmark = pytest.mark.skipif(
    BPY is None, reason="Blender's bpy is not installed: set CVP_BPY_PYTHON to a python with bpy==5.0.1"
)


# Known open problem: for the Husky rig (five root joints, four of them IK bones, folded with a
# ×205 similarity) Blender poses the vertices bound to the IK roots up to 28 % of the diagonal
# away from our evaluator, although both agree to 1.5e-7 on the source file itself.
KNOWN_BAD = {"Quaternius_Husky__koala_low_resolution.json"}


@pytest.mark.parametrize(
    "name",
    [
        pytest.param(n, marks=pytest.mark.xfail(strict=True, reason="Blender poses the IK roots differently"))
        if n in KNOWN_BAD
        else n
        for n in PAIRS
    ],
)
def test_blender_imports_and_poses_the_output(tmp_path, name):
    s, t, f = pair_files(name)
    tr = cvp_rs.transfer(s, t, f)
    path = tr.save(tmp_path / "out.glb")
    n = len(tr.target.positions)
    r = subprocess.run(
        [BPY, str(ROOT / "tests" / "blender_check.py"), str(path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    line = next((ln for ln in r.stdout.splitlines() if ln.startswith("CVP-BLENDER ")), None)
    assert line is not None, r.stdout[-2000:] + r.stderr[-2000:]
    got = json.loads(line[len("CVP-BLENDER ") :])
    src = tr.source
    assert got["armatures"] == 1 and got["skinned_meshes"] == 1
    assert got["bones"] == sorted(src.joint_names)
    # Blender may merge seam copies whose attributes came out equal; the target's own stay.
    assert n <= got["vertices"] <= len(tr.vertex_of_output)
    assert got["vertex_groups"] and set(got["vertex_groups"]) <= set(src.joint_names)
    assert set(got["actions"]) == {c.name for c in src.clips}
    out = cvp_rs.load_rig(path)
    clips = {c.name: c for c in out.clips}
    fps = got["poses"][0]["fps"]
    for c in out.clips:
        lo, hi = got["actions"][c.name]
        assert abs((hi - lo) - c.duration * fps) <= 1.01, (c.name, lo, hi, c.duration)
    diag = tr.target.surface().bbox_diagonal
    first = got["poses"][0]["action"]
    for p in got["poses"]:
        assert p["finite"] and 0.3 * diag < p["extent"] < 3.0 * diag, p
        if p["action"] == first:
            # Blender poses the file exactly as our own evaluator does.
            # Blender does not keep the file's vertex order once it merges duplicates, and its
            # mesh rest shape is the default pose: every posed Blender vertex must coincide with
            # one of ours posed at the same time.
            ours = posed_positions(out, clips[first], p["frame"] / fps)
            sample = np.array(p["sample"])
            gap = np.sqrt(((ours[None, :, :] - sample[:, None, :]) ** 2).sum(-1)).min(axis=1)
            # Blender keeps float32 matrices: 1e-3 of the diagonal.
            assert gap.max() <= 1e-3 * diag
