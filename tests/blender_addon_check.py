"""Run by Blender's Python (bpy==5.0.1, a separate venv) for tests/test_blender_addon.py: installs
the built extension zip into a fresh user folder, drives the panel's operators as a user would and
prints what it found as one JSON line.

Usage: python blender_addon_check.py CONFIG.json (see test_blender_addon.py for the keys)."""

import json
import os
import sys

with open(sys.argv[1]) as fh:
    cfg = json.load(fh)
os.environ["BLENDER_USER_RESOURCES"] = cfg["user_dir"]  # a fresh Blender user folder

import bpy  # noqa: E402
import numpy as np  # noqa: E402

out = {}
bpy.ops.wm.read_factory_settings(use_empty=True)
r = bpy.ops.extensions.package_install_files(filepath=cfg["zip"], repo="user_default", enable_on_install=True)
out["install"] = sorted(r)
out["addon_enabled"] = "bl_ext.user_default.cvp_rs_blender" in bpy.context.preferences.addons
out["panel_registered"] = hasattr(bpy.types, "CVP_PT_panel")
import cvp_rs  # noqa: E402  (from the extension's wheels)

out["cvp_rs_file"] = cvp_rs.__file__


def op(fn, **kw):
    """Runs an operator; an ERROR report becomes ("error", message)."""
    try:
        return sorted(fn(**kw)), None
    except RuntimeError as e:
        return ["ERROR"], str(e).removeprefix("Error: ").strip()


def data_ids():
    kinds = ("objects", "meshes", "armatures", "actions", "materials", "images", "collections")
    return {k: sorted(d.name for d in getattr(bpy.data, k)) for k in kinds}


s = bpy.context.scene.cvp_rs
# The source through File → Import → glTF (as a user would), the target through the panel.
bpy.ops.import_scene.gltf(filepath=cfg["source"])
arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
src_mesh = next(o for o in bpy.data.objects if o.type == "MESH" and o.vertex_groups)
s.source, s.source_path = arm, cfg["source"]
out["import_target"] = op(bpy.ops.cvp_rs.import_target, filepath=cfg["target"])
tgt = s.target
out["source_mesh"], out["source_vertices"] = src_mesh.name, len(src_mesh.data.vertices)
out["target_vertices"] = len(tgt.data.vertices)
# Unapplied transforms after the import: nothing about the files' coordinates may change.
tgt.location = cfg["target_move"]
tgt.scale = (cfg["target_scale"],) * 3
bpy.context.view_layer.update()


def select(obj, vertex):
    sel = np.zeros(len(obj.data.vertices), dtype=bool)
    sel[vertex] = True
    obj.data.vertices.foreach_set("select", sel)


# Pairs by selecting one vertex on each mesh and pressing Add Pair.
for name, sv, tv in cfg["pick"]:
    select(src_mesh, sv)
    select(tgt, tv)
    res = op(bpy.ops.cvp_rs.add_pair, name=name)
    assert res == (["FINISHED"], None), (name, res)
out["added"] = [(p.name, p.source_object, p.source_vertex, p.target_vertex) for p in s.pairs]
# The rules: a vertex used twice is refused with one line.
select(src_mesh, cfg["pick"][0][1])
select(tgt, cfg["pick"][1][2])
out["duplicate"] = op(bpy.ops.cvp_rs.add_pair, name="again")
out["saved"] = op(bpy.ops.cvp_rs.save_features, filepath=cfg["saved"])

# Load the shared file: the list is replaced; markers where the viewport shows the vertices.
s.active = 0
out["loaded"] = op(bpy.ops.cvp_rs.load_features, filepath=cfg["features"])
out["pairs"] = [(p.name, p.source_object, p.source_vertex, p.target_vertex, p.added) for p in s.pairs]
from bl_ext.user_default.cvp_rs_blender import draw  # noqa: E402

arm.data.pose_position = "REST"
bpy.context.view_layer.update()
out["markers_rest"] = draw.marker_points(s)
arm.data.pose_position = "POSE"
bpy.context.view_layer.update()
out["target_world"] = [list(r) for r in tgt.matrix_world]

# Rename through the list (a used name gets a free one) and select/frame a pair.
first = s.pairs[0].name
s.pairs[1].name = first
out["renamed_to_used"] = s.pairs[1].name
s.active = 2
out["select"] = op(bpy.ops.cvp_rs.select_pair, frame=False)
out["selected"] = [
    [v.index for v in src_mesh.data.vertices if v.select],
    [v.index for v in tgt.data.vertices if v.select],
]
bpy.ops.cvp_rs.load_features(filepath=cfg["features"])

# Mirror: onto a side whose pair exists, refused; with that pair deleted, it comes back.
names = [p.name for p in s.pairs]
left = next(n for n in names if n.startswith("l_") and "r_" + n[2:] in names)
s.active = names.index(left)
out["mirror_taken"] = op(bpy.ops.cvp_rs.mirror_pair)
s.pairs.remove(names.index("r_" + left[2:]))
s.active = [p.name for p in s.pairs].index(left)
out["mirror"] = op(bpy.ops.cvp_rs.mirror_pair)
out["mirrored"] = [(p.name, p.source_object, p.source_vertex, p.target_vertex) for p in s.pairs][-1]
out["mirror_of"] = left
bpy.ops.cvp_rs.load_features(filepath=cfg["features"])

# Complete adds pairs with their reasons (drawn in the other style); Suggest starts from none.
out["complete"] = op(bpy.ops.cvp_rs.complete)
out["after_complete"] = [(p.name, p.added) for p in s.pairs]
out["markers_added"] = [m["added"] for m in draw.marker_points(s)]
out["clear_added"] = op(bpy.ops.cvp_rs.clear_added)
out["after_clear"] = [p.name for p in s.pairs]
s.pairs.clear()
out["suggest"] = op(bpy.ops.cvp_rs.suggest)
out["after_suggest"] = [(p.name, p.added) for p in s.pairs]
bpy.ops.cvp_rs.load_features(filepath=cfg["features"])

# Failures leave the scene as it was.
before = data_ids()
while len(s.pairs) > 3:
    s.pairs.remove(len(s.pairs) - 1)
out["too_few"] = op(bpy.ops.cvp_rs.transfer, background=False)
out["too_few_unchanged"] = data_ids() == before
bpy.ops.cvp_rs.load_features(filepath=cfg["features"])
empty = bpy.data.objects.new("NotAMesh", None)
bpy.context.scene.collection.objects.link(empty)
before = data_ids()
s.target = empty
out["not_mesh"] = op(bpy.ops.cvp_rs.transfer, background=False)
out["not_mesh_unchanged"] = data_ids() == before
s.target = tgt

# A result that fails while it is imported (a glTF without a rig) is removed again, whole.
from bl_ext.user_default.cvp_rs_blender import ops as addon_ops  # noqa: E402

static = os.path.join(os.path.dirname(cfg["saved"]), "static.glb")
bpy.ops.object.select_all(action="DESELECT")
tgt.select_set(True)
bpy.ops.export_scene.gltf(filepath=static, use_selection=True, export_animations=False)
before = data_ids()
try:
    addon_ops.build_result(bpy.context, static, {"target": tgt.name, "placement": np.eye(4)})
    out["bad_result"] = None
except Exception as e:  # noqa: BLE001
    out["bad_result"] = f"{type(e).__name__}: {e}"
out["bad_result_unchanged"] = data_ids() == before
out["bad_result_diff"] = {k: sorted(set(v) ^ set(before[k])) for k, v in data_ids().items() if v != before[k]}

# The transfer.
s.output_path = cfg["output"]
before = {o.name for o in bpy.data.objects}
before_actions = {a.name for a in bpy.data.actions}
out["transfer"] = op(bpy.ops.cvp_rs.transfer, background=False)
out["status"] = s.status
new = [o for o in bpy.data.objects if o.name not in before]
rarm = next((o for o in new if o.type == "ARMATURE"), None)
rmesh = next((o for o in new if o.type == "MESH" and o.vertex_groups), None)
out["result"] = {
    "objects": sorted(o.name for o in new),
    "target_hidden": tgt.hide_get(),
    "bones": sorted(b.name for b in rarm.data.bones) if rarm else [],
    "bone_parents": {b.name: b.parent.name if b.parent else None for b in rarm.data.bones} if rarm else {},
    "vertex_groups": sorted(g.name for g in rmesh.vertex_groups) if rmesh else [],
    "modifiers": [(m.type, m.object.name if m.object else None) for m in rmesh.modifiers] if rmesh else [],
    "parent": rmesh.parent.name if rmesh and rmesh.parent else None,
    "uv_layers": len(rmesh.data.uv_layers) if rmesh else 0,
    "materials": [m.name for m in rmesh.data.materials if m] if rmesh else [],
    "collection": [c.name for c in rmesh.users_collection] if rmesh else [],
    "actions": sorted(a.name for a in bpy.data.actions if a.name not in before_actions),
    "nla_tracks": len(rarm.animation_data.nla_tracks) if rarm and rarm.animation_data else 0,
}


def result_poses(rarm, rmesh, actions):
    """World vertices of the evaluated mesh at one key frame of every action (cfg["frames"]), then
    (the last entry, "clip" None) with no action: the file's default pose."""
    poses = []
    if not (rarm and rmesh):
        return poses
    scene = bpy.context.scene
    rarm.data.pose_position = "POSE"
    default = {
        pb.name: (pb.location.copy(), pb.rotation_quaternion.copy(), pb.scale.copy())
        for pb in rarm.pose.bones
    }
    clips = sorted(cfg["frames"], key=len, reverse=True)
    for action in actions:
        clip = next((c for c in clips if action.name.startswith(c)), None)
        if clip is None:
            continue
        frame = cfg["frames"][clip]
        for pb in rarm.pose.bones:
            pb.location, pb.rotation_quaternion, pb.scale = default[pb.name]
        rarm.animation_data_create()
        rarm.animation_data.action = action
        if hasattr(rarm.animation_data, "action_slot") and action.slots:
            rarm.animation_data.action_slot = action.slots[0]
        scene.frame_set(frame)
        ev = rmesh.evaluated_get(bpy.context.evaluated_depsgraph_get())
        co = [list(ev.matrix_world @ v.co) for v in ev.data.vertices]
        poses.append(
            {"action": action.name, "clip": clip, "frame": frame, "fps": scene.render.fps, "world": co}
        )
    # No action: the file's default pose (the importer leaves it on the pose bones).
    if rarm.animation_data is not None:
        rarm.animation_data.action = None
    for pb in rarm.pose.bones:
        pb.location, pb.rotation_quaternion, pb.scale = default[pb.name]
    bpy.context.view_layer.update()
    ev = rmesh.evaluated_get(bpy.context.evaluated_depsgraph_get())
    poses.append({"clip": None, "world": [list(ev.matrix_world @ v.co) for v in ev.data.vertices]})
    return poses


poses = result_poses(rarm, rmesh, [a for a in bpy.data.actions if a.name not in before_actions])
out["poses"], out["default_pose"] = poses[:-1], (poses[-1]["world"] if poses else [])

# The panel's Rest pose and Normalize pose reach the transfer (tests/test_blender_addon.py
# checks the files and how Blender poses them).
out["variants"] = {}
for key, rest, normalize in (("rest_source", "source", False), ("normalized", "target", True)):
    s.rest, s.normalize_pose, s.output_path = rest, normalize, cfg[f"output_{key}"]
    before = {o.name for o in bpy.data.objects}
    before_actions = {a.name for a in bpy.data.actions}
    res = op(bpy.ops.cvp_rs.transfer, background=False)
    new = [o for o in bpy.data.objects if o.name not in before]
    varm = next((o for o in new if o.type == "ARMATURE"), None)
    vmesh = next((o for o in new if o.type == "MESH" and o.vertex_groups), None)
    poses = result_poses(varm, vmesh, [a for a in bpy.data.actions if a.name not in before_actions])
    out["variants"][key] = {
        "transfer": res,
        "status": s.status,
        "poses": poses[:-1],
        "default_pose": poses[-1]["world"] if poses else [],
    }
s.rest, s.normalize_pose, s.output_path = "target", False, cfg["output"]
# The source as a .glb path only (no armature in the scene): raw file vertices, target markers.
s.target = tgt
s.source = None
out["pathonly_load"] = op(bpy.ops.cvp_rs.load_features, filepath=cfg["features"])
out["pathonly_pairs"] = [(p.source_object, p.source_vertex) for p in s.pairs]
out["pathonly_markers"] = [m["source"] is None and m["target"] is not None for m in draw.marker_points(s)]
out["pathonly_save"] = op(bpy.ops.cvp_rs.save_features, filepath=cfg["saved_pathonly"])

bpy.ops.preferences.addon_disable(module="bl_ext.user_default.cvp_rs_blender")
out["disabled_cleanly"] = not hasattr(bpy.types.Scene, "cvp_rs") and not hasattr(bpy.types, "CVP_PT_panel")
print("CVP-ADDON " + json.dumps(out, default=lambda x: list(x)))
