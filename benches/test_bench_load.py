"""Loading and surface preparation, each next to a baseline doing the same job in the same run.

Run: python -m pytest benches --benchmark-enable --benchmark-group-by=group
"""

from __future__ import annotations

import cvp_rs
import numpy as np
import pygltflib
import pytest
import trimesh
from data_paths import SOURCES, TARGETS

# Every bench here reads the real models (data_checks.py fails them with one message without).
pytestmark = pytest.mark.needs_data

RIG = SOURCES / "CesiumMan.glb"
OBJ = TARGETS / "SMPL_human_man.obj"


def _pygltflib_rig(path):
    """Baseline: what a script would do with pygltflib + numpy to get positions, skin and clips."""
    gl = pygltflib.GLTF2().load(str(path))
    blob = gl.binary_blob()

    def acc(i):
        a = gl.accessors[i]
        bv = gl.bufferViews[a.bufferView]
        n = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}[a.type]
        dt = {5126: np.float32, 5123: np.uint16, 5121: np.uint8, 5125: np.uint32}[a.componentType]
        return np.frombuffer(blob, dt, a.count * n, (bv.byteOffset or 0) + (a.byteOffset or 0)).reshape(
            a.count, n
        )

    prim = gl.meshes[0].primitives[0]
    out = [acc(prim.attributes.POSITION), acc(prim.attributes.JOINTS_0), acc(prim.attributes.WEIGHTS_0)]
    out.append(acc(gl.skins[0].inverseBindMatrices))
    for anim in gl.animations:
        for s in anim.samplers:
            out += [acc(s.input), acc(s.output)]
    return out


@pytest.mark.benchmark(group="load rig: CesiumMan.glb")
def test_load_rig_cvp(benchmark):
    rig = benchmark(cvp_rs.load_rig, RIG)
    assert rig.joint_count == 19


@pytest.mark.benchmark(group="load rig: CesiumMan.glb")
def test_load_rig_baseline_pygltflib(benchmark):
    benchmark(_pygltflib_rig, RIG)


@pytest.mark.benchmark(group="load mesh: SMPL_human_man.obj")
def test_load_obj_cvp(benchmark):
    m = benchmark(cvp_rs.load_mesh, OBJ)
    assert len(m.positions) == 6890


@pytest.mark.benchmark(group="load mesh: SMPL_human_man.obj")
def test_load_obj_baseline_trimesh(benchmark):
    benchmark(trimesh.load, str(OBJ), process=False, maintain_order=True, force="mesh")


def _trimesh_surface(positions, faces):
    """Baseline: weld + components + boundary edges + euler number with trimesh."""
    m = trimesh.Trimesh(positions, faces, process=False)
    m.merge_vertices()
    parts = m.split(only_watertight=False)
    return len(parts), m.euler_number, len(trimesh.grouping.group_rows(m.edges_sorted, require_count=1))


@pytest.mark.benchmark(group="prepare surface: CesiumMan (3273 raw vertices)")
def test_prepare_surface_cvp(benchmark):
    rig = cvp_rs.load_rig(RIG)
    s = benchmark(cvp_rs.Surface.from_arrays, "c", rig.positions, rig.faces)
    assert s.welded_count == 2338


@pytest.mark.benchmark(group="prepare surface: CesiumMan (3273 raw vertices)")
def test_prepare_surface_baseline_trimesh(benchmark):
    rig = cvp_rs.load_rig(RIG)
    benchmark(_trimesh_surface, rig.positions, rig.faces)
