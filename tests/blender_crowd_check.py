"""Run by Blender's Python (bpy==5.0.1, a separate venv): imports a crowd glTF and prints what it
found as one JSON line. Usage: python blender_crowd_check.py FILE.glb [FRAME]"""

import json
import sys

import bpy
import numpy as np

path = sys.argv[1]
frame = int(sys.argv[2]) if len(sys.argv) > 2 else 1
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=path)
arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
skinned = [o for o in bpy.data.objects if o.type == "MESH" and o.vertex_groups]
scene = bpy.context.scene
scene.frame_set(frame)
dg = bpy.context.evaluated_depsgraph_get()
meshes = []
for mesh in skinned:
    ev = mesh.evaluated_get(dg)
    m = ev.to_mesh()
    co = np.array([(mesh.matrix_world @ v.co)[:] for v in m.vertices])
    ev.to_mesh_clear()
    arm = mesh.find_armature()
    step = max(1, len(co) // 60)
    meshes.append(
        {
            "name": mesh.name,
            "armature": arm.name if arm else None,
            "vertices": len(co),
            "finite": bool(np.isfinite(co).all()),
            "min": co.min(0).tolist(),
            "max": co.max(0).tolist(),
            # A few vertices, in glTF axes (Blender imports Y-up as Z-up: (x, y, z) -> (x, -z, y)).
            "sample": [[c[0], c[2], -c[1]] for c in co[::step].tolist()],
        }
    )
actions = {}
for a in bpy.data.actions:
    slots = [s.identifier for s in a.slots] if hasattr(a, "slots") else []
    actions[a.name] = {"frame_range": [float(x) for x in a.frame_range], "slots": slots}
out = {
    "armatures": len(arms),
    "armature_names": sorted(o.name for o in arms),
    "bones": {o.name: len(o.data.bones) for o in arms},
    "active_action": {
        o.name: (o.animation_data.action.name if o.animation_data and o.animation_data.action else None)
        for o in arms
    },
    "skinned_meshes": len(skinned),
    "meshes": meshes,
    "actions": actions,
    "fps": scene.render.fps,
}
print("CVP-BLENDER " + json.dumps(out))
