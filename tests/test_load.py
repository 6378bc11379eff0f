"""Loading the real test models: counts, bind pose, and agreement with independent readers."""

from __future__ import annotations

import cvp_rs
import numpy as np
import pygltflib
import pytest
import trimesh
from cvp_rs.geometry import forward_kinematics, trs_to_matrix
from data_paths import SOURCE_TABLE, SOURCES, TARGET_TABLE, TARGETS

# Every test here reads the real models (data_checks.py fails them with one message without).
pytestmark = pytest.mark.needs_data


@pytest.mark.parametrize("name", sorted(SOURCE_TABLE))
def test_source_counts_match_the_data_readme(rigs, name):
    raw, welded, faces, parts, joints, clips = SOURCE_TABLE[name]
    rig = rigs[name]
    s = rig.surface()
    assert len(rig.positions) == raw
    assert len(rig.faces) == faces
    assert rig.joint_count == joints
    assert len(rig.clips) == clips
    if name == "RobotExpressive.glb":
        # The README counts the scene's default pose; the rig is in the bind pose, where two
        # rigid parts meet differently. test_robot_default_pose_counts checks the README's numbers.
        assert (s.welded_count, len(s.components)) == (1816, 62)
    else:
        assert s.welded_count == welded
        assert len(s.components) == parts
    if parts == 1:
        assert s.main.closed and s.genus == 0 and s.main.manifold and s.main.consistently_oriented


def test_robot_default_pose_counts():
    """Our weld and components on the default-pose scene (read by trimesh) give the README's numbers."""
    scene = trimesh.load(SOURCES / "RobotExpressive.glb", process=False)
    geoms = scene.dump()
    pos = np.vstack([g.vertices for g in geoms])
    offs = np.cumsum([0] + [len(g.vertices) for g in geoms[:-1]])
    faces = np.vstack([g.faces + o for g, o in zip(geoms, offs)])
    s = cvp_rs.Surface.from_arrays("robot-default-pose", pos, faces)
    assert (len(pos), s.welded_count, len(faces), len(s.components)) == (7214, 1820, 3237, 63)


@pytest.mark.parametrize("name", sorted(TARGET_TABLE))
def test_target_counts_and_file_order(meshes, name):
    m = meshes[name]
    assert len(m.positions) == TARGET_TABLE[name]
    # Vertex order exactly as the file's `v` lines (feature indices depend on it).
    with open(TARGETS / name) as fh:
        v = np.array([[float(x) for x in ln.split()[1:4]] for ln in fh if ln.startswith("v ")])
    np.testing.assert_array_equal(m.positions, v)
    s = m.surface()
    assert s.main.closed and s.genus == 0 and len(s.components) == 1


@pytest.mark.parametrize("name", sorted(SOURCE_TABLE))
def test_bind_pose_round_trip(rigs, name):
    """Joints posed at the bind pose (TRS derived from the IBMs, composed by FK) reproduce the stored mesh."""
    rig = rigs[name]
    t, r, s = rig.bind_local_trs()
    glob = forward_kinematics(trs_to_matrix(t, r, s), rig.joint_parents)
    np.testing.assert_allclose(glob, rig.bind_matrices, atol=1e-5 * max(1.0, np.abs(rig.bind_matrices).max()))
    posed = rig.skin(glob)
    err = np.linalg.norm(posed - rig.positions, axis=1).max() / rig.surface().bbox_diagonal
    assert err < 1e-5, err


@pytest.mark.parametrize("name", ["CesiumMan.glb", "Fox.glb", "Quaternius_KnightCharacter.glb"])
def test_rest_pose_vs_bind_pose(rigs, name):
    """The scene's stored pose equals the bind pose for CesiumMan and Fox, not for the Knight:
    the loader must take the bind pose from the IBMs, not from the nodes."""
    rig = rigs[name]
    rest = forward_kinematics(
        trs_to_matrix(rig.rest_translation, rig.rest_rotation, rig.rest_scale),
        rig.joint_parents,
        root=rig.skin_to_world,
    )
    bind = rig.skin_to_world @ rig.bind_matrices
    dev = np.linalg.norm(rest[:, :3, 3] - bind[:, :3, 3], axis=1).max()
    scale = rig.surface().bbox_diagonal * np.linalg.norm(rig.skin_to_world[:3, 0])
    if name == "Quaternius_KnightCharacter.glb":
        assert dev > 0.05 * scale
    else:
        assert dev < 1e-5 * scale


_IDENTITY = np.eye(4)


def _node_worlds(gl: pygltflib.GLTF2) -> tuple[list[np.ndarray], dict[int, int]]:
    parent = {c: i for i, n in enumerate(gl.nodes) for c in (n.children or [])}

    def local(n) -> np.ndarray:
        if n.matrix:
            return np.array(n.matrix, dtype=np.float64).reshape(4, 4).T
        t = np.array(n.translation or [0.0, 0, 0])[None]
        r = np.array(n.rotation or [0.0, 0, 0, 1])[None]
        s = np.array(n.scale or [1.0, 1, 1])[None]
        return trs_to_matrix(t, r, s)[0]

    def world(i: int) -> np.ndarray:
        m = local(gl.nodes[i])
        while i in parent:
            i = parent[i]
            m = local(gl.nodes[i]) @ m
        return m

    return [world(i) for i in range(len(gl.nodes))], parent


def _skin_frame(gl: pygltflib.GLTF2, blob: bytes, mesh_node, ibm: np.ndarray) -> np.ndarray:
    """The frame the loader must put positions in, decided independently: the root joints'
    parent frame as stored, unless the mesh node's world frame makes the rest pose reproduce the
    stored positions clearly better (the IBMs were written against the mesh node)."""
    worlds, parent = _node_worlds(gl)
    joints = gl.skins[0].joints
    roots = [j for j in joints if parent.get(j) not in set(joints)]
    p_world = worlds[parent[roots[0]]] if roots[0] in parent else np.eye(4)
    m = np.linalg.inv(p_world) @ worlds[gl.nodes.index(mesh_node)]
    if np.allclose(m, np.eye(4), atol=1e-9):
        return _IDENTITY
    prim = gl.meshes[mesh_node.mesh].primitives[0]
    pos = _accessor(gl, blob, prim.attributes.POSITION).astype(np.float64)
    jj = _accessor(gl, blob, prim.attributes.JOINTS_0).astype(np.int64)
    ww = _accessor(gl, blob, prim.attributes.WEIGHTS_0).astype(np.float64)
    rest = np.array([np.linalg.inv(p_world) @ worlds[j] for j in joints])  # FK from the parent frame
    skin = rest @ ibm
    hom = np.c_[pos, np.ones(len(pos))]
    posed = sum(ww[:, k : k + 1] * np.einsum("nab,nb->na", skin[jj[:, k]][:, :3], hom) for k in range(4))
    posed /= ww.sum(1, keepdims=True)
    as_is = np.median(np.linalg.norm(posed - pos, axis=1))
    moved = np.median(np.linalg.norm(posed - (pos @ m[:3, :3].T + m[:3, 3]), axis=1))
    return m if moved < 0.5 * as_is else _IDENTITY


def _accessor(gl: pygltflib.GLTF2, blob: bytes, index: int) -> np.ndarray:
    """A plain, independent accessor reader (tightly packed or strided, no sparse)."""
    a = gl.accessors[index]
    bv = gl.bufferViews[a.bufferView]
    n = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}[a.type]
    dt = np.dtype({5126: "<f4", 5123: "<u2", 5121: "u1", 5125: "<u4"}[a.componentType])
    stride = bv.byteStride or n * dt.itemsize
    start = (bv.byteOffset or 0) + (a.byteOffset or 0)
    rows = [np.frombuffer(blob, dt, n, start + i * stride) for i in range(a.count)]
    return np.array(rows)


@pytest.mark.parametrize(
    "name", ["CesiumMan.glb", "Fox.glb", "Quaternius_KnightCharacter.glb", "Quaternius_Husky.glb"]
)
def test_agrees_with_pygltflib(rigs, name):
    rig = rigs[name]
    gl = pygltflib.GLTF2().load(str(SOURCES / name))
    blob = gl.binary_blob()
    skinned = [n for n in gl.nodes if n.mesh is not None and n.skin is not None]
    assert len(skinned) == 1
    prims = gl.meshes[skinned[0].mesh].primitives
    assert len(rig.parts) == len(prims)
    skin_joints = gl.skins[0].joints
    ibm = _accessor(gl, blob, gl.skins[0].inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)
    frame = _skin_frame(gl, blob, skinned[0], ibm)
    ibm = ibm @ np.linalg.inv(frame)
    np.testing.assert_allclose(rig.inverse_bind_matrices, ibm, rtol=0, atol=1e-6 * np.abs(ibm).max())
    assert rig.joint_names == [gl.nodes[j].name for j in skin_joints]
    for part, prim in zip(rig.parts, prims):
        sl = slice(part.vertex_start, part.vertex_start + part.vertex_count)
        pos = _accessor(gl, blob, prim.attributes.POSITION).astype(np.float64)
        pos = pos @ frame[:3, :3].T + frame[:3, 3]
        tol = 0 if frame is _IDENTITY else 1e-5 * np.abs(pos).max()  # node TRS are float32 in Rust
        np.testing.assert_allclose(rig.positions[sl], pos, rtol=0, atol=tol)
        j = _accessor(gl, blob, prim.attributes.JOINTS_0)
        w = _accessor(gl, blob, prim.attributes.WEIGHTS_0)
        used = w > 0
        np.testing.assert_array_equal(rig.joints[sl, :4][used], j[used])
        np.testing.assert_array_equal(rig.weights[sl, :4], w)
        if prim.indices is None:
            idx = np.arange(part.vertex_count).reshape(-1, 3)
        else:
            idx = _accessor(gl, blob, prim.indices).reshape(-1, 3)
        np.testing.assert_array_equal(
            rig.faces[part.face_start : part.face_start + part.face_count], idx + part.vertex_start
        )
    for clip, anim in zip(rig.clips, gl.animations):
        assert len(clip.channels) == len(anim.channels)
        for ch, ach in zip(clip.channels, anim.channels):
            s = anim.samplers[ach.sampler]
            assert (ch.node, ch.path, ch.interpolation) == (ach.target.node, ach.target.path, s.interpolation)
            np.testing.assert_array_equal(ch.times, _accessor(gl, blob, s.input).ravel())
            np.testing.assert_array_equal(ch.values, _accessor(gl, blob, s.output))


def test_multi_skin_and_rigid_parts(rigs):
    rig = rigs["RobotExpressive.glb"]
    kinds = [p.binding for p in rig.parts]
    assert kinds.count("skinned") == 4 and kinds.count("rigid") == 15
    # Rigid parts move with one joint, weight 1.
    for p in rig.parts:
        sl = slice(p.vertex_start, p.vertex_start + p.vertex_count)
        if p.binding == "rigid":
            assert (rig.joints[sl, 0] == p.rigid_joint).all() and (rig.weights[sl, 0] == 1).all()
    # Every vertex of the character lies inside the skeleton's rough extent (no part in another frame).
    lo, hi = rig.bind_positions.min(0), rig.bind_positions.max(0)
    pad = 0.5 * np.linalg.norm(hi - lo)
    assert ((rig.positions > lo - pad) & (rig.positions < hi + pad)).all()


def test_weights_are_normalized_and_in_range(rigs):
    for name, rig in rigs.items():
        assert rig.joints.max() < rig.joint_count, name
        sums = rig.weights.sum(axis=1)
        assert np.abs(sums - 1).max() < 2e-2, name
