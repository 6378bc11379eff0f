"""A catalogue of hand-made bad files: each gives a named CvpError (exit code 2 on the CLI), never
a panic, a segfault or a traceback from deep inside."""

from __future__ import annotations

import functools
import hashlib
import json
import struct
import subprocess
import sys

import cvp_rs
import pytest
from data_paths import DATA, SOURCES
from gltf_edit import accessor_offset, join_glb, split_glb


@functools.cache
def fox() -> bytes:
    # Read on first use, not at import: without the data the cases that need none still run.
    return (SOURCES / "Fox.glb").read_bytes()


def fox_edit(fn):
    doc, blob = split_glb(fox())
    blob = bytearray(blob)
    fn(doc, blob)
    return join_glb(doc, bytes(blob))


def _prim(doc):
    return doc["meshes"][0]["primitives"][0]


def _nan_position(doc, blob):
    off = accessor_offset(doc, _prim(doc)["attributes"]["POSITION"]) + 12 * 5
    blob[off : off + 4] = struct.pack("<f", float("nan"))


def _bad_joint(doc, blob):
    a = _prim(doc)["attributes"]["JOINTS_0"]
    off = accessor_offset(doc, a)
    size = {5121: 1, 5123: 2}[doc["accessors"][a]["componentType"]]
    blob[off : off + size] = (200).to_bytes(size, "little")
    w = accessor_offset(doc, _prim(doc)["attributes"]["WEIGHTS_0"])
    blob[w : w + 4] = struct.pack("<f", 1.0)


def _count_huge(doc, blob):
    doc["accessors"][_prim(doc)["attributes"]["POSITION"]]["count"] = 10**7


def _view_past_buffer(doc, blob):
    doc["bufferViews"][0]["byteLength"] = 10**9


def _points(doc, blob):
    _prim(doc)["mode"] = 0


def _no_skin(doc, blob):
    doc.pop("skins")
    for n in doc["nodes"]:
        n.pop("skin", None)


def _no_weights(doc, blob):
    _prim(doc)["attributes"].pop("WEIGHTS_0")


def _cycle(doc, blob):
    doc["nodes"][2].setdefault("children", []).append(0)
    doc["nodes"][0].setdefault("children", []).append(2)


def _sampler_mismatch(doc, blob):
    s = doc["animations"][0]["samplers"][0]
    doc["accessors"][s["output"]]["count"] -= 1


def _no_primitives_mesh(doc, blob):
    doc["meshes"][0]["primitives"] = []


def _bad_index(doc, blob):
    prim = _prim(doc)
    n = doc["accessors"][prim["attributes"]["POSITION"]]["count"]
    # Fox has no index buffer: add one that points past the vertices.
    blob += struct.pack("<3I", 0, 1, n + 5)
    doc["buffers"][0]["byteLength"] = len(blob)
    doc["bufferViews"].append({"buffer": 0, "byteOffset": len(blob) - 12, "byteLength": 12})
    doc["accessors"].append(
        {"bufferView": len(doc["bufferViews"]) - 1, "componentType": 5125, "count": 3, "type": "SCALAR"}
    )
    prim["indices"] = len(doc["accessors"]) - 1


def _skin_without_joints(doc, blob):
    doc["skins"][0]["joints"] = []


GLB_CASES = {
    "skin_without_joints": (lambda: fox_edit(_skin_without_joints), "skin 0: has no joints"),
    "empty": (lambda: b"", "not a valid glTF"),
    "garbage": (lambda: bytes(range(256)) * 4, "not a valid glTF"),
    "truncated": (lambda: fox()[: len(fox()) // 2], "glTF"),
    "nan_position": (lambda: fox_edit(_nan_position), "POSITION (accessor"),
    "joint_beyond_skin": (lambda: fox_edit(_bad_joint), "uses joint 200 but skin 0 has 24 joints"),
    "accessor_out_of_range": (lambda: fox_edit(_count_huge), "reads bytes up to"),
    "view_past_buffer": (lambda: fox_edit(_view_past_buffer), "runs past buffer 0"),
    "points_primitive": (lambda: fox_edit(_points), "not triangles"),
    "no_skin": (lambda: fox_edit(_no_skin), "has no skin"),
    "skinned_without_weights": (lambda: fox_edit(_no_weights), "lacks JOINTS_0 or WEIGHTS_0"),
    "node_cycle": (lambda: fox_edit(_cycle), "node"),
    "sampler_count_mismatch": (lambda: fox_edit(_sampler_mismatch), "sampler output has"),
    "mesh_without_primitives": (lambda: fox_edit(_no_primitives_mesh), "has no primitives"),
    "index_out_of_range": (lambda: fox_edit(_bad_index), "vertex index 1733 is out of range"),
}


# Every other case edits the Fox from the test data.
WITHOUT_DATA = {"empty", "garbage"}


@pytest.mark.parametrize(
    "case",
    [pytest.param(c, marks=() if c in WITHOUT_DATA else pytest.mark.needs_data) for c in sorted(GLB_CASES)],
)
def test_bad_glb(tmp_path, case):
    make, expected = GLB_CASES[case]
    path = tmp_path / f"bad_{case}.glb"
    path.write_bytes(make())
    with pytest.raises(cvp_rs.CvpError) as ei:
        cvp_rs.load_rig(path)
    msg = str(ei.value)
    assert not isinstance(ei.value, cvp_rs.InternalError), msg
    assert f"bad_{case}.glb" in msg and expected in msg, msg


@pytest.mark.needs_data
def test_gltf_missing_external_buffer(tmp_path):
    doc, _ = split_glb(fox())
    doc["buffers"][0]["uri"] = "nowhere.bin"
    p = tmp_path / "fox.gltf"
    p.write_text(json.dumps(doc))
    with pytest.raises(cvp_rs.FileFormatError, match=r"fox\.gltf: buffer 0: cannot read '.*nowhere\.bin'"):
        cvp_rs.load_rig(p)


@pytest.mark.needs_data
def test_remote_uri_is_never_downloaded(tmp_path):
    doc, _ = split_glb(fox())
    doc["buffers"][0]["uri"] = "https://example.com/fox.bin"
    p = tmp_path / "fox.gltf"
    p.write_text(json.dumps(doc))
    with pytest.raises(cvp_rs.FileFormatError, match="remote URI .* not supported"):
        cvp_rs.load_rig(p)


MESH_CASES = {
    "garbage.obj": ("v 0 0 0\nv 1 zero 0\n", "line 2: y 'zero' is not a number"),
    "face_out_of_range.obj": ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", "line 4: face index 4 is out of range"),
    "nan.obj": ("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n", "line 2: x 'nan' is not finite"),
    "empty.obj": ("# nothing here\n", "no triangle faces"),
    "line_only.obj": ("v 0 0 0\nv 1 0 0\nf 1 2\n", "at least 3 corners"),
    "truncated.off": ("OFF\n3 1 0\n0 0 0\n1 0 0\n", "file ends after 2 of 3 vertices"),
    "not_off.off": ("PLY\n", "expected an OFF header"),
    "garbage.ply": ("ply\nformat nonsense\n", "cannot parse as PLY"),
    "garbage.stl": ("solid x\nfacet normal oops\n", "garbage.stl"),
    "binary.obj": (b"\xff\xfe\x00\x01" * 10, "not a text file"),
    "model.fbx": ("whatever", "unsupported mesh format '.fbx'"),
}


@pytest.mark.parametrize("case", sorted(MESH_CASES))
def test_bad_mesh_files(tmp_path, case):
    content, expected = MESH_CASES[case]
    path = tmp_path / case
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    with pytest.raises(cvp_rs.CvpError) as ei:
        cvp_rs.load_mesh(path)
    msg = str(ei.value)
    assert case in msg and expected in msg, msg


@pytest.mark.needs_data
def test_missing_file_and_directory(tmp_path):
    with pytest.raises(cvp_rs.FileFormatError, match=r"nope\.glb: cannot read: no such file"):
        cvp_rs.load_rig(tmp_path / "nope.glb")
    with pytest.raises(cvp_rs.FileFormatError, match="not a file"):
        cvp_rs.load_mesh(tmp_path)
    with pytest.raises(cvp_rs.FileFormatError, match="must be a glTF"):
        cvp_rs.load_rig(DATA / "targets" / "spot_low_resolution.obj")


def test_surface_argument_errors():
    import numpy as np

    with pytest.raises(cvp_rs.ArgumentError, match=r"m: face 0: vertex index 7 is out of range"):
        cvp_rs.Surface.from_arrays("m", np.zeros((3, 3)), [[0, 1, 7]])
    with pytest.raises(cvp_rs.ArgumentError, match=r"expected shape \(N, 3\)"):
        cvp_rs.Surface.from_arrays("m", np.zeros((3, 2)), [[0, 1, 2]])
    with pytest.raises(cvp_rs.MeshError, match=r"m: vertex 1: position .* is not finite"):
        cvp_rs.Surface.from_arrays("m", [[0, 0, 0], [np.nan, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    with pytest.raises(cvp_rs.MeshError, match="no faces"):
        cvp_rs.Surface.from_arrays("m", np.zeros((3, 3)), np.zeros((0, 3), dtype=np.int64))
    with pytest.raises(cvp_rs.ArgumentError, match="component 5 does not exist"):
        cvp_rs.Surface.from_arrays("m", np.eye(3), [[0, 1, 2]], main_component=5)


@pytest.mark.needs_data
def test_cli_exit_code_2_and_one_line(tmp_path):
    bad = tmp_path / "broken.glb"
    bad.write_bytes(fox()[:1000])
    r = subprocess.run([sys.executable, "-m", "cvp_rs", "info", str(bad)], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.startswith("cvp-rs: error:") and "broken.glb" in r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = subprocess.run(
        [sys.executable, "-m", "cvp_rs", "info", str(tmp_path / "missing.obj")],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "missing.obj: cannot read" in r.stderr
    r = subprocess.run([sys.executable, "-m", "cvp_rs", "frobnicate"], capture_output=True, text=True)
    assert r.returncode == 2


@pytest.mark.needs_data
def test_inputs_are_never_modified(tmp_path):
    files = sorted(DATA.rglob("*.*"))
    before = {f: hashlib.sha256(f.read_bytes()).hexdigest() for f in files}
    r = subprocess.run(
        [sys.executable, "-m", "cvp_rs", "info", *[str(f) for f in files if f.suffix in {".glb", ".obj"}]],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    assert {f: hashlib.sha256(f.read_bytes()).hexdigest() for f in files} == before
