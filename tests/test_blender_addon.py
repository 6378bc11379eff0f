"""The Blender add-on end to end, headless through bpy==5.0.1 (tests/blender_addon_check.py).

The extension zip is built once per session (blender/build.py: the cvp_rs wheel assembled from the
installed package, the dependency wheels downloaded), installed into a fresh Blender user folder
and enabled; the Fox and the static Husky are imported, pairs are added by selecting vertices,
saved, a shared file is loaded, failures are tried, and the transfer is run. Skips like
test_blender.py: only when no bpy interpreter exists.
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
from data_paths import FEATURES, ROOT, SOURCES, TARGETS, bpy_python, pair_files
from test_blender import _key_frames

BPY = bpy_python()
pytestmark = [
    pytest.mark.needs_data,
    pytest.mark.skipif(
        BPY is None, reason="Blender's bpy is not installed: set CVP_BPY_PYTHON to a python with bpy==5.0.1"
    ),
]

SOURCE = SOURCES / "Fox.glb"
TARGET = TARGETS / "Quaternius_Husky_static.obj"
SHARED = FEATURES / "Fox__Quaternius_Husky_static.json"
#: Blender (Z-up) ← glTF / OBJ (Y-up).
C = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])


@pytest.fixture(scope="session")
def addon_zip(tmp_path_factory):
    from blender_build import build

    return build.build(tmp_path_factory.mktemp("blender-dist"))


@pytest.fixture(scope="module")
def run(addon_zip, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("blender-addon")
    shared = cvp_rs.load_features(SHARED, SOURCE, TARGET)
    rig = cvp_rs.load_rig(SOURCE)
    cfg = {
        "zip": str(addon_zip),
        "user_dir": str(tmp / "user"),
        "source": str(SOURCE),
        "target": str(TARGET),
        "features": str(SHARED),
        "saved": str(tmp / "saved.json"),
        "saved_pathonly": str(tmp / "saved_pathonly.json"),
        "output": str(tmp / "out.glb"),
        "output_rest_source": str(tmp / "out_rest_source.glb"),
        "output_normalized": str(tmp / "out_normalized.glb"),
        "target_move": [0.5, -0.25, 0.1],
        "target_scale": 2.0,
        # The Fox's single skinned primitive imports with the file's vertex order (asserted below).
        "pick": [
            [n, int(s), int(t)] for n, s, t in zip(shared.names, shared.source_vertex, shared.target_vertex)
        ],
        "frames": {c.name: int(_key_frames(c, 24).split(",")[1]) for c in rig.clips},
    }
    (tmp / "cfg.json").write_text(json.dumps(cfg))
    r = subprocess.run(
        [BPY, str(ROOT / "tests" / "blender_addon_check.py"), str(tmp / "cfg.json")],
        capture_output=True,
        text=True,
        timeout=600,
        # Blender's Python must find cvp_rs in the extension's wheels only.
        env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"},
    )
    line = next((ln for ln in r.stdout.splitlines() if ln.startswith("CVP-ADDON ")), None)
    assert line is not None, r.stdout[-3000:] + r.stderr[-3000:]
    return json.loads(line[len("CVP-ADDON ") :]), cfg, shared, rig


def test_the_zip_installs_into_a_fresh_user_folder(run):
    got, cfg, _, _ = run
    assert got["install"] == ["FINISHED"] and got["addon_enabled"] and got["panel_registered"]
    # cvp_rs came from the extension's own wheels, not from any other install.
    assert got["cvp_rs_file"].startswith(cfg["user_dir"]), got["cvp_rs_file"]
    assert got["disabled_cleanly"]


def test_saved_pairs_snap_like_the_shared_file(run):
    got, cfg, shared, rig = run
    assert got["source_vertices"] == len(rig.positions)  # the precondition of cfg["pick"]
    assert [a[0] for a in got["added"]] == shared.names
    assert got["duplicate"][0] == ["ERROR"] and "already used" in got["duplicate"][1]
    assert got["saved"] == (["FINISHED"], None) or got["saved"] == [["FINISHED"], None]
    saved = cvp_rs.load_features(cfg["saved"], SOURCE, TARGET)
    assert saved.names == shared.names
    np.testing.assert_array_equal(saved.source_main, shared.source_main)
    np.testing.assert_array_equal(saved.target_main, shared.target_main)
    doc = json.loads(Path(cfg["saved"]).read_text())
    assert doc["format"] == "cvp-features/1" and doc["target_file"] == TARGET.name
    # Positions in the files' own spaces although the target object was moved and scaled.
    tgt = cvp_rs.load_mesh(TARGET)
    for p, t in zip(doc["pairs"], shared.target_vertex):
        assert np.allclose(p["target"], tgt.positions[t], atol=1e-6)


def test_loaded_markers_sit_on_the_snapped_vertices(run):
    got, _, shared, rig = run
    assert got["loaded"][0] == ["FINISHED"]
    assert [p[0] for p in got["pairs"]] == shared.names
    tgt = cvp_rs.load_mesh(TARGET)
    world = np.array(got["target_world"])
    diag = np.linalg.norm(np.ptp(rig.positions, axis=0))
    for p, m, sv, tv in zip(got["pairs"], got["markers_rest"], shared.source_vertex, shared.target_vertex):
        assert p[1] == got["source_mesh"] and p[2] == sv, p
        # The target vertex the file snaps to, or one at the same place (OBJ duplicates).
        assert np.allclose(tgt.positions[p[3]], tgt.positions[tv]), p
        expect_t = world[:3, :3] @ tgt.positions[tv] + world[:3, 3]
        assert np.allclose(m["target"], expect_t, atol=1e-5), (p, m["target"], expect_t)
        expect_s = C @ rig.to_world(rig.positions[[sv]])[0]
        assert np.linalg.norm(np.array(m["source"]) - expect_s) < 1e-4 * diag, (p, m["source"], expect_s)
        assert m["number"] == shared.names.index(p[0]) + 1 and not m["added"]


def test_rename_and_select(run):
    got, _, shared, _ = run
    assert got["renamed_to_used"] == shared.names[0] + "2"
    assert got["select"][0] == ["FINISHED"]
    _, _, sv, tv, _ = got["pairs"][2]
    assert got["selected"] == [[sv], [tv]]


def test_a_source_given_as_a_path_only(run):
    got, cfg, shared, _ = run
    assert got["pathonly_load"][0] == ["FINISHED"], got["pathonly_load"]
    assert got["pathonly_pairs"] == [["", int(v)] for v in shared.source_vertex]
    assert all(got["pathonly_markers"])
    assert got["pathonly_save"][0] == ["FINISHED"], got["pathonly_save"]
    saved = cvp_rs.load_features(cfg["saved_pathonly"], SOURCE, TARGET)
    np.testing.assert_array_equal(saved.source_main, shared.source_main)
    np.testing.assert_array_equal(saved.target_main, shared.target_main)


def test_mirror_adds_the_other_side(run):
    got, _, shared, rig = run
    left = got["mirror_of"]
    assert got["mirror_taken"][0] == ["ERROR"] and "already used" in got["mirror_taken"][1]
    assert got["mirror"][0] == ["FINISHED"], got["mirror"]
    name, _, sv, tv = got["mirrored"]
    right = "r_" + left[2:]
    assert name == right
    # Where the shared file puts the right side (the meshes are nearly but not exactly symmetric).
    i = shared.names.index(right)
    tgt = cvp_rs.load_mesh(TARGET)
    ds = np.linalg.norm(rig.positions[sv] - rig.positions[shared.source_vertex[i]])
    dt = np.linalg.norm(tgt.positions[tv] - tgt.positions[shared.target_vertex[i]])
    assert ds < 0.05 * np.linalg.norm(np.ptp(rig.positions, 0)), ds
    assert dt < 0.05 * np.linalg.norm(np.ptp(tgt.positions, 0)), dt


def test_complete_and_suggest_add_pairs_in_the_other_style(run):
    got, _, shared, _ = run
    assert got["complete"][0] == ["FINISHED"], got["complete"]
    given, added = got["after_complete"][: len(shared)], got["after_complete"][len(shared) :]
    assert [n for n, _ in given] == shared.names and not any(why for _, why in given)
    assert added and all(why for _, why in added), added
    assert got["markers_added"] == [bool(why) for _, why in got["after_complete"]]
    assert got["clear_added"][0] == ["FINISHED"] and got["after_clear"] == shared.names
    assert got["suggest"][0] == ["FINISHED"], got["suggest"]
    assert len(got["after_suggest"]) >= 4 and all(
        why.startswith("suggested") for _, why in got["after_suggest"]
    )


def test_failed_transfers_leave_the_scene_as_it_was(run):
    got, _, _, _ = run
    assert got["too_few"][0] == ["ERROR"] and "3 pairs; at least 4" in got["too_few"][1], got["too_few"]
    assert got["too_few_unchanged"]
    assert got["not_mesh"] == [["ERROR"], "target 'NotAMesh': not a mesh object (it is EMPTY)"], got[
        "not_mesh"
    ]
    assert got["not_mesh_unchanged"]
    # A result whose import goes wrong half-way is removed again.
    assert got["bad_result"] and "0 armatures" in got["bad_result"], got["bad_result"]
    assert got["bad_result_unchanged"], got["bad_result_diff"]


def test_transfer_builds_an_animated_armature(run):
    got, cfg, _, rig = run
    assert got["transfer"] == [["FINISHED"], None], (got["transfer"], got["status"])
    res = got["result"]
    assert res["bones"] == sorted(rig.joint_names)
    parents = {
        rig.joint_names[j]: (rig.joint_names[p] if p >= 0 else None) for j, p in enumerate(rig.joint_parents)
    }
    assert {b: p for b, p in res["bone_parents"].items() if b in parents} == parents
    assert res["vertex_groups"] and set(res["vertex_groups"]) <= set(rig.joint_names)
    arm_name = next(o for o in res["objects"] if o.endswith("_rig"))
    assert ("ARMATURE", arm_name) in [tuple(m) for m in res["modifiers"]]
    assert res["parent"] == arm_name and res["target_hidden"]
    assert res["uv_layers"] >= 1 and res["materials"]
    assert len(res["actions"]) == len(rig.clips) and res["nla_tracks"] == len(rig.clips)
    assert {p["clip"] for p in got["poses"]} == {c.name for c in rig.clips}


def _default_pose(rig) -> np.ndarray:
    """What cvp_rs's evaluator shows of a file with no clip playing (skin space)."""
    return rig.pose_from_local(rig.rest_translation, rig.rest_rotation, rig.rest_scale)


def _check_blender_poses(got_poses, default_pose, path, world, diag) -> None:
    """Every Blender pose (one key frame per action, and no action) within 10⁻³ of the diagonal of
    cvp_rs's evaluator of the saved glTF, placed where the moved, scaled target is."""
    out = cvp_rs.load_rig(path)
    clips = {c.name: c for c in out.clips}
    assert {p["clip"] for p in got_poses} == set(clips)
    cases = [(p["clip"], p["frame"], p["frame"] / p["fps"], p["world"]) for p in got_poses]
    for clip, frame, t, blender in [*cases, ("(no action)", None, None, default_pose)]:
        skin = _default_pose(out) if t is None else posed_positions(out, clips[clip], t)
        ours = out.to_world(skin) @ world[:3, :3].T + world[:3, 3]  # the file's coordinates, moved
        gap = np.sqrt(((np.array(blender)[:, None] - ours[None]) ** 2).sum(-1)).min(1)
        print(Path(path).name, clip, frame, f"gap {gap.max() / diag:.2e} of the diagonal")
        assert gap.max() <= 1e-3 * diag, (path, clip, frame, gap.max() / diag)


def test_result_poses_like_cvp_rs_where_the_target_is(run):
    got, cfg, _, _ = run
    world = np.array(got["target_world"])
    # The poses are compared where the moved, scaled target is: this checks the placement too.
    diag = np.linalg.norm(np.ptp(np.array(got["poses"][0]["world"]), axis=0))
    _check_blender_poses(got["poses"], got["default_pose"], cfg["output"], world, diag)


def test_rest_pose_and_normalize_pose_reach_the_transfer(run):
    """The panel's Rest pose (Source rest pose) and Normalize pose: the files say so, and Blender
    poses each like cvp_rs, with no action too (the static Husky sits; the Fox stands)."""
    got, cfg, _, _ = run
    world = np.array(got["target_world"])
    diag = np.linalg.norm(np.ptp(np.array(got["poses"][0]["world"]), axis=0))
    base = cvp_rs.load_rig(cfg["output"])
    src = cvp_rs.load_rig(cfg["output_rest_source"])
    norm = cvp_rs.load_rig(cfg["output_normalized"])
    d = float(np.linalg.norm(np.ptp(base.positions, axis=0)))

    def gap(a, b):
        return float(np.linalg.norm(np.asarray(a) - np.asarray(b), axis=1).max()) / d

    # Target as modelled: the default pose is the bind mesh, the Husky as the file has it.
    husky = cvp_rs.load_mesh(TARGET).positions
    n = len(husky)
    assert gap(base.to_world(base.positions[:n]), husky) < 1e-5
    assert gap(_default_pose(base), base.positions) < 1e-5
    # Source rest pose: the same bind mesh, but the default pose is the Husky standing like the Fox.
    assert gap(src.positions, base.positions) < 1e-6
    assert gap(_default_pose(src), src.positions) > 0.05, gap(_default_pose(src), src.positions)
    # Normalized: that standing Husky is the bind mesh (and the default pose).
    assert gap(norm.to_world(norm.positions), src.to_world(_default_pose(src))) < 1e-4
    assert gap(_default_pose(norm), norm.positions) < 1e-5
    for key, path in (("rest_source", cfg["output_rest_source"]), ("normalized", cfg["output_normalized"])):
        v = got["variants"][key]
        assert v["transfer"] == [["FINISHED"], None], (key, v["transfer"], v["status"])
        _check_blender_poses(v["poses"], v["default_pose"], path, world, diag)


ROUNDTRIP = [
    "CesiumMan__SMPL_human_man.json",
    "Quaternius_KnightCharacter__SMPL_human_man.json",
    "Quaternius_Husky__koala_low_resolution.json",
    # Imported with the scene's default pose as Blender's rest pose (not the guessed bind pose).
    "Quaternius_Husky__koala_low_resolution.json default-pose",
]


@pytest.fixture(scope="module")
def roundtrip(addon_zip, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("blender-roundtrip")
    cases = []
    for i, name in enumerate(ROUNDTRIP):
        src, tgt, feat = pair_files(name.split()[0])
        case = {"name": name, "source": str(src), "target": str(tgt), "features": str(feat)}
        case["saved"] = str(tmp / f"saved{i}.json")
        if name.endswith("default-pose"):
            case["gltf_options"] = {"guess_original_bind_pose": False}
        cases.append(case)
    cfg = {"zip": str(addon_zip), "user_dir": str(tmp / "user"), "cases": cases}
    (tmp / "cfg.json").write_text(json.dumps(cfg))
    r = subprocess.run(
        [BPY, str(ROOT / "tests" / "blender_addon_roundtrip.py"), str(tmp / "cfg.json")],
        capture_output=True,
        text=True,
        timeout=600,
        env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"},
    )
    line = next((ln for ln in r.stdout.splitlines() if ln.startswith("CVP-ROUNDTRIP ")), None)
    assert line is not None, r.stdout[-3000:] + r.stderr[-3000:]
    return {c["name"]: (c, got) for c, got in zip(cases, json.loads(line[len("CVP-ROUNDTRIP ") :]))}


@pytest.mark.parametrize("name", ROUNDTRIP)
def test_shared_files_load_and_save_back_to_the_same_vertices(roundtrip, name):
    """Other sources (a posed frame, bind ≠ default pose, other scales) and a turned target."""
    case, got = roundtrip[name]
    assert got["ok"], got.get("error")
    src, tgt, feat = pair_files(name.split()[0])
    shared = cvp_rs.load_features(feat, src, tgt)
    saved = cvp_rs.load_features(case["saved"], src, tgt)
    assert saved.names == shared.names == [p[0] for p in got["pairs"]]
    np.testing.assert_array_equal(saved.source_main, shared.source_main)
    np.testing.assert_array_equal(saved.target_main, shared.target_main)
