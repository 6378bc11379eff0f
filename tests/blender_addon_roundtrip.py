"""Run by Blender's Python (bpy==5.0.1) for tests/test_blender_addon.py: for each shared source,
target and feature file, imports both with the panel, loads the file and saves it again, then
prints what it found as one JSON line. Usage: python blender_addon_roundtrip.py CONFIG.json"""

import json
import os
import sys

with open(sys.argv[1]) as fh:
    cfg = json.load(fh)
os.environ["BLENDER_USER_RESOURCES"] = cfg["user_dir"]

import bpy  # noqa: E402

bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.extensions.package_install_files(filepath=cfg["zip"], repo="user_default", enable_on_install=True)
out = []
for case in cfg["cases"]:
    for kind in ("objects", "meshes", "armatures", "actions", "materials", "images"):
        coll = getattr(bpy.data, kind)
        for d in list(coll):
            coll.remove(d)
    s = bpy.context.scene.cvp_rs
    s.pairs.clear()
    res = {"name": case["name"]}
    try:
        if case.get("gltf_options"):  # File → Import → glTF with other options
            bpy.ops.import_scene.gltf(filepath=case["source"], **case["gltf_options"])
            s.source = next(o for o in bpy.data.objects if o.type == "ARMATURE")
            s.source_path = case["source"]
        else:
            bpy.ops.cvp_rs.import_source(filepath=case["source"])
        bpy.ops.cvp_rs.import_target(filepath=case["target"])
        s.target.rotation_euler = (0.3, 0.0, 1.0)  # unapplied: the files' spaces must not care
        bpy.context.scene.frame_set(7)  # the source posed by its first clip
        bpy.ops.cvp_rs.load_features(filepath=case["features"])
        res["pairs"] = [(p.name, p.source_object, p.source_vertex, p.target_vertex) for p in s.pairs]
        bpy.ops.cvp_rs.save_features(filepath=case["saved"])
        res["ok"] = True
    except RuntimeError as e:
        res["ok"], res["error"] = False, str(e)
    out.append(res)
print("CVP-ROUNDTRIP " + json.dumps(out))
