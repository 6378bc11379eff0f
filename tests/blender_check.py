"""Run by Blender's Python (bpy==5.0.1, a separate venv): imports a glTF and prints what it
found as one JSON line. Usage: python blender_check.py FILE.glb [ACTION [FRAME,FRAME,...]], or
python blender_check.py --jobs JOBS.json (a list of [FILE, ACTION or null, FRAMES or null]: one
Blender for many files, a list of results). A file without animations is posed once, as its
nodes stand (the file's default pose), with "action" None."""

import json
import sys

import bpy
import numpy as np


def _sample(mesh, action, frame, scene) -> dict:
    dg = bpy.context.evaluated_depsgraph_get()
    ev = mesh.evaluated_get(dg)
    m = ev.to_mesh()
    co = np.array([(mesh.matrix_world @ v.co)[:] for v in m.vertices])
    step = max(1, len(co) // 50)
    ev.to_mesh_clear()
    return {
        "action": action,
        "frame": frame,
        "fps": scene.render.fps,
        "finite": bool(np.isfinite(co).all()),
        "extent": float(np.linalg.norm(co.max(0) - co.min(0))),
        # A few vertices, in glTF axes (Blender imports Y-up as Z-up: (x, y, z) -> (x, -z, y)).
        "sample": [[c[0], c[2], -c[1]] for c in co[::step].tolist()],
    }


def check(path: str, action_name: str | None = None, frames_arg: str | None = None) -> dict:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=path)
    arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    skinned = [o for o in bpy.data.objects if o.type == "MESH" and o.vertex_groups]
    out = {
        "armatures": len(arms),
        "bones": sorted(b.name for b in arms[0].data.bones) if arms else [],
        "skinned_meshes": len(skinned),
        "vertex_groups": sorted(g.name for g in skinned[0].vertex_groups) if skinned else [],
        "vertices": len(skinned[0].data.vertices) if skinned else 0,
        "actions": {a.name: [float(x) for x in a.frame_range] for a in bpy.data.actions},
        "poses": [],
    }
    if not (arms and skinned):
        return out
    arm, mesh = arms[0], skinned[0]
    scene = bpy.context.scene
    if not bpy.data.actions:  # nothing plays: the nodes' stored pose
        out["poses"].append(_sample(mesh, None, None, scene))
        return out
    # The importer leaves the file's default pose on the pose bones; channels an action does not
    # animate must come back to it (not keep the previous action's values).
    default = {
        pb.name: (pb.location.copy(), pb.rotation_quaternion.copy(), pb.scale.copy()) for pb in arm.pose.bones
    }
    # Only the file's first animation: channels a later action does not animate keep values the
    # importer left from the first one, so the test reorders the file to check other actions.
    first = bpy.data.actions.get(action_name) if action_name else None
    for action in [first] if first else list(bpy.data.actions)[:1]:
        for pb in arm.pose.bones:
            pb.location, pb.rotation_quaternion, pb.scale = default[pb.name]
        arm.animation_data_create()
        arm.animation_data.action = action
        if hasattr(arm.animation_data, "action_slot") and action.slots:
            arm.animation_data.action_slot = action.slots[0]
        lo, hi = action.frame_range
        frames = [float(x) for x in frames_arg.split(",")] if frames_arg else np.linspace(lo, hi, 3)
        for frame in frames:
            scene.frame_set(int(round(frame)))
            out["poses"].append(_sample(mesh, action.name, float(int(round(frame))), scene))
    return out


if sys.argv[1] == "--jobs":
    with open(sys.argv[2]) as fh:
        jobs = json.load(fh)
    print("CVP-BLENDER " + json.dumps([check(*job) for job in jobs]))
else:
    print("CVP-BLENDER " + json.dumps(check(*sys.argv[1:4])))
