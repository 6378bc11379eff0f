"""Every supported container and format gives the same geometry in the same order."""

from __future__ import annotations

import base64
import json
import shutil

import cvp_rs
import numpy as np
import pygltflib
import pytest
import trimesh
from data_paths import SOURCES, TARGETS
from gltf_edit import split_glb


@pytest.fixture(scope="module")
def spot():
    return cvp_rs.load_mesh(TARGETS / "spot_low_resolution.obj")


@pytest.mark.parametrize("fmt", ["ply", "off", "glb"])
@pytest.mark.needs_data
def test_exported_formats_round_trip(tmp_path, spot, fmt):
    out = tmp_path / f"spot.{fmt}"
    trimesh.Trimesh(spot.positions, spot.faces, process=False).export(out)
    m = cvp_rs.load_mesh(out)
    np.testing.assert_allclose(m.positions, spot.positions, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(m.faces, spot.faces)


@pytest.mark.needs_data
def test_stl_is_not_merged_but_welds_back(tmp_path, spot):
    out = tmp_path / "spot.stl"
    trimesh.Trimesh(spot.positions, spot.faces, process=False).export(out)
    m = cvp_rs.load_mesh(out)
    assert len(m.positions) == 3 * len(spot.faces)  # STL stores corners; nothing merged on load
    s = m.surface()
    assert s.welded_count == len(spot.positions) and s.genus == 0 and s.main.closed


def test_obj_with_uvs_normals_quads_keeps_file_order(tmp_path):
    text = (
        "o thing\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0.5 0.5 1\n"
        "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\n"
        "usemtl skin\ns off\n"
        "f 1/1/1 4/4/1 3/3/1 2/2/1\nf 1/1 2/2 5/3\nf -4/2 -3/3 -1/4\nf 3//1 4//1 5//1\nf 4 1 5\n"
    )
    p = tmp_path / "pyramid.obj"
    p.write_text(text)
    m = cvp_rs.load_mesh(p)
    np.testing.assert_array_equal(m.positions[:, :2], [[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]])
    assert m.faces.tolist()[:2] == [[0, 3, 2], [0, 2, 1]]
    s = m.surface()
    assert s.main.closed and s.genus == 0 and s.main.consistently_oriented


@pytest.mark.needs_data
def test_static_gltf_in_world_coordinates(tmp_path, spot):
    """A node transform (translation + uniform scale) is applied: glTF meshes come in world space."""
    out = tmp_path / "spot.glb"
    trimesh.Trimesh(spot.positions, spot.faces, process=False).export(out)
    gl = pygltflib.GLTF2().load(str(out))
    node = next(n for n in gl.nodes if n.mesh is not None)
    node.matrix = None
    node.translation, node.scale = [1.0, 2.0, 3.0], [2.0, 2.0, 2.0]
    moved = tmp_path / "spot_moved.glb"
    gl.save(str(moved))
    m = cvp_rs.load_mesh(moved)
    base = cvp_rs.load_mesh(out)
    np.testing.assert_allclose(m.positions, base.positions * 2 + [1, 2, 3], atol=1e-9)


@pytest.mark.parametrize("kind", ["datauri", "binfile"])
@pytest.mark.needs_data
def test_gltf_with_external_or_data_uri_buffers(tmp_path, kind):
    src = SOURCES / "Fox.glb"
    doc, blob = split_glb(src.read_bytes())
    out = tmp_path / "sub dir" / "fox.gltf"
    out.parent.mkdir()
    if kind == "binfile":
        doc["buffers"][0]["uri"] = "fox%20data.bin"  # percent-encoded relative URI
        (out.parent / "fox data.bin").write_bytes(blob)
    else:
        doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
    out.write_text(json.dumps(doc))
    a = cvp_rs.load_rig(src)
    b = cvp_rs.load_rig(out)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.weights, b.weights)
    np.testing.assert_array_equal(a.inverse_bind_matrices, b.inverse_bind_matrices)
    assert [c.name for c in a.clips] == [c.name for c in b.clips]
    if kind == "binfile":
        (out.parent / "fox data.bin").unlink()
        with pytest.raises(cvp_rs.FileFormatError, match=r"fox\.gltf: buffer 0: cannot read"):
            cvp_rs.load_rig(out)


@pytest.mark.needs_data
def test_rigged_gltf_as_mesh_is_its_bind_pose(tmp_path):
    shutil.copy(SOURCES / "CesiumMan.glb", tmp_path / "c.glb")
    m = cvp_rs.load_mesh(tmp_path / "c.glb")
    r = cvp_rs.load_rig(SOURCES / "CesiumMan.glb")
    np.testing.assert_array_equal(m.positions, r.positions)
    np.testing.assert_array_equal(m.faces, r.faces)
