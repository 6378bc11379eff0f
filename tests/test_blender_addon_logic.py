"""The Blender add-on's pure logic, outside Blender: pair bookkeeping, coordinate spaces, the
source match, feature documents through cvp_rs, and the extension build (no download)."""

from __future__ import annotations

import base64
import hashlib
import json
import sys
import zipfile

import cvp_rs
import numpy as np
import pytest
from data_paths import FEATURES, ROOT, SOURCES, TARGETS

sys.path.insert(0, str(ROOT / "blender"))
from blender_build import build  # noqa: E402
from cvp_rs_blender import core, spaces  # noqa: E402
from cvp_rs_blender.pairs import PairError, PairList, features_document, mirror_name  # noqa: E402

sys.path.remove(str(ROOT / "blender"))


def test_the_pure_modules_do_not_need_bpy():
    assert "bpy" not in sys.modules


@pytest.mark.parametrize(
    "name, other",
    [
        ("l_hand", "r_hand"),
        ("r_front_paw", "l_front_paw"),
        ("hand.L", "hand.R"),
        ("LeftFoot", "RightFoot"),
        ("left_ear", "right_ear"),
        ("thigh_R", "thigh_L"),
        ("head_top", "head_top_mirror"),
        ("lip", "lip_mirror"),  # an "l" inside a word is no side
    ],
)
def test_mirror_name(name, other):
    assert mirror_name(name) == other


def test_pair_list_rules():
    pl = PairList()
    a = pl.add("body", 3, 10)
    assert a.name == "pair1" and pl.add("body", 4, 11).name == "pair2"
    pl.add("body", 5, 12, "nose")
    with pytest.raises(PairError, match="'nose': the name is used twice"):
        pl.add("body", 6, 13, "nose")
    with pytest.raises(PairError, match="source vertex 3 of 'body' is already used by pair 'pair1'"):
        pl.add("body", 3, 14, "x")
    pl.add("eyes", 3, 14, "eye")  # the same index on another source object is another vertex
    with pytest.raises(PairError, match="target vertex 12 is already used by pair 'nose'"):
        pl.add("body", 7, 12, "y")
    with pytest.raises(PairError, match="used twice"):
        pl.rename(0, "nose")
    with pytest.raises(PairError, match="needs a name"):
        pl.rename(0, "  ")
    assert pl.rename(0, "tail").name == "tail"
    assert pl.free_name("nose") == "nose2" and pl.free_name("ear") == "ear"
    assert len(pl) == 4 and pl.names == ["tail", "pair2", "nose", "eye"]
    pl.move(3, 0)
    assert pl.names[0] == "eye"
    pl.add("body", 8, 15, "knee", added="bend: knee, front")
    assert pl.clear_added() == 1 and "knee" not in pl.names
    assert pl.remove(pl.index("nose")).target_vertex == 12
    with pytest.raises(PairError, match="no pair named 'nose'"):
        pl.index("nose")


def test_fit_similarity_recovers_a_similarity():
    rng = np.random.default_rng(1)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))  # a rotation
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = 0.37 * q, [1.0, -2.0, 0.5]
    a = rng.normal(size=(20, 3))
    fit, rms = spaces.fit_similarity(a, spaces.transform(m, a))
    np.testing.assert_allclose(fit, m, atol=1e-12)
    assert rms < 1e-12
    # A mirror image is fitted by a proper rotation (with a residual), never by a reflection.
    mirrored = a * [-1.0, 1.0, 1.0]
    fit, rms = spaces.fit_similarity(a, mirrored)
    assert np.linalg.det(fit[:3, :3]) > 0 and rms > 0.1
    with pytest.raises(ValueError, match="at least 3"):
        spaces.fit_similarity(a[:2], a[:2])


def test_axes_and_placement():
    c = spaces.Y_UP_TO_Z_UP
    np.testing.assert_array_equal(spaces.transform(c, [[1.0, 2.0, 3.0]]), [[1.0, -3.0, 2.0]])
    np.testing.assert_array_equal(spaces.import_axes(".OBJ"), c)
    np.testing.assert_array_equal(spaces.import_axes(".ply"), np.eye(4))
    # The OBJ importer keeps the file's numbers and rotates the object: K is the identity.
    np.testing.assert_allclose(spaces.file_from_local(c, ".obj"), np.eye(4))
    # Moved and scaled after the import: K (recorded at import) is unchanged, the result is
    # placed where the target now is.
    moved = np.eye(4)
    moved[:3, 3] = [0.5, 0.0, 1.0]
    moved = moved @ c @ np.diag([2.0, 2.0, 2.0, 1.0])
    x = spaces.result_placement(moved, np.eye(4))
    f = np.array([[0.1, 0.2, 0.3]])
    np.testing.assert_allclose(spaces.transform(x @ c, f), spaces.transform(moved, f))
    np.testing.assert_allclose(spaces.result_placement(c, np.eye(4)), np.eye(4), atol=1e-15)


def test_nearest_ties_to_the_lowest_index():
    p = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0], [0.0, 5, 0]])
    idx, d = spaces.nearest(p, [[0.9, 0, 0], [0.0, 4.0, 0]], chunk=1)
    assert idx.tolist() == [1, 3] and np.allclose(d, [0.1, 1.0])


def _as_blender(rig, m):
    """The Fox as the glTF importer would place it, moved by the similarity m (armature space)."""
    pose = core.source_poses(rig)[0]
    heads = dict(zip(rig.joint_names, spaces.transform(m, pose.joints)))
    return heads, spaces.transform(m, pose.vertices)


def test_source_match_finds_raw_vertices_through_any_similarity():
    rig = cvp_rs.load_rig(SOURCES / "Fox.glb")
    m = np.eye(4)
    m[:3, :3] = 0.01 * spaces.Y_UP_TO_Z_UP[:3, :3]
    m[:3, 3] = [3.0, 1.0, -2.0]
    heads, verts = _as_blender(rig, m)
    match = core.source_match(rig, heads)
    assert match.fit_residual < 1e-9
    pick = np.array([0, 17, 900, len(verts) - 1])
    raw = core.raw_source_vertices(match, verts[pick], ["a", "b", "c", "d"], rig)
    # Fox duplicates vertices along seams: the match may give a copy at the same place.
    np.testing.assert_allclose(rig.positions[raw], rig.positions[pick])
    np.testing.assert_allclose(match.armature_points(raw), verts[pick], atol=1e-9)
    far = verts[[5]] + 0.2 * np.ptp(verts, 0)
    with pytest.raises(cvp_rs.FeatureError, match="pair 'x': the source vertex lies"):
        core.raw_source_vertices(match, far, ["x"], rig)
    with pytest.raises(cvp_rs.ArgumentError, match="bones named like the file's joints"):
        core.source_match(rig, {"a": (0, 0, 0), "b": (1, 0, 0)})


def test_a_document_snaps_like_the_shared_file(tmp_path):
    """Pairs as the panel keeps them → a cvp-features/1 file → the same vertices as the shared one."""
    src, tgt = SOURCES / "Fox.glb", TARGETS / "Quaternius_Husky_static.obj"
    shared = cvp_rs.load_features(FEATURES / "Fox__Quaternius_Husky_static.json", src, tgt)
    rig, mesh = cvp_rs.load_rig(src), cvp_rs.load_mesh(tgt)
    pl = PairList()
    for i, (n, t) in enumerate(zip(shared.names, shared.target_vertex)):
        pl.add("fox", i, int(t), n)  # the Blender source vertex is not used by file_document
    doc = core.file_document(list(pl), rig, shared.source_vertex, mesh.positions, src.name, tgt.name)
    path = core.write_document(doc, tmp_path / "pairs.json")
    again = cvp_rs.load_features(path, src, tgt)
    np.testing.assert_array_equal(again.source_main, shared.source_main)
    np.testing.assert_array_equal(again.target_main, shared.target_main)
    assert json.loads(path.read_text())["source_file"] == "Fox.glb"
    # The index form the transfer uses reads back to the same raw vertices.
    blender_mesh = core.target_mesh("husky", mesh.positions, mesh.faces)
    fp = cvp_rs.parse_features(core.index_document(list(pl), shared.source_vertex), rig, blender_mesh)
    np.testing.assert_array_equal(fp.source_vertex, shared.source_vertex)
    np.testing.assert_array_equal(fp.target_vertex, shared.target_vertex)


def test_features_document_needs_one_position_per_pair():
    pl = PairList()
    pl.add("o", 1, 2, "a", added="limb tip: hand")
    doc = features_document(list(pl), [[0, 0, 0]], [[1, 2, 3]], "s.glb", "t.obj")
    assert doc["pairs"] == [
        {"name": "a", "source": [0.0, 0.0, 0.0], "target": [1.0, 2.0, 3.0], "added": "limb tip: hand"}
    ]
    with pytest.raises(ValueError):
        features_document(list(pl), [], [[1, 2, 3]], "s.glb", "t.obj")


def test_build_assembles_the_zip_without_downloading(tmp_path):
    deps = tmp_path / "deps"
    deps.mkdir()
    out = build.build(tmp_path / "dist", deps=deps)
    assert out.name == f"cvp_rs_blender-{build.project_version()}.zip"
    with zipfile.ZipFile(out) as z:
        names = z.namelist()
        manifest = z.read("blender_manifest.toml").decode()
        wheel = next(n for n in names if n.startswith("wheels/cvp_rs-"))
        assert f'"./{wheel}"' in manifest and 'platforms = ["linux-x64"]' in manifest
        assert {"__init__.py", "pairs.py", "spaces.py", "ops.py", "ui.py"} <= set(names)
        assert not any("__pycache__" in n for n in names)
        whl = tmp_path / "w.whl"
        whl.write_bytes(z.read(wheel))
    with zipfile.ZipFile(whl) as w:
        record = w.read(next(n for n in w.namelist() if n.endswith("RECORD"))).decode().splitlines()
        assert any(n.startswith("cvp_rs/_core") and ".abi3." in n for n in w.namelist())
        for line in record:
            name, digest, size = line.rsplit(",", 2)
            if not digest:
                continue
            data = w.read(name)
            want = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
            assert digest == f"sha256={want}" and int(size) == len(data), name


def test_progress_from_the_transfer_messages():
    assert core.progress([]) == (0.05, "transfer: loading")
    f, status = core.progress(["loaded a.glb", "completed the features: 3 added", "surface map: 40 paths"])
    assert abs(f - (0.05 + 0.9 * 3 / 5)) < 1e-12 and status == "transfer: surface map: 40 paths"
    every = ["loaded", "completed", "surface map", "joints", "weights", "weights again"]
    assert core.progress(every)[0] == 0.95  # 100 % is for the result in the scene


def test_a_transfer_job_reports_a_failure_in_one_line(tmp_path):
    """The worker thread turns a cvp_rs error into the one-line message the panel reports."""
    src, tgt = SOURCES / "Fox.glb", TARGETS / "Quaternius_Husky_static.obj"
    mesh = cvp_rs.load_mesh(tgt)
    doc = {
        "format": "cvp-features/1",
        "pairs": [{"name": f"p{i}", "source": i, "target": i} for i in range(3)],
    }
    job = core.TransferJob(
        core.TransferInputs(str(src), "husky", mesh.positions, mesh.faces, doc, str(tmp_path / "out.glb"))
    ).start()
    job.wait(60)
    assert job.done and job.report is None
    assert job.error == "husky pairs: pairs: 3 pairs; at least 4 are needed (15-30 recommended)", job.error
    assert not (tmp_path / "out.glb").exists()


def test_nearest_corner_of_a_clicked_face():
    corners = [[0.0, 0, 0], [1.0, 0, 0], [0.0, 1, 0], [1.0, 1, 0]]
    assert spaces.nearest_corner(corners, [10, 11, 12, 13], [0.9, 0.8, 0.0]) == 13
    assert spaces.nearest_corner(corners, [10, 11, 12, 13], [0.1, 0.2, 0.0]) == 10
    with pytest.raises(ValueError):
        spaces.nearest_corner(corners, [1, 2], [0, 0, 0])


def _fox_onto_husky_job(out, **settings):
    """A finished TransferJob of the Fox onto the static Husky with the shared pairs by vertex
    index (as the panel sends them) and the given panel settings."""
    src, tgt = SOURCES / "Fox.glb", TARGETS / "Quaternius_Husky_static.obj"
    shared = cvp_rs.load_features(FEATURES / "Fox__Quaternius_Husky_static.json", src, tgt)
    mesh = cvp_rs.load_mesh(tgt)
    doc = {
        "format": "cvp-features/1",
        "pairs": [
            {"name": n, "source": int(s), "target": int(t)}
            for n, s, t in zip(shared.names, shared.source_vertex, shared.target_vertex)
        ],
    }
    inputs = core.TransferInputs(str(src), "husky", mesh.positions, mesh.faces, doc, str(out), **settings)
    job = core.TransferJob(inputs).start()
    job.wait(120)
    assert job.done and job.error is None, job.error
    return job


@pytest.mark.parametrize(("rest", "normalize"), [("target", False), ("source", False), ("target", True)])
def test_a_transfer_job_passes_the_rest_pose_settings(tmp_path, rest, normalize):
    """The panel's Rest pose and Normalize pose reach cvp_rs.transfer (its report says so), and
    the panel's messages are the CLI's `rest pose:` line and the report's notes."""
    out = tmp_path / "out.glb"
    job = _fox_onto_husky_job(out, rest=rest, normalize_pose=normalize)
    rp = job.report["rest_pose"]
    assert (rp["rest"], rp["normalized"], rp["corrected"]) == (rest, normalize, True)
    assert rp["passes"] == 1
    line, notes = core.rest_pose_messages(job.report)
    from cvp_rs.cli import rest_pose_line

    assert line == rest_pose_line(rp) and notes == rp["notes"]
    assert "corrected by more than 20 deg" in line
    rig = cvp_rs.load_rig(out)
    default = rig.pose_from_local(rig.rest_translation, rig.rest_rotation, rig.rest_scale)
    moved = float(np.abs(default - rig.positions).max()) / float(np.ptp(rig.positions, axis=0).max())
    # Only rest="source" (not normalized) shows another pose than the bind mesh with no clip.
    assert (moved > 0.05) == (rest == "source" and not normalize), moved
    assert core.rest_pose_messages(None) == (None, [])


def test_refine_pose_setting_reaches_the_transfer(tmp_path):
    """The panel's *Refine pose* maps twice (the report's passes)."""
    out = tmp_path / "refined.glb"
    job = _fox_onto_husky_job(out, refine_pose=True)
    assert job.report["rest_pose"]["passes"] == 2 and out.stat().st_size > 0
