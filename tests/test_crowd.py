"""`cvp-rs crowd` / cvp_rs.crowd (issue 18): clones in one glTF scene, in formation, each playing
its clips from its own cyclic time offset; Blender imports the scene with every character and
one action per clip."""

from __future__ import annotations

import json
import subprocess
import zlib
from pathlib import Path

import cvp_rs
import numpy as np
import pygltflib
import pytest
from batch_targets import SOURCE, make_targets
from cvp_rs.cli import main
from cvp_rs.crowd import shift_keys
from cvp_rs.pose import posed_positions, sample_channel
from cvp_rs.rig import Channel
from data_paths import ROOT, TARGETS, bpy_python

BPY = bpy_python()


def _random_channel(rng, interpolation, path, t_lo, t_hi, keys=9, seamless=True):
    times = np.sort(rng.uniform(t_lo, t_hi, keys))
    times[0], times[-1] = t_lo, t_hi
    width = 4 if path == "rotation" else 3
    vals = rng.normal(size=(keys, width))
    if path == "rotation":
        vals /= np.linalg.norm(vals, axis=1, keepdims=True)
        vals[vals[:, 0] < 0] *= -1  # one hemisphere: consecutive keys less than 180 degrees apart
    if seamless:
        vals[-1] = vals[0]
    if interpolation == "CUBICSPLINE":
        tang = rng.normal(size=(keys, 2, width)) * 0.3
        if seamless:
            tang[-1] = tang[0]
        vals = np.stack([tang[:, 0], vals, tang[:, 1]], axis=1).reshape(-1, width)
    return times, vals


@pytest.mark.parametrize("interpolation", ["LINEAR", "STEP", "CUBICSPLINE"])
@pytest.mark.parametrize("path", ["translation", "rotation"])
@pytest.mark.parametrize("span", ["whole window", "part of the window"])
def test_shift_keys_is_a_cyclic_shift_within_the_window(interpolation, path, span):
    rng = np.random.default_rng(zlib.crc32(f"{interpolation} {path} {span}".encode()))
    t0, t1 = 0.25, 2.25
    lo, hi = (t0, t1) if span == "whole window" else (0.7, 1.9)
    times, vals = _random_channel(rng, interpolation, path, lo, hi, seamless=span == "whole window")
    orig = Channel(0, 0, path, interpolation, times.astype(np.float32), vals.astype(np.float32))
    for share in (0.0, 0.13, 0.5, 0.871):
        delta = share * (t1 - t0)
        nt, nv = shift_keys(orig.times, orig.values, interpolation, path, t0, t1, delta)
        shifted = Channel(0, 0, path, interpolation, nt, nv)
        assert np.all(np.diff(nt) > 0)
        if share:
            assert (nt[0], nt[-1]) == (np.float32(t0), np.float32(t1))
            key = nv[1::3] if interpolation == "CUBICSPLINE" else nv
            if span == "whole window" or interpolation != "CUBICSPLINE":
                assert np.allclose(key[0], key[-1]), "the cut's key at both ends: the loop stays seamless"
        # Away from the keys (a STEP channel jumps there), the shifted channel is the original
        # read delta later, wrapping around the window.
        for t in rng.uniform(t0, t1, 200):
            if interpolation == "STEP" and np.abs(nt - t).min() < 1e-4:
                continue
            if span != "whole window" and abs(t - (t1 - delta)) < 2e-4 * (t1 - t0):
                continue  # where the loop jumps (the window's ends differ): within JUMP
            want = sample_channel(orig, t0 + ((t - t0 + delta) % (t1 - t0)))
            got = sample_channel(shifted, t)
            if path == "rotation" and want @ got < 0:
                got = -got
            assert np.allclose(got, want, atol=2e-5), (share, t, got, want)


@pytest.fixture(scope="module")
def clones(tmp_path_factory):
    folder = tmp_path_factory.mktemp("clones")
    outs = []
    for obj, feats in make_targets(folder, 6):
        outs.append(cvp_rs.transfer(SOURCE, obj, feats).save(folder / f"{obj.stem}.glb"))
    return outs


def _doc_arrays(g: pygltflib.GLTF2, acc: int) -> np.ndarray:
    a = g.accessors[acc]
    v = g.bufferViews[a.bufferView]
    data = g.binary_blob()[v.byteOffset + (a.byteOffset or 0) : v.byteOffset + v.byteLength]
    n = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}[a.type]
    return np.frombuffer(data, dtype="<f4", count=a.count * n).reshape(a.count, n)


@pytest.mark.needs_data
@pytest.mark.parametrize("layout", ["grid", "circle", "random"])
def test_crowd_scene_places_every_clone_with_its_own_skeleton_and_offset(clones, tmp_path, layout):
    res = cvp_rs.crowd(clones, tmp_path / "crowd.glb", layout=layout, time_offset="stagger", seed=4)
    n = len(clones)
    g = pygltflib.GLTF2().load(str(res.path))
    one = pygltflib.GLTF2().load(str(clones[0]))
    assert len(g.scenes[0].nodes) == n and len(g.skins) == n and len(g.meshes) == n
    joint_sets = [set(s.joints) for s in g.skins]
    assert all(len(js) == len(one.skins[0].joints) for js in joint_sets)
    assert len(set().union(*joint_sets)) == n * len(joint_sets[0]), "each clone its own joints"
    assert len(g.images) == len(one.images), "identical textures are stored once"
    assert [a.name for a in g.animations] == [a.name for a in one.animations] == res.animations
    for a, b in zip(g.animations, one.animations):
        assert len(a.channels) == n * len(b.channels)
    # Upright on the floor (y = 0), apart: the clones' footprints do not overlap.
    reach, centres = [], []
    for c in res.clones:
        w = c.rig.to_world(c.rig.positions) @ c.placement[:3, :3].T + c.placement[:3, 3]
        assert abs(w[:, 1].min()) < 1e-9 * max(1.0, float(np.ptp(w)))
        centre = np.array(c.spot)
        centres.append(centre)
        reach.append(float(np.linalg.norm(w[:, [0, 2]] - centre, axis=1).max()))
    for i in range(n):
        for j in range(i):
            d = float(np.linalg.norm(centres[i] - centres[j]))
            if layout == "random":  # at least 0.8x the spacing apart
                assert d >= 0.8 * res.spacing - 1e-9
            else:  # at least the spacing (1.5x the widest footprint): no two clones overlap
                assert d >= res.spacing - 1e-9 and d > reach[i] + reach[j]
    # One kind of character stands one way: head and tail point alike in every clone (each
    # clone's target was turned at random), turned by its heading alone.
    dirs = []
    for c in res.clones:
        j = c.rig.to_world(c.rig.bind_positions) @ c.placement[:3, :3].T
        names = c.rig.joint_names
        d = j[names.index("b_Head_05")] - j[names.index("b_Tail01_012")]
        yaw = np.array(
            [[np.cos(c.heading), 0, np.sin(c.heading)], [0, 1, 0], [-np.sin(c.heading), 0, np.cos(c.heading)]]
        )
        dirs.append(yaw.T @ d / np.linalg.norm(d))
    assert min(float(a @ b) for a in dirs for b in dirs) > 0.97, dirs
    # Clone k plays each clip from k/n of it: its channels in the file are the original's read
    # that much later (cyclically), checked on the written glTF itself.
    base = cvp_rs.load_rig(clones[1])
    skin_nodes = g.skins[1].joints
    for anim, clip in zip(g.animations, base.clips):
        t0 = min(float(ch.times[0]) for ch in clip.channels)
        t1 = max(float(ch.times[-1]) for ch in clip.channels)
        delta = (t1 - t0) / n
        mine = [ch for ch in anim.channels if ch.target.node in skin_nodes]
        assert len(mine) == len(clip.channels)
        for ch, orig in zip(mine, clip.channels):
            s = anim.samplers[ch.sampler]
            got = Channel(
                0, 0, ch.target.path, s.interpolation, _doc_arrays(g, s.input)[:, 0], _doc_arrays(g, s.output)
            )
            assert skin_nodes.index(ch.target.node) == orig.joint and ch.target.path == orig.path
            for t in np.linspace(t0, t1, 7):
                want = sample_channel(orig, t0 + ((t - t0 + delta) % (t1 - t0)))
                v = sample_channel(got, t)
                if orig.path == "rotation" and v @ want < 0:
                    v = -v
                assert np.allclose(v, want, atol=1e-4 * max(1.0, float(np.abs(want).max())))


@pytest.mark.needs_data
def test_crowd_cli_one_clip_random_offsets_and_its_picture(clones, tmp_path):
    out = tmp_path / "crowd.glb"
    argv = ["crowd", *map(str, clones[:3]), "-o", str(out), "--layout", "circle", "--clip", "Walk"]
    argv += ["--time-offset", "random", "--seed", "3", "--preview", "--preview-time", "0.2", "--quiet"]
    assert main(argv) == 0
    first = out.read_bytes()
    g = pygltflib.GLTF2().load(str(out))
    assert [a.name for a in g.animations] == ["Walk"]
    png = out.with_suffix(".png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 30000
    assert main(argv) == 0 and out.read_bytes() == first, "same arguments, same bytes"
    assert main([*argv[:-6], "--seed", "4", "--quiet"]) == 0 and out.read_bytes() != first


@pytest.mark.needs_data
def test_crowd_bad_arguments_exit_2(clones, tmp_path, capsys):
    out = str(tmp_path / "crowd.glb")
    cases = [
        (["crowd", str(clones[0]), "-o", out, "--clip", "Dance"], [str(clones[0]), "Dance", "Walk"]),
        (["crowd", str(clones[0]), "-o", str(tmp_path / "crowd.gltf")], ["crowd.gltf", ".glb"]),
        (["crowd", str(TARGETS / "Quaternius_Husky_static.obj"), "-o", out], ["Husky_static.obj"]),
        (["crowd", str(clones[0]), "-o", out, "--spacing", "-1"], ["spacing"]),
    ]
    for argv, words in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert all(w in err for w in words) and len(err.strip().splitlines()) == 1, err
    assert not Path(out).exists()


@pytest.mark.needs_data
@pytest.mark.skipif(
    BPY is None, reason="Blender's bpy is not installed: set CVP_BPY_PYTHON to a python with bpy==5.0.1"
)
def test_blender_imports_the_crowd_with_every_character_and_action(clones, tmp_path):
    res = cvp_rs.crowd(clones[:3], tmp_path / "crowd.glb", layout="grid", time_offset="random", seed=1)
    frame = 7
    r = subprocess.run(
        [BPY, str(ROOT / "tests" / "blender_crowd_check.py"), str(res.path), str(frame)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    line = next((ln for ln in r.stdout.splitlines() if ln.startswith("CVP-BLENDER ")), None)
    assert line is not None, r.stdout[-2000:] + r.stderr[-2000:]
    got = json.loads(line[len("CVP-BLENDER ") :])
    joints = res.clones[0].rig.joint_count
    assert got["armatures"] == 3 and got["skinned_meshes"] == 3
    assert sorted(got["bones"].values()) == [joints] * 3
    # One action per clip, with a slot per armature; every mesh on its own armature.
    assert set(got["actions"]) == set(res.animations) == {c.name for c in res.clones[0].rig.clips}
    for a in got["actions"].values():
        assert len(a["slots"]) == 3
    assert len({m["armature"] for m in got["meshes"]}) == 3
    first = res.animations[0]
    assert set(got["active_action"].values()) == {first}
    # Blender poses every clone where ours does: each clone's shifted clip, placed.
    fps = got["fps"]
    ours = []
    for c in res.clones:
        p = c.rig.to_world(posed_positions(c.rig, c.clips[first], frame / fps))
        ours.append(p @ c.placement[:3, :3].T + c.placement[:3, 3])
    every = np.concatenate(ours)
    diag = float(np.linalg.norm(np.ptp(every, axis=0)))
    for m in got["meshes"]:
        assert m["finite"]
        sample = np.array(m["sample"])
        gaps = [np.sqrt(((o[None] - sample[:, None]) ** 2).sum(-1)).min(1).max() for o in ours]
        k = int(np.argmin(gaps))
        clone_diag = float(np.linalg.norm(np.ptp(ours[k], axis=0)))
        print(m["name"], f"gap {gaps[k] / clone_diag:.2e} of the clone's diagonal")
        assert gaps[k] <= 2e-3 * clone_diag, (m["name"], gaps[k] / clone_diag)
        assert m["name"].startswith(res.clones[k].name + "/")
    assert diag > 0
