"""Rest-pose retargeting (issue 25; docs/method.md §6.1): a target modelled in another pose than
the source's rest pose moves like the source, in every rest mode and normalized.

The exact case is a target that is the source's own mesh with one bone turned about its joint:
its true bind frames are known, so the writer's re-expression (default pose, offsets, fill
channels, normalization) is checked exactly with them, and the whole pipeline against them within
measured bounds. The core's contract (the correction equals a known rotation to 1e-9) is
``cvp_core::transfer::rest_pose``'s unit tests."""

from __future__ import annotations

import dataclasses
import hashlib
import subprocess
import sys

import cvp_rs
import numpy as np
import pytest
from cvp_rs.geometry import forward_kinematics, quat_to_matrix
from cvp_rs.pose import posed_positions
from data_paths import ROOT, SOURCES

pytestmark = pytest.mark.needs_data

MODES = [("target", False), ("source", False), ("target", True)]


def _rotation(axis, degrees):
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    h = np.radians(degrees) / 2
    return quat_to_matrix(np.r_[axis * np.sin(h), np.cos(h)])


def _subtree(rig, b):
    inside = np.zeros(rig.joint_count, dtype=bool)
    for j in range(rig.joint_count):
        k = j
        while k >= 0 and k != b:
            k = int(rig.joint_parents[k])
        inside[j] = k == b
    return inside


def _one_bone_turned(rig, b, rot):
    """The source's bind frames with joint `b`'s subtree turned by `rot` about joint b, and the
    source's mesh skinned by them (skin space, the file's vertex order)."""
    bind = rig.bind_matrices
    pivot = bind[b, :3, 3]
    turn = np.eye(4)
    turn[:3, :3] = rot
    turn[:3, 3] = pivot - rot @ pivot
    frames = np.where(_subtree(rig, b)[:, None, None], turn[None] @ bind, bind)
    return frames, rig.skin(frames)


def _unblended(rig, b):
    """Vertices whose weights lie all inside or all outside `b`'s subtree (LBS moves those
    rigidly, so un-posing them is exact)."""
    inside = _subtree(rig, b)
    w = rig.weights > 0
    share = np.where(w, inside[rig.joints], False).sum(1)
    return (share == 0) | (share == w.sum(1))


@pytest.fixture(scope="module")
def fox_turned():
    rig = cvp_rs.load_rig(SOURCES / "Fox.glb")
    b = rig.joint_names.index("b_Neck_04")
    rot = _rotation([0.3, 1.0, 0.4], 55.0)
    frames, posed = _one_bone_turned(rig, b, rot)
    target = cvp_rs.Mesh("fox_turned.obj", posed, rig.faces, rig.vertex_part, ["t"])
    return rig, b, rot, frames, target, _spread_pairs(rig, target, 20, "fox_turned")


def _spread_pairs(rig, target, count, path):
    """`count` pairs on the same vertex of both (the target is the source's mesh, re-posed or
    moved), spread by farthest-point sampling over the source's main surface, as a user marks
    extremities."""
    surf = rig.surface()
    p = surf.main_positions
    picks = [int(np.argmax(p[:, 1]))]
    dist = np.linalg.norm(p - p[picks[0]], axis=1)
    for _ in range(count - 1):
        picks.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.linalg.norm(p - p[picks[-1]], axis=1))
    raw = surf.raw_of_main_vertex[picks]
    data = {
        "format": "cvp-features/1",
        "pairs": [{"name": f"p{i}", "source": int(v), "target": int(v)} for i, v in enumerate(raw)],
    }
    return cvp_rs.parse_features(data, rig, target, path=path)


def _posed_world(out_path, clip_index, t, n):
    out = cvp_rs.load_rig(out_path)
    return out.to_world(posed_positions(out, out.clips[clip_index], t)[:n])


@pytest.mark.parametrize("rest,normalize", MODES)
def test_exact_bind_frames_pose_exactly_like_the_source(tmp_path, fox_turned, rest, normalize):
    """With the true bind frames and weights of the one-bone-turned target, the written output
    posed by every clip is the source posed by it (float32 precision), in every mode."""
    rig, b, rot, frames, target, pairs = fox_turned
    tr = cvp_rs.transfer(rig, target, pairs, rest=rest)
    n = len(rig.positions)
    q = np.zeros((rig.joint_count, 4))
    q[:, 3] = 1
    exact = dataclasses.replace(
        tr,
        armature=np.eye(4),
        bind=frames,
        joints=frames[:, :3, 3],
        weight_joints=rig.joints[:, :4].astype(np.uint16),
        weights=rig.weights[:, :4].astype(np.float32),
        uv=None,
        faces=rig.faces,
        vertex_of_output=np.arange(n),
        rest_correction=q,
    )
    if normalize:
        exact = cvp_rs.rest_pose.normalized(exact)
        rigid = _unblended(rig, b)
        # The bind mesh is back in the source's rest pose.
        # (float32 weights: not exactly 1 in sum)
        diag = rig.surface().bbox_diagonal
        assert np.abs(exact.target.positions[rigid] - rig.positions[rigid]).max() < 1e-7 * diag
    path = exact.save(tmp_path / "exact.glb")
    rigid = _unblended(rig, b)
    diag = rig.surface().bbox_diagonal
    for k, clip in enumerate(rig.clips):
        for t in np.linspace(0, clip.duration, 4):
            want = posed_positions(rig, clip, t)[rigid]
            got = _posed_world(path, k, t, n)[rigid]
            assert np.abs(got - want).max() < 2e-5 * diag, (clip.name, t)


def test_pipeline_recovers_the_turned_bone_and_moves_like_the_source(tmp_path, fox_turned):
    """The real maps, the Fox's neck turned by 55°: the correction recovers most of the turn
    (measured: 29° off in one pass, 19° with the second pass, against 51° off uncorrected; the
    surface map itself is 4 % of the diagonal off around a bent neck, so neither its ring nor its
    mapped bone can do better), the joints the turn does not reach stay within a few degrees of
    the identity, and the clips follow the source about twice as closely (posed RMS 2.9 % / 2.5 %
    against 5.1 %)."""
    rig, b, rot, frames, target, pairs = fox_turned

    def angle(m):
        return np.degrees(np.arccos(np.clip((np.trace(m) - 1) / 2, -1, 1)))

    inside = _subtree(rig, b)
    drives = np.isin(np.arange(rig.joint_count), rig.joints[rig.weights > 0.5])
    n = len(rig.positions)
    diag = rig.surface().bbox_diagonal
    rms, neck = {}, {}
    for label, kw in (("one", {}), ("two", {"refine_pose": "always"}), ("off", {"rest_correction": False})):
        tr = cvp_rs.transfer(rig, target, pairs, **kw)
        # The target's bind frame of joint j is a·C_j·B_j (a: the armature's rotation); the truth
        # is rot·B_j inside the subtree and B_j elsewhere, so a·C_j should be `rot` or identity.
        a = tr.armature[:3, :3] / np.cbrt(np.linalg.det(tr.armature[:3, :3]))
        c = quat_to_matrix(tr.rest_correction)
        err = np.array(
            [angle((a @ c[j]).T @ (rot if inside[j] else np.eye(3))) for j in range(rig.joint_count)]
        )
        neck[label] = err[b]
        if label != "off":
            assert err[drives & ~inside].max() < 8.0, err
        path = tr.save(tmp_path / f"{label}.glb")
        sq = []
        for k, clip in enumerate(rig.clips):
            for t in np.linspace(0, clip.duration, 5):
                sq.append(((_posed_world(path, k, t, n) - posed_positions(rig, clip, t)) ** 2).sum(1).mean())
        rms[label] = float(np.sqrt(np.mean(sq)) / diag)
    assert neck["one"] < 35 and neck["two"] < 25 and neck["off"] > 45, neck
    assert rms["two"] < rms["one"] < 0.035 and rms["off"] > 1.5 * rms["one"], rms


def test_identity_on_an_unposed_copy(tmp_path):
    """A source onto a moved, scaled copy of itself: every correction is the identity up to
    noise, and the output poses as without the correction."""
    rig = cvp_rs.load_rig(SOURCES / "CesiumMan.glb")
    rot = _rotation([1.0, -2.0, 0.5], 70.0)
    moved = cvp_rs.Mesh(
        "moved.obj", 2.5 * rig.positions @ rot.T + [1.0, 2.0, 3.0], rig.faces, rig.vertex_part, ["m"]
    )
    surf = rig.surface()
    pairs = _spread_pairs(rig, moved, 20, "moved")
    tr = cvp_rs.transfer(rig, moved, pairs)
    degrees = [e["degrees"] for e in tr.report["rest_pose"]["corrections"]]
    assert max(degrees) < 1e-3, tr.report["rest_pose"]["corrections"][:3]
    assert tr.report["rest_pose"]["notes"] == []
    off = cvp_rs.transfer(rig, moved, pairs, rest_correction=False)
    n = len(rig.positions)
    a, b = tr.save(tmp_path / "on.glb"), off.save(tmp_path / "off.glb")
    for t in (0.3, 1.1):
        d = np.abs(_posed_world(a, 0, t, n) - _posed_world(b, 0, t, n)).max()
        assert d < 1e-4 * 2.5 * surf.bbox_diagonal, (t, d)


@pytest.mark.parametrize("rest,normalize", MODES[1:])
def test_modes_only_change_the_default_pose(tmp_path, fox_turned, rest, normalize):
    """rest="source" poses every clip as rest="target" does, normalize_pose too but where vertices
    blend joints; the default pose (no clip) is the normalized bind mesh for both."""
    rig, b, rot, frames, target, pairs = fox_turned
    base = cvp_rs.transfer(rig, target, pairs).save(tmp_path / "base.glb")
    other = cvp_rs.transfer(rig, target, pairs, rest=rest, normalize_pose=normalize)
    assert other.report["rest_pose"]["rest"] == rest
    assert other.report["rest_pose"]["normalized"] == normalize
    path = other.save(tmp_path / "other.glb")
    n = len(rig.positions)
    diag = rig.surface().bbox_diagonal
    for k, clip in enumerate(rig.clips):
        for t in np.linspace(0, clip.duration, 4):
            d = np.linalg.norm(_posed_world(path, k, t, n) - _posed_world(base, k, t, n), axis=1)
            if normalize:
                # Re-posing by linear blend skinning and skinning again is not the identity where a
                # vertex blends joints whose corrections differ: measured ≤ 0.3 % of the diagonal.
                assert np.median(d) < 1e-4 * diag and d.max() < 0.01 * diag, (clip.name, t, d.max() / diag)
            else:
                assert d.max() < 1e-4 * diag, (clip.name, t, d.max() / diag)
    # The default pose: FK of the nodes' stored TRS, skinned.
    out = cvp_rs.load_rig(path)
    default = out.pose_from_local(out.rest_translation, out.rest_rotation, out.rest_scale)[:n]
    norm = cvp_rs.transfer(rig, target, pairs, normalize_pose=True)
    assert np.abs(out.to_world(default) - norm.target.positions).max() < 1e-4 * diag
    if not normalize:
        # As modelled differs from the source's rest pose by the turned neck.
        assert np.abs(norm.target.positions - target.positions).max() > 0.05 * diag


def test_default_rest_target_shows_the_target_as_modelled(tmp_path, fox_turned):
    rig, b, rot, frames, target, pairs = fox_turned
    out = cvp_rs.load_rig(cvp_rs.transfer(rig, target, pairs).save(tmp_path / "t.glb"))
    n = len(rig.positions)
    default = out.pose_from_local(out.rest_translation, out.rest_rotation, out.rest_scale)[:n]
    assert np.abs(out.to_world(default) - target.positions).max() < 1e-5 * rig.surface().bbox_diagonal
    # Forward kinematics of the stored pose is the bind pose: IBMs invert it.
    from cvp_rs.geometry import trs_to_matrix

    glob = forward_kinematics(
        trs_to_matrix(out.rest_translation, out.rest_rotation, out.rest_scale), out.joint_parents
    )
    assert np.abs(glob @ out.inverse_bind_matrices - np.eye(4)).max() < 1e-4


def test_deterministic_across_thread_counts(tmp_path):
    code = (
        "import sys, cvp_rs; from data_paths import pair_files; "
        "s, t, f = pair_files('CesiumMan__SMPL_human_man.json'); "
        "cvp_rs.transfer(s, t, f, rest='source', normalize_pose=True).save(sys.argv[1])"
    )
    digests = []
    for threads in ("1", "2"):
        out = tmp_path / f"n{threads}.glb"
        env = {"RAYON_NUM_THREADS": threads, "PYTHONPATH": str(ROOT / "tests")}
        import os

        r = subprocess.run(
            [sys.executable, "-c", code, str(out)], capture_output=True, text=True, env={**os.environ, **env}
        )
        assert r.returncode == 0, r.stderr
        digests.append(hashlib.sha256(out.read_bytes()).hexdigest())
    assert digests[0] == digests[1]


def test_bad_rest_mode_is_named():
    with pytest.raises(cvp_rs.ArgumentError, match="rest: must be one of target, source"):
        cvp_rs.transfer(SOURCES / "Fox.glb", SOURCES / "Fox.glb", "unused.json", rest="bind")


def test_report_notes_large_corrections_not_read_off_their_ring():
    """One note names the bones that drive vertices, are corrected by more than 20°, and whose
    correction (or its twist) came from the parent; a large correction read off a ring, or one of
    a bone that drives nothing, is not noted."""
    half = np.radians(np.array([30.0, 30.0, 30.0, 10.0, 30.0])) / 2
    q = np.stack([np.sin(half), np.zeros(5), np.zeros(5), np.cos(half)], axis=1)
    kinds = ["bone_no_ring", "bone", "parent", "parent", "parent"]
    ring = np.array([4, 50, 2, 3, 0])
    entries, notes = cvp_rs.rest_pose.correction_report(["a", "b", "c", "d", "e"], q, kinds, ring)
    assert [e["joint"] for e in entries][:3] == ["a", "b", "c"] and entries[-1]["joint"] == "d"
    assert abs(entries[0]["degrees"] - 30.0) < 1e-9
    assert len(notes) == 1
    assert "a 30.0 (twist from its parent)" in notes[0] and "c 30.0 (all from its parent)" in notes[0]
    assert " b " not in notes[0] and " d " not in notes[0] and " e " not in notes[0]
