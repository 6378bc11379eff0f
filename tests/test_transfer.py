"""End-to-end transfer: outputs re-read by our loader and checked against the glTF rules with an
independent reader; ground truth on identity and affine copies; determinism; the CLI."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import cvp_rs
import numpy as np
import pygltflib
import pytest
from cvp_rs.pose import posed_positions
from data_paths import DATA, PAIRS, ROOT, SOURCES, pair_files

# Every test here reads the real models (data_checks.py fails them with one message without).
pytestmark = pytest.mark.needs_data


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("transfer")
    out = {}
    for name in PAIRS:
        s, t, f = pair_files(name)
        tr = cvp_rs.transfer(s, t, f)
        path = tr.save(d / (name[:-5] + ".glb"))
        out[name] = (tr, path)
    return out


def _dense(rig):
    w = np.zeros((len(rig.positions), rig.joint_count))
    rows = np.repeat(np.arange(len(rig.positions)), rig.joints.shape[1])
    np.add.at(w, (rows, rig.joints.ravel().astype(int)), rig.weights.ravel())
    return w


@pytest.mark.parametrize("name", PAIRS)
def test_output_reloads_with_source_skeleton_and_target_mesh(outputs, name):
    tr, path = outputs[name]
    out = cvp_rs.load_rig(path)
    src = tr.source
    assert out.joint_names == src.joint_names
    np.testing.assert_array_equal(out.joint_parents, src.joint_parents)
    assert [c.name for c in out.clips] == [c.name for c in src.clips]
    # The target's own vertices first, in its order; then copies split along UV seams.
    n = len(tr.target.positions)
    np.testing.assert_array_equal(tr.vertex_of_output[:n], np.arange(n))
    # Skin space is the Armature node's frame (the aligning similarity); in the world the mesh is
    # the target, in its own coordinates, and the joints are where the volume map put them.
    diag = tr.target.surface().bbox_diagonal
    np.testing.assert_allclose(
        out.skin_to_world, tr.armature, atol=1e-6 * max(1.0, np.abs(tr.armature).max())
    )
    np.testing.assert_allclose(out.mesh_to_skin, np.linalg.inv(out.skin_to_world), rtol=1e-9, atol=1e-12)
    to_world = lambda p: p @ out.skin_to_world[:3, :3].T + out.skin_to_world[:3, 3]  # noqa: E731
    np.testing.assert_allclose(
        to_world(out.positions), tr.target.positions[tr.vertex_of_output], atol=1e-6 * diag
    )
    np.testing.assert_array_equal(out.faces, tr.faces)
    np.testing.assert_array_equal(tr.vertex_of_output[tr.faces], tr.target.faces)
    np.testing.assert_allclose(to_world(out.bind_positions), tr.joints, atol=1e-5 * diag)
    w = out.weights.astype(np.float64)
    assert np.abs(w.sum(1) - 1).max() < 1e-6
    used = out.weights > 0
    for v in range(0, len(out.positions), 97):  # no joint listed twice among used slots
        js = out.joints[v][used[v]]
        assert len(js) == len(set(js.tolist()))
    assert out.joints.max() < out.joint_count
    # The rest pose as written is the bind pose for joints no clip animates.
    assert tr.report["joints"] == src.joint_count


@pytest.mark.parametrize("name", PAIRS)
def test_gltf_rules_with_an_independent_reader(outputs, name):
    _, path = outputs[name]
    g = pygltflib.GLTF2().load(str(path))
    blob = g.binary_blob()

    def acc(i):
        a = g.accessors[i]
        bv = g.bufferViews[a.bufferView]
        n = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}[a.type]
        dt = {5126: "<f4", 5123: "<u2", 5121: "u1", 5125: "<u4"}[a.componentType]
        assert (bv.byteOffset or 0) + (a.byteOffset or 0) + a.count * n * np.dtype(dt).itemsize <= len(blob)
        return np.frombuffer(blob, dt, a.count * n, (bv.byteOffset or 0) + (a.byteOffset or 0)).reshape(
            a.count, n
        )

    prim = g.meshes[0].primitives[0]
    pa = g.accessors[prim.attributes.POSITION]
    pos = acc(prim.attributes.POSITION)
    np.testing.assert_array_equal(pa.min, pos.min(0).tolist())
    np.testing.assert_array_equal(pa.max, pos.max(0).tolist())
    w = acc(prim.attributes.WEIGHTS_0).astype(np.float64)
    assert np.abs(w.sum(1) - 1).max() < 2e-7 and (w >= 0).all()
    j = acc(prim.attributes.JOINTS_0)
    skin = g.skins[0]
    assert j.max() < len(skin.joints)
    ibm = acc(skin.inverseBindMatrices).reshape(-1, 4, 4)  # column-major: last row is [:, :, 3]
    np.testing.assert_array_equal(ibm[:, :, 3], np.tile([0, 0, 0, 1], (len(ibm), 1)))
    for n in g.nodes:
        if n.rotation is not None:
            assert abs(np.linalg.norm(n.rotation) - 1) < 1e-6
    assert g.nodes[0].mesh == 0 and g.nodes[0].matrix is None and g.nodes[0].translation is None
    for anim in g.animations:
        for ch in anim.channels:
            smp = anim.samplers[ch.sampler]
            t = acc(smp.input)
            v = acc(smp.output)
            k = 3 if smp.interpolation == "CUBICSPLINE" else 1
            assert len(v) == k * len(t) and g.accessors[smp.input].min is not None
            assert (np.diff(t[:, 0]) >= 0).all()
            if ch.target.path == "rotation" and k == 1:
                assert np.abs(np.linalg.norm(v, axis=1) - 1).max() < 1e-5
            assert np.isfinite(v).all()


@pytest.mark.parametrize("name", PAIRS)
def test_posed_output_stays_finite_and_target_sized(outputs, name):
    tr, path = outputs[name]
    out = cvp_rs.load_rig(path)
    diag = tr.target.surface().bbox_diagonal
    for clip in out.clips[:3]:
        for t in np.linspace(0, clip.duration, 4):
            p = out.to_world(posed_positions(out, clip, t))
            assert np.isfinite(p).all()
            ext = np.linalg.norm(p.max(0) - p.min(0))
            assert 0.3 * diag < ext < 3.0 * diag, (clip.name, t, ext / diag)


@pytest.mark.parametrize("name", ["CesiumMan.glb", "Quaternius_KnightCharacter.glb", "Quaternius_Husky.glb"])
def test_ground_truth_identity(tmp_path, name):
    """A source onto a copy of itself: joints, weights and every posed frame come back."""
    rig = cvp_rs.load_rig(SOURCES / name)
    s, t, f = pair_files(next(p for p in PAIRS if p.startswith(name[:-4] + "__")))
    pairs = cvp_rs.load_features(f, rig, cvp_rs.load_mesh(t))
    same = dataclasses.replace(pairs, target_vertex=pairs.source_vertex, target_main=pairs.source_main)
    copy = cvp_rs.Mesh("copy.obj", rig.positions, rig.faces, rig.vertex_part, ["c"])
    tr = cvp_rs.transfer(rig, copy, same)
    out = cvp_rs.load_rig(tr.save(tmp_path / "self.glb"))
    diag = rig.surface().bbox_diagonal
    assert np.abs(out.bind_positions - rig.bind_positions).max() <= 1e-3 * diag
    # Per original vertex (seam copies come after them).
    a, b = _dense(out)[: len(rig.positions)], _dense(rig)
    a, b = a / a.sum(1, keepdims=True), b / b.sum(1, keepdims=True)
    assert np.abs(a - b).sum(1).max() <= 0.01
    for clip, oclip in zip(rig.clips[:4], out.clips[:4]):
        for t in np.linspace(0, clip.duration, 5):
            rms = np.sqrt(
                ((posed_positions(rig, clip, t) - posed_positions(out, oclip, t)[: len(rig.positions)]) ** 2)
                .sum(1)
                .mean()
            )
            assert rms <= 1e-6 * diag, (clip.name, t, rms / diag)


def test_ground_truth_affine_copy():
    """Onto an affine image of itself, the joints move by the same affine map."""
    rig = cvp_rs.load_rig(SOURCES / "Fox.glb")
    s, t, f = pair_files("Fox__Quaternius_Husky_static.json")
    pairs = cvp_rs.load_features(f, rig, cvp_rs.load_mesh(t))
    rng = np.random.default_rng(3)
    a = np.eye(3) + 0.3 * rng.normal(size=(3, 3))
    if np.linalg.det(a) < 0:
        a[:, 0] *= -1
    b = rng.normal(size=3) * 10
    moved = cvp_rs.Mesh("affine.obj", rig.positions @ a.T + b, rig.faces, rig.vertex_part, ["a"])
    same = dataclasses.replace(pairs, target_vertex=pairs.source_vertex, target_main=pairs.source_main)
    tr = cvp_rs.transfer(rig, moved, same)
    expect = rig.bind_positions @ a.T + b
    diag = moved.surface().bbox_diagonal
    assert np.abs(tr.joints - expect).max() <= 1e-6 * diag


def _cli(*args, env=None):
    return subprocess.run(
        [sys.executable, "-m", "cvp_rs", *map(str, args)], capture_output=True, text=True, env=env, cwd=ROOT
    )


def test_cli_transfer_options_and_determinism(tmp_path):
    s, t, f = pair_files("Fox__Quaternius_Husky_static.json")
    digests = []
    for threads in ("1", "2"):
        out = tmp_path / f"fox_{threads}.glb"
        env = dict(os.environ, RAYON_NUM_THREADS=threads)
        r = _cli("transfer", s, t, "--features", f, "-o", out, "--report", tmp_path / "r.json", env=env)
        assert r.returncode == 0, r.stderr
        assert "wrote" in r.stderr and "[" in r.stderr  # staged progress on stderr
        digests.append(hashlib.sha256(out.read_bytes()).hexdigest())
    assert digests[0] == digests[1]
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["joints"] == 24 and "times" in rep and "cross_parameterization" in rep
    out8 = tmp_path / "fox8.glb"
    r = _cli(
        "transfer",
        s,
        t,
        "--features",
        f,
        "-o",
        out8,
        "--max-influences",
        "8",
        "--clips",
        "Walk,Run",
        "--quiet",
    )
    assert r.returncode == 0 and r.stderr == "", r.stderr
    g = pygltflib.GLTF2().load(str(out8))
    assert g.meshes[0].primitives[0].attributes.JOINTS_1 is not None
    assert [a.name for a in g.animations] == ["Walk", "Run"]


def test_cli_bad_input_exit_2_and_no_partial_output(tmp_path):
    s, t, f = pair_files("Fox__Quaternius_Husky_static.json")
    out = tmp_path / "x.glb"
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "cvp-features/1", "pairs": []}')
    for args in (
        (s, t, "--features", bad, "-o", out),
        (tmp_path / "missing.glb", t, "--features", f, "-o", out),
        (s, t, "--features", f, "-o", out, "--clips", "Dance"),
        (s, t, "--features", f, "-o", tmp_path / "no_dir" / "x.glb"),
    ):
        r = _cli("transfer", *args)
        assert r.returncode == 2, r.stderr
        last = r.stderr.strip().splitlines()[-1]
        assert last.startswith("cvp-rs: error:") and "Traceback" not in r.stderr, r.stderr
    assert not out.exists() and list(tmp_path.glob(".*tmp")) == []


def test_inputs_untouched_by_transfer(tmp_path):
    files = sorted(DATA.rglob("*.*"))
    before = {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in files}
    s, t, f = pair_files("Quaternius_Husky__koala_low_resolution.json")
    assert _cli("transfer", s, t, "--features", f, "-o", tmp_path / "k.glb", "--quiet").returncode == 0
    assert {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in files} == before


def test_uv_seams_are_split():
    """Target faces straddling the source's UV seams get split vertices, so far fewer faces
    stretch across the texture atlas than when UVs are interpolated blindly."""
    s, t, f = pair_files("CesiumMan__SMPL_human_man.json")
    tr = cvp_rs.transfer(s, t, f)
    n = len(tr.target.positions)
    assert tr.report["uv_seam_vertices_split"] > 100
    assert len(tr.uv) == n + tr.report["uv_seam_vertices_split"]
    np.testing.assert_array_equal(tr.vertex_of_output[:n], np.arange(n))
    naive = tr.uv[:n].astype(np.float64)[tr.target.faces]
    split = tr.uv.astype(np.float64)[tr.faces]

    def stretched(tri):
        return int((np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(1) > 0.3).sum())

    print(f"faces spanning > 0.3 of the atlas: naive {stretched(naive)}, split {stretched(split)}")
    assert stretched(split) <= 0.6 * stretched(naive)
    # Copies keep the position of the vertex they copy.
    out = cvp_rs.load_rig(tr.save(Path(tempfile.mkdtemp()) / "c.glb"))
    np.testing.assert_allclose(
        out.to_world(out.positions), tr.target.positions[tr.vertex_of_output], atol=1e-6
    )


@pytest.mark.needs_data
@pytest.mark.parametrize("name", PAIRS)
def test_mirrored_feature_pairs_are_reported(name):
    """The test-data Knight file marks the knight's back as its front (its knees, toes and pole
    targets point to skin −Y, its face_front/chest/toes points lie at +Y): a mirror image of the
    SMPL body's pairs. That is reported, naming the front/back pairs first; the other files are
    not flagged."""
    tr = cvp_rs.transfer(*pair_files(name))
    mirrored = name.startswith("Quaternius_KnightCharacter__")
    assert tr.report["cross_parameterization"]["features_mirrored"] is mirrored
    assert len(tr.report["warnings"]) == int(mirrored)
    if mirrored:
        (w,) = tr.report["warnings"]
        assert "mirror image" in w and name in w
        named = w.rsplit(": ", 1)[1].split(", ")
        front_back = {"face_front", "head_back", "chest", "upper_back", "belly", "lower_back"}
        assert len(front_back & set(named[:4])) >= 3, named


@pytest.mark.needs_data
def test_left_right_swapped_on_one_side_is_reported(tmp_path):
    src, tgt, feat = pair_files("Fox__Quaternius_Husky_static.json")
    data = json.loads(feat.read_text())
    by = {p["name"]: p for p in data["pairs"]}
    for p in data["pairs"]:
        if p["name"].startswith("l_"):
            other = by["r_" + p["name"][2:]]
            p["target"], other["target"] = other["target"], p["target"]
    swapped = tmp_path / "swapped.json"
    swapped.write_text(json.dumps(data))
    tr = cvp_rs.transfer(src, tgt, swapped)
    assert tr.report["cross_parameterization"]["features_mirrored"]
    named = tr.report["warnings"][0].rsplit(": ", 1)[1].split(", ")
    # Most of the pairs named first are the swapped ones (the fit also leaves the tail out).
    assert sum(n.startswith(("l_", "r_")) for n in named) >= 4, named


@pytest.mark.parametrize("name", PAIRS)
def test_joints_inside_the_source_land_inside_the_target(outputs, name):
    """Issue 15's goal for joints: every joint inside its own surface lands inside the target
    (those the volume map put outside are moved in and reported)."""
    tr, _ = outputs[name]

    def closed(surface):
        if surface.closed_positions is not None:
            return surface.closed_positions, surface.closed_faces
        return surface.main_positions, surface.main_faces

    sv, sf = closed(tr.source.surface())
    tv, tf = closed(tr.target.surface())
    in_source = cvp_rs.volume_map(sv, sf, sv, tr.source.bind_positions, sv, sf).inside
    in_target = cvp_rs.volume_map(tv, tf, tv, tr.joints, tv, tf).inside
    lost = [tr.source.joint_names[j] for j in np.flatnonzero(in_source & ~in_target)]
    assert lost == []
    moved = set(tr.report["joints_moved_inside"])
    assert moved <= {tr.source.joint_names[j] for j in np.flatnonzero(in_source)}
