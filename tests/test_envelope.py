"""Characters made of pieces (issue 19): the envelope, transfers through it, and the parts rules.

Pieced source: GDQuest's mannequin (59 pieces) and the robot (63). Pieced target: SMPL cut into
six limb segments here (each face goes to the segment its centre lies in; vertices on a cut are
duplicated, so the segments share no vertex), compared with the same transfer onto SMPL whole.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cvp_rs
import numpy as np
import pytest
from cvp_rs import _core, results
from cvp_rs.envelope import envelope_of, envelope_reason, enveloped
from data_paths import FEATURES, SOURCES, TARGETS

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benches"))
from place_features import biped_features_for  # noqa: E402
from test_typing import check_shape  # noqa: E402

pytestmark = pytest.mark.needs_data
SMPL = TARGETS / "SMPL_human_man.obj"
CESIUM = FEATURES / "CesiumMan__SMPL_human_man.json"


def _write_obj(path: Path, v: np.ndarray, f: np.ndarray) -> Path:
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in v] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]
    path.write_text("\n".join(lines) + "\n")
    return path


def _cut_smpl(tmp_path: Path) -> Path:
    """SMPL in six segments (head, torso, arms, legs) that share no vertex: each is shrunk by 1 %
    about its centre, so they do not weld back together at the cuts."""
    m = cvp_rs.load_mesh(SMPL)
    c = m.positions[m.faces].mean(axis=1)
    x, y = c[:, 0], c[:, 1]
    label = np.zeros(len(m.faces), np.int64)  # torso
    label[y > 1.5] = 1
    label[(np.abs(x) > 0.22) & (y > 1.2)] = np.where(x[(np.abs(x) > 0.22) & (y > 1.2)] > 0, 2, 3)
    label[y < 0.8] = np.where(x[y < 0.8] > 0, 4, 5)
    keys = np.stack([m.faces.reshape(-1), np.repeat(label, 3)], axis=1)
    uniq, inverse = np.unique(keys, axis=0, return_inverse=True)
    v = m.positions[uniq[:, 0]].copy()
    for part in range(6):
        sel = uniq[:, 1] == part
        centre = v[sel].mean(axis=0)
        v[sel] = centre + 0.99 * (v[sel] - centre)
    return _write_obj(tmp_path / "smpl_cut.obj", v, inverse.reshape(-1, 3))


def _rule_pairs(tmp_path: Path, source: str) -> Path:
    d = biped_features_for(cvp_rs.load_rig(SOURCES / source), cvp_rs.load_mesh(SMPL))
    p = tmp_path / "pairs.json"
    p.write_text(json.dumps(d))
    return p


def _dominant(tr: cvp_rs.Transfer) -> np.ndarray:
    return tr.weight_joints[np.arange(len(tr.weights)), np.argmax(tr.weights, axis=1)]


def test_envelope_of_the_mannequin_is_one_closed_sphere_near_its_pieces(rigs):
    rig = rigs["GDQuest_mannequiny-0.3.0.glb"]
    assert envelope_reason(rig) is not None
    stand_in = envelope_of(rig)
    s = stand_in.surface()
    assert len(s.components) == 1 and s.main.closed and s.main.manifold and s.genus == 0
    e = enveloped(stand_in)
    assert e is not None and e.summary["voxels_left_out"] == 0
    # Measured: 4.1 % (the thumb tips, thinner than a voxel), mean envelope → parts 0.3 %.
    assert e.summary["max_distance_from_parts"] < 0.05
    assert e.summary["mean_distance_to_parts"] < 0.006
    # Influences carried over: normalized, and the envelope's left hand is the rig's.
    assert np.allclose(stand_in.weights.sum(axis=1), 1.0, atol=1e-5)
    world = rig.to_world(stand_in.positions)
    tip = int(np.argmax(world[:, 0]))  # +X = the character's left
    top = stand_in.joint_names[stand_in.joints[tip, np.argmax(stand_in.weights[tip])]]
    assert top.endswith(".l"), top
    from cvp_rs.info import describe

    check_shape(describe(rig.path), results.RigInfo, "describe")
    # Deterministic.
    again = envelope_of(rig)
    assert np.array_equal(again.positions, stand_in.positions) and np.array_equal(again.faces, stand_in.faces)


def test_single_part_characters_need_no_envelope(rigs, meshes):
    for obj in (rigs["CesiumMan.glb"], rigs["Quaternius_KnightCharacter.glb"], meshes["SMPL_human_man.obj"]):
        assert envelope_reason(obj) is None


def test_mannequin_onto_smpl_transfers_through_its_envelope(tmp_path):
    """The crash of the issue (one pair per joint → InternalError) is gone: eight pairs by the
    biped rule, the envelope, the completion; left joints land on SMPL's left (+X)."""
    tr = cvp_rs.transfer(
        SOURCES / "GDQuest_mannequiny-0.3.0.glb", SMPL, _rule_pairs(tmp_path, "GDQuest_mannequiny-0.3.0.glb")
    )
    assert "source" in tr.report["envelope"] and "target" not in tr.report["envelope"]
    check_shape(tr.report, results.TransferReport, "report", complete=False)
    assert tr.report["warnings"] == []
    names = tr.source.joint_names
    for j, n in enumerate(names):
        if n.endswith(".l") and not n.startswith("thumb"):
            assert tr.joints[j, 0] > 0.02, (n, tr.joints[j])
        if n.endswith(".r") and not n.startswith("thumb"):
            assert tr.joints[j, 0] < -0.02, (n, tr.joints[j])
    # The body's joints are inside SMPL.
    inside = dict(zip(names, tr.joint_inside))
    for n in ("pelvis", "spine_01", "spine_02", "neck_01", "head", "thigh.l", "calf.r", "upperarm.l"):
        assert inside[n], n
    # Weights on the right limb: SMPL's leftmost vertex (the left fingertips) is on a left hand
    # joint, its lowest-left vertex on a left leg joint.
    dom = _dominant(tr)
    v = tr.target.positions
    assert names[dom[np.argmax(v[:, 0])]].endswith(".l")
    left_foot = np.flatnonzero(v[:, 0] > 0)[np.argmin(v[v[:, 0] > 0, 1])]
    assert names[dom[left_foot]] in ("foot.l", "ball.l", "calf.l"), names[dom[left_foot]]
    out = tr.save(tmp_path / "mq.glb")
    back = cvp_rs.load_rig(out)
    assert back.joint_names == names and len(back.positions) >= len(v)


def test_never_an_internal_error_without_the_envelope(tmp_path):
    """envelope='never' maps the mannequin's largest piece alone: the rule pairs on other pieces
    are refused with a named FeatureError (not the cap-triangle InternalError of the issue)."""
    with pytest.raises(cvp_rs.FeatureError, match="pairs.json: pair '"):
        cvp_rs.transfer(
            SOURCES / "GDQuest_mannequiny-0.3.0.glb",
            SMPL,
            _rule_pairs(tmp_path, "GDQuest_mannequiny-0.3.0.glb"),
            envelope="never",
        )


def test_pieced_target_gets_the_weights_of_the_whole_one(tmp_path):
    whole = cvp_rs.transfer(SOURCES / "CesiumMan.glb", SMPL, CESIUM)
    cut = _cut_smpl(tmp_path)
    pieces = len(cvp_rs.load_mesh(cut).surface().components)
    assert pieces >= 6  # the cut leaves an island or two besides
    tr = cvp_rs.transfer(SOURCES / "CesiumMan.glb", cut, CESIUM, parts="nearest")
    assert "target" in tr.report["envelope"] and len(tr.report["parts"]) == pieces
    assert all(p["rule"] == "nearest" for p in tr.report["parts"])
    # The cut copy's vertices are SMPL's (duplicated along the cuts, moved by the 1 % shrink):
    # compare each with SMPL's closest vertex.
    cut_mesh = cvp_rs.load_mesh(cut)
    face, bary, dist = _core.closest_points(cut_mesh.positions, whole.target.positions, whole.target.faces)
    assert dist.max() < 0.01
    same = whole.target.faces[face, np.argmax(bary, axis=1)]
    agree = np.mean(_dominant(tr) == _dominant(whole)[same])
    # Measured: 0.917 (the envelope rounds the armpits and the crotch, where bands meet).
    assert agree > 0.88, agree
    inside = np.mean(tr.joint_inside)
    assert inside >= np.mean(whole.joint_inside) - 0.1
    assert tr.uv is not None and len(tr.uv) == len(tr.vertex_of_output)
    out = tr.save(tmp_path / "cut.glb")
    assert cvp_rs.load_rig(out).joint_count == whole.source.joint_count


def test_rigid_parts_follow_one_joint_each(tmp_path):
    tr = cvp_rs.transfer(SOURCES / "CesiumMan.glb", _cut_smpl(tmp_path), CESIUM, parts="rigid")
    comp = cvp_rs.load_mesh(tmp_path / "smpl_cut.obj").surface()
    assert all(p["rule"] == "rigid" and "joint" in p for p in tr.report["parts"])
    check_shape(tr.report, results.TransferReport, "report", complete=False)
    check_shape(tr.report["parts"], list[results.PartRule], "parts")
    assert np.allclose(tr.weights[:, 0], 1.0) and np.all(tr.weights[:, 1:] == 0)
    assert len({p["joint"] for p in tr.report["parts"]}) >= 4, tr.report["parts"]
    assert len(tr.report["parts"]) == len(comp.components)


def test_enclosed_eyes_are_rigid_by_default(tmp_path):
    """SMPL plus two small closed 'eyes' inside its head: auto makes them rigid, on one joint."""
    m = cvp_rs.load_mesh(SMPL)
    ico_v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    ico_f = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    head = m.positions[np.argmax(m.positions[:, 1])] - [0, 0.1, 0]
    v, f = [m.positions], [m.faces]
    for dx in (-0.03, 0.03):
        f.append(ico_f + sum(len(a) for a in v))
        v.append(ico_v * 0.012 + head + [dx, 0, 0.02])
    path = _write_obj(tmp_path / "eyes.obj", np.concatenate(v), np.concatenate(f))
    tr = cvp_rs.transfer(SOURCES / "CesiumMan.glb", path, CESIUM)
    assert tr.report["envelope"] == {}
    rules = tr.report["parts"]
    assert len(rules) == 2 and all(r["rule"] == "rigid" for r in rules), rules
    eyes = np.arange(len(m.positions), len(m.positions) + 12)
    assert np.all(tr.weights[eyes, 0] == 1.0)
    assert len(set(tr.weight_joints[eyes, 0].tolist())) == 1


def test_bad_modes_are_named():
    with pytest.raises(cvp_rs.ArgumentError, match="envelope: must be one of auto, always, never"):
        cvp_rs.transfer(SOURCES / "CesiumMan.glb", SMPL, CESIUM, envelope="sometimes")  # type: ignore[arg-type]
    with pytest.raises(cvp_rs.ArgumentError, match="parts: must be one of auto, nearest, rigid"):
        cvp_rs.transfer(SOURCES / "CesiumMan.glb", SMPL, CESIUM, parts="glued")  # type: ignore[arg-type]
    with pytest.raises(cvp_rs.ArgumentError, match="closest_points: faces"):
        _core.closest_points(np.zeros((1, 3)), np.zeros((3, 3)), np.zeros((0, 3), np.int64))
    with pytest.raises(cvp_rs.ArgumentError, match="envelope: resolution"):
        _core.build_envelope(np.eye(3), np.array([[0, 1, 2]]), resolution=2)


def test_cli_transfer_and_info_say_when_an_envelope_is_used(tmp_path):
    import subprocess

    from cvp_rs import cli, envelope

    assert cli.ENVELOPE_MODES == envelope.ENVELOPE_MODES and cli.PARTS_RULES == envelope.PARTS_RULES
    mq = str(SOURCES / "GDQuest_mannequiny-0.3.0.glb")
    info = subprocess.run([sys.executable, "-m", "cvp_rs", "info", mq], capture_output=True, text=True)
    assert info.returncode == 0, info.stderr
    assert "envelope         used: the largest of its 59 parts" in info.stdout, info.stdout
    assert "parts within" in info.stdout
    one = subprocess.run([sys.executable, "-m", "cvp_rs", "info", str(SMPL)], capture_output=True, text=True)
    assert "envelope         not needed" in one.stdout
    out = tmp_path / "o.glb"
    cmd = [
        sys.executable,
        "-m",
        "cvp_rs",
        "transfer",
        str(SOURCES / "CesiumMan.glb"),
        str(_cut_smpl(tmp_path)),
    ]
    run = subprocess.run(
        [*cmd, "--features", str(CESIUM), "-o", str(out), "--parts", "rigid"], capture_output=True, text=True
    )
    assert run.returncode == 0, run.stderr
    assert "target smpl_cut.obj: the largest of its" in run.stderr and ": rigid, as asked" in run.stderr
    bad = subprocess.run(
        [*cmd, "--features", str(CESIUM), "-o", str(out), "--parts", "glued"], capture_output=True, text=True
    )
    assert bad.returncode == 2 and "invalid choice: 'glued'" in bad.stderr


def test_a_non_manifold_target_is_repaired_by_its_envelope(tmp_path):
    """SMPL with a fin: one extra triangle on an existing edge makes that edge non-manifold."""
    m = cvp_rs.load_mesh(SMPL)
    a, b = m.faces[0, 0], m.faces[0, 1]
    tip = (m.positions[a] + m.positions[b]) / 2 + [0.0, 0.0, 0.05]
    v = np.concatenate([m.positions, tip[None]])
    f = np.concatenate([m.faces, [[a, b, len(m.positions)]]])
    path = _write_obj(tmp_path / "fin.obj", v, f)
    with pytest.raises(
        cvp_rs.MeshError,
        match=rf"fin.obj: edge \({min(a, b)}, {max(a, b)}\): non-manifold",
    ):
        cvp_rs.transfer(SOURCES / "CesiumMan.glb", path, CESIUM, envelope="never")
    tr = cvp_rs.transfer(SOURCES / "CesiumMan.glb", path, CESIUM)
    assert "non-manifold" in tr.report["envelope"]["target"]["reason"]
    assert len(tr.weights) == len(v) and np.allclose(tr.weights.sum(axis=1), 1.0, atol=1e-5)


def test_features_complete_on_a_pieced_source_writes_points_on_its_pieces(tmp_path):
    import subprocess

    mq = SOURCES / "GDQuest_mannequiny-0.3.0.glb"
    pairs = _rule_pairs(tmp_path, "GDQuest_mannequiny-0.3.0.glb")
    out = tmp_path / "full.json"
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "cvp_rs",
            "features",
            "complete",
            str(mq),
            str(SMPL),
            "--features",
            str(pairs),
            "-o",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stderr
    assert "mapped through an envelope" in run.stderr
    doc = json.loads(out.read_text())
    assert len(doc["pairs"]) > 8 and any("added" in p for p in doc["pairs"])
    # Every source point is a vertex of some piece (the file loads without the envelope's help).
    rig = cvp_rs.load_rig(mq)
    m = np.linalg.inv(rig.mesh_to_skin)
    pos = rig.positions @ m[:3, :3].T + m[:3, 3]
    for p in doc["pairs"]:
        assert np.min(np.linalg.norm(pos - np.asarray(p["source"]), axis=1)) < 1e-9, p["name"]
    # And it transfers as given.
    tr = cvp_rs.transfer(mq, SMPL, out)
    assert tr.report["feature_pairs_given"] == len(doc["pairs"]) or tr.report["feature_pairs"] >= len(
        doc["pairs"]
    )


def test_the_mannequin_largest_piece_alone_never_hits_an_internal_error(tmp_path):
    """The issue's crash path (the 334-vertex piece mapped alone, its hole capped): pairs by
    farthest-point sampling on the piece, targets at the same bbox-relative places on SMPL,
    with and without completion. Before the cap fix of issue 15 this raised InternalError ("a
    cap triangle touches its hole's rim"); 24 seeded cases were run by hand, 4 are kept here."""
    r = cvp_rs.load_rig(SOURCES / "GDQuest_mannequiny-0.3.0.glb")
    m = cvp_rs.load_mesh(SMPL)
    rv = r.surface().raw_of_main_vertex
    sp = r.positions[rv]
    rng = np.random.default_rng(0)
    lo, hi = sp.min(0), sp.max(0)
    tl, th = m.positions.min(0), m.positions.max(0)
    done = 0
    for k in (6, 7, 8, 9):
        idx = [int(rng.integers(len(rv)))]
        for _ in range(k - 1):
            idx.append(int(np.argmax(np.min(np.linalg.norm(sp[:, None] - sp[idx][None], axis=2), axis=1))))
        tp = tl + (sp[idx] - lo) / (hi - lo) * (th - tl)
        tv = [int(np.argmin(np.linalg.norm(m.positions - p, axis=1))) for p in tp]
        doc = {
            "format": "cvp-features/1",
            "pairs": [
                {"name": f"p{i}", "source": int(rv[a]), "target": b} for i, (a, b) in enumerate(zip(idx, tv))
            ],
        }
        f = tmp_path / f"piece{k}.json"
        f.write_text(json.dumps(doc))
        for complete in (True, False):
            try:
                cvp_rs.transfer(r, m, f, envelope="never", complete=complete)
                done += 1
            except cvp_rs.InternalError:
                raise
            except cvp_rs.CvpError:
                pass  # a named refusal is fine
    assert done >= 4


def test_uv_from_envelope_copies_vertices_on_a_seam():
    """A square of two triangles whose envelope faces lie in two UV charts (chart B = chart A
    moved by 10 in u): the two shared corners are copied, each face keeps its own chart."""
    from cvp_rs.envelope import uv_from_envelope

    raw = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    out_p = np.concatenate([raw[[0, 1, 2]], raw[[0, 2, 3]]])
    out_f = np.array([[0, 1, 2], [3, 4, 5]])
    out_uv = np.concatenate([out_p[:3, :2], out_p[3:, :2] + [10.0, 0.0]]).astype(np.float32)
    uv, f, vo = uv_from_envelope(raw, faces, out_p, out_f, out_uv)
    assert len(uv) == 6 and list(vo) == [0, 1, 2, 3, 0, 2]
    assert f.tolist() == [[0, 1, 2], [4, 5, 3]]
    assert np.allclose(uv[f[0]], raw[faces[0], :2]) and np.allclose(uv[f[1]], raw[faces[1], :2] + [10, 0])


def test_transfers_through_envelopes_are_the_same_bytes_for_any_thread_count(tmp_path):
    import hashlib
    import os
    import subprocess

    mq = SOURCES / "GDQuest_mannequiny-0.3.0.glb"
    pairs = _rule_pairs(tmp_path, "GDQuest_mannequiny-0.3.0.glb")
    cut = _cut_smpl(tmp_path)
    for source, target, feats in ((mq, SMPL, pairs), (SOURCES / "CesiumMan.glb", cut, CESIUM)):
        digests = []
        for threads in ("1", "2"):
            out = tmp_path / f"out_{threads}.glb"
            env = dict(os.environ, RAYON_NUM_THREADS=threads)
            cmd = [
                sys.executable,
                "-m",
                "cvp_rs",
                "transfer",
                str(source),
                str(target),
                "--features",
                str(feats),
            ]
            r = subprocess.run([*cmd, "-o", str(out), "--quiet"], capture_output=True, text=True, env=env)
            assert r.returncode == 0, r.stderr
            digests.append(hashlib.sha256(out.read_bytes()).hexdigest())
        assert digests[0] == digests[1], source.name
