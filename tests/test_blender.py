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
    per-component F-curves (nlerp), which glTF's slerp only meets at the keys. One-key channels
    (the fill channels of cvp_rs.rest_pose) are constant and exact at every frame."""
    keyed = [ch for ch in clip.channels if len(ch.times) > 1] or clip.channels
    times = np.unique(np.round(keyed[0].times.astype(np.float64), 5))
    for ch in keyed[1:]:  # keyed in every channel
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
        # Measured (first, middle and last key frame of three clips): ≤ 3.4e-4 of the diagonal for
        # the Fox onto the static Husky (Run frame 16), ≤ 1e-5 for the others. The Husky rig
        # measured up to 1.3e-3 (Death frame 13) before the rest-pose fill channels gave every
        # joint a key in every clip; it is now ≤ 3.5e-6.
        print(p["action"], p["frame"], f"gap {gap.max() / diag:.2e} of the diagonal")
        assert gap.max() <= 2e-3 * diag, (p["action"], p["frame"], gap.max() / diag)


# --- A posed target in every rest-pose mode (issue 25) -------------------------------------------

#: The target: the knight's own mesh posed by one of its clips. The knight is bound in a T-pose and
#: its nodes hold the arms down, so the bind pose, the default pose and the target's pose all differ.
POSED_SOURCE = "Quaternius_KnightCharacter.glb"
POSED_AT = ("HumanArmature|Run", 0.4)
REST_CASES = {
    "rest=target": {},
    "rest=source": {"rest": "source"},
    "normalize_pose": {"normalize_pose": True},
}


def _write_obj(path: Path, positions: np.ndarray, faces: np.ndarray) -> Path:
    with path.open("w") as fh:
        fh.writelines(f"v {x:.9g} {y:.9g} {z:.9g}\n" for x, y, z in positions)
        fh.writelines(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in faces)
    return path


@pytest.fixture(scope="module")
def posed(tmp_path_factory):
    """(source rig, the posed target's world vertices, {case: (Transfer, saved glb)}): the target
    is the source's raw vertices posed at POSED_AT, in the scene's world coordinates and the
    rig's vertex order, with the shared knight pairs' source vertices as pairs by index."""
    from data_paths import FEATURES, SOURCES, TARGETS

    tmp = tmp_path_factory.mktemp("posed")
    rig = cvp_rs.load_rig(SOURCES / POSED_SOURCE)
    clip = next(c for c in rig.clips if c.name == POSED_AT[0])
    world = rig.to_world(posed_positions(rig, clip, POSED_AT[1]))
    obj = _write_obj(tmp / "knight_posed.obj", world, rig.faces)
    shared = cvp_rs.load_features(
        FEATURES / "Quaternius_KnightCharacter__SMPL_human_man.json", rig, TARGETS / "SMPL_human_man.obj"
    )
    doc = {
        "format": "cvp-features/1",
        "pairs": [
            {"name": n, "source": int(v), "target": int(v)}
            for n, v in zip(shared.names, shared.source_vertex)
        ],
    }
    feats = tmp / "knight_posed.json"
    feats.write_text(json.dumps(doc))
    outs = {}
    for case, kw in REST_CASES.items():
        tr = cvp_rs.transfer(rig, obj, feats, **kw)
        rp = tr.report["rest_pose"]
        assert (rp["rest"], rp["normalized"], rp["corrected"]) == (
            kw.get("rest", "target"),
            kw.get("normalize_pose", False),
            True,
        )
        outs[case] = (tr, tr.save(tmp / f"{case.replace('=', '_')}.glb"))
    return rig, world, outs


def _default_pose(rig) -> np.ndarray:
    """What cvp_rs's evaluator shows of a file when no clip plays (skin space)."""
    return rig.pose_from_local(rig.rest_translation, rig.rest_rotation, rig.rest_scale)


def _clip_times(clip) -> np.ndarray:
    return np.linspace(0.0, clip.duration, 7)


def _mode_gaps(posed, case: str) -> float:
    """Largest distance (× the diagonal) between `case` and rest=target posed by cvp_rs's evaluator,
    over every clip at 7 times."""
    rig, world, outs = posed
    n = len(world)
    diag = float(np.linalg.norm(np.ptp(world, axis=0)))
    ref = cvp_rs.load_rig(outs["rest=target"][1])
    other = cvp_rs.load_rig(outs[case][1])
    worst = 0.0
    for c_ref, c in zip(ref.clips, other.clips):
        assert c_ref.name == c.name
        for t in _clip_times(c):
            a = ref.to_world(posed_positions(ref, c_ref, t))[:n]
            b = other.to_world(posed_positions(other, c, t))[:n]
            worst = max(worst, float(np.linalg.norm(a - b, axis=1).max()) / diag)
    print(case, f"pose gap to rest=target {worst:.2e} of the diagonal")
    return worst


def test_rest_source_poses_like_rest_target(posed):
    """Only the default pose differs: every clip poses the same vertices (measured 2e-7)."""
    assert _mode_gaps(posed, "rest=source") <= 1e-4


@pytest.mark.xfail(
    strict=True,
    reason="normalize_pose re-poses the bind mesh by linear blend skinning; skinning that mesh again "
    "is not the original skinning wherever a vertex blends joints (measured 5e-2 to 7e-2 of the "
    "diagonal on this target, 1e-2 on the Fox's Walk, 4e-2 on the knight's Idle)",
)
def test_normalized_poses_like_rest_target(posed):
    assert _mode_gaps(posed, "normalize_pose") <= 1e-4


def test_normalized_stays_near_rest_target(posed):
    """What normalize_pose does keep: the motion, to a few per cent of the diagonal."""
    assert _mode_gaps(posed, "normalize_pose") <= 0.1


def test_the_default_pose_of_each_mode(posed):
    """rest=target shows the target as modelled; rest=source shows what normalize_pose writes as
    its mesh (the target in the source's rest pose), and normalize_pose shows its own mesh."""
    rig, world, outs = posed
    n = len(world)
    diag = float(np.linalg.norm(np.ptp(world, axis=0)))
    files = {case: cvp_rs.load_rig(path) for case, (_, path) in outs.items()}

    def gap(a, b) -> float:
        return float(np.linalg.norm(np.asarray(a)[:n] - np.asarray(b)[:n], axis=1).max()) / diag

    tgt, src, norm = files["rest=target"], files["rest=source"], files["normalize_pose"]
    assert gap(tgt.to_world(tgt.positions), world) < 1e-5  # the bind mesh is the target
    assert gap(tgt.to_world(_default_pose(tgt)), world) < 1e-5
    assert gap(src.to_world(src.positions), world) < 1e-5
    assert gap(src.to_world(_default_pose(src)), norm.to_world(norm.positions)) < 1e-4
    assert gap(norm.to_world(_default_pose(norm)), norm.to_world(norm.positions)) < 1e-5
    # And these are different poses: the source's rest pose is the knight's T-pose, not the run.
    assert gap(norm.to_world(norm.positions), world) > 0.05
    assert gap(norm.to_world(norm.positions), rig.to_world(rig.positions)) < 0.5


def _blender_jobs(jobs: list, tmp_path: Path) -> list[dict]:
    f = tmp_path / "jobs.json"
    f.write_text(json.dumps(jobs))
    r = subprocess.run(
        [BPY, str(ROOT / "tests" / "blender_check.py"), "--jobs", str(f)],
        capture_output=True,
        text=True,
        timeout=900,
    )
    line = next((ln for ln in r.stdout.splitlines() if ln.startswith("CVP-BLENDER ")), None)
    assert line is not None, r.stdout[-2000:] + r.stderr[-2000:]
    return json.loads(line[len("CVP-BLENDER ") :])


def _without_animations(path: Path, out: Path) -> Path:
    g = pygltflib.GLTF2().load(str(path))
    g.animations = []
    g.save_binary(str(out))
    return out


#: Blender 5.0 places every vertex of these outputs by one constant offset from cvp_rs's evaluator
#: (the same vector for every vertex and frame, the default pose included: a whole-armature
#: translation). Measured 2026-12-22: 9.3-9.8e-4 of the diagonal for rest=target / rest=source
#: and 1.67e-3 for normalize_pose since the robust armature (commit 4e7cf89; 1.4e-4 / 6.1e-4
#: before, with the feature pairs' armature). Cause not identified; the criterion stays 1e-3.
_BLENDER_OFFSET = pytest.mark.xfail(
    strict=True, reason="Blender offsets the normalized posed knight by 1.67e-3 of the diagonal (see above)"
)


@pytest.mark.parametrize(
    "case", [pytest.param(c, marks=_BLENDER_OFFSET) if c == "normalize_pose" else c for c in REST_CASES]
)
def test_blender_poses_a_posed_target_like_cvp_rs(posed, tmp_path, case):
    """Every clip (first, middle and last frame keyed in every channel) and the default pose (the
    file without its animations) in Blender within 10⁻³ of the diagonal of cvp_rs's evaluator."""
    _, world, outs = posed
    path = outs[case][1]
    out = cvp_rs.load_rig(path)
    diag = float(np.linalg.norm(np.ptp(world, axis=0)))
    jobs = [
        [str(_with_first_animation(path, k, tmp_path / f"first{k}.glb")), c.name, _key_frames(c, 24)]
        for k, c in enumerate(out.clips)
    ]
    jobs.append([str(_without_animations(path, tmp_path / "still.glb")), None, None])
    got = _blender_jobs(jobs, tmp_path)
    clips = {c.name: c for c in out.clips}
    seen = set()
    for res in got:
        assert res["armatures"] == 1 and res["skinned_meshes"] == 1
        for p in res["poses"]:
            assert p["finite"], p["action"]
            if p["action"] is None:
                ours, what = out.to_world(_default_pose(out)), "default pose"
            else:
                ours = out.to_world(posed_positions(out, clips[p["action"]], p["frame"] / p["fps"]))
                what = f"{p['action']} frame {p['frame']:.0f}"
            sample = np.array(p["sample"])
            gap = np.sqrt(((ours[None, :, :] - sample[:, None, :]) ** 2).sum(-1)).min(axis=1)
            print(case, what, f"gap {gap.max() / diag:.2e} of the diagonal")
            assert gap.max() <= 1e-3 * diag, (case, what, gap.max() / diag)
            seen.add(p["action"])
    assert seen == set(clips) | {None}
