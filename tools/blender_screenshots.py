"""Renders the pictures of docs/blender.md headless through bpy (Cycles on the CPU: no display,
no GPU). Run with Blender's Python (bpy==5.0.1) and a built extension zip:

    python blender/build.py -o dist
    .venv-bpy/bin/python tools/blender_screenshots.py dist/cvp_rs_blender-0.1.0.zip docs/images

It installs the zip into a temporary Blender user folder, imports the Fox and the static Husky
with the panel's operators, loads the shared feature file, completes it, transfers, and renders:
``blender_pairs.png`` (the pairs as numbered markers, given white, added orange) and
``blender_result.png`` (the rigged Husky and the Fox at one frame of the walk).
"""

import math
import os
import sys
import tempfile
from pathlib import Path

zip_path, out_dir = Path(sys.argv[1]).resolve(), Path(sys.argv[2]).resolve()
os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp(prefix="cvp-blender-user-")
ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"

import bpy  # noqa: E402
from mathutils import Vector  # noqa: E402

bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.extensions.package_install_files(filepath=str(zip_path), repo="user_default", enable_on_install=True)
from bl_ext.user_default.cvp_rs_blender import draw  # noqa: E402

scene = bpy.context.scene
s = scene.cvp_rs
bpy.ops.cvp_rs.import_source(filepath=str(DATA / "sources" / "Fox.glb"))
bpy.ops.cvp_rs.import_target(filepath=str(DATA / "targets" / "Quaternius_Husky_static.obj"))
for o in list(bpy.data.objects):
    if o.name.startswith("Icosphere"):  # a helper mesh of the Fox file
        bpy.data.objects.remove(o)
fox = next(o for o in bpy.data.objects if o.type == "MESH" and o.vertex_groups)
husky = s.target
# Unapplied transforms on the target: the Husky's OBJ is Z-up (the importer turned it onto its
# nose), so it is turned back, scaled from a few cm to the Fox's size and put behind the Fox.
fox_size = max(fox.dimensions)
husky.rotation_euler = (0.0, 0.0, 0.0)
husky.scale = (fox_size / max(husky.dimensions),) * 3
husky.location = (0.0, 0.0, 0.0)
bpy.context.view_layer.update()
lo = min((husky.matrix_world @ v.co).z for v in husky.data.vertices)
husky.location = (0.0, 1.3 * fox_size, -lo)
s.active = -1
bpy.ops.cvp_rs.load_features(filepath=str(DATA / "features" / "Fox__Quaternius_Husky_static.json"))
bpy.ops.cvp_rs.complete()
if fox.parent is not None and fox.parent.animation_data:
    fox.parent.animation_data.action = None
for pb in s.source.pose.bones:
    pb.location, pb.scale = (0, 0, 0), (1, 1, 1)
    pb.rotation_quaternion = (1, 0, 0, 0)
bpy.context.view_layer.update()


def material(name, color, emission=0.0):
    m = bpy.data.materials.new(name)
    m.use_nodes = True
    bsdf = m.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (*color, 1.0)
    if emission:
        bsdf.inputs["Emission Color"].default_value = (*color, 1.0)
        bsdf.inputs["Emission Strength"].default_value = emission
    return m


GIVEN = material("given", (0.95, 0.95, 0.95), 2.0)
ADDED = material("added", (1.0, 0.45, 0.05), 2.0)
LABEL = material("label", (0.02, 0.02, 0.02))
markers = bpy.data.collections.new("markers")
scene.collection.children.link(markers)


def marker(pos, number, added, size):
    bpy.ops.mesh.primitive_uv_sphere_add(radius=size * (0.6 if added else 1.0), location=pos, segments=16)
    ball = bpy.context.object
    ball.data.materials.append(ADDED if added else GIVEN)
    bpy.ops.object.text_add(location=Vector(pos) + Vector((size * 2.0, size * 0.8, size * 1.0)))
    txt = bpy.context.object
    txt.data.body = str(number)
    txt.data.size = size * 3.0
    txt.rotation_euler = (math.pi / 2, 0, math.pi / 2 + 0.26)
    txt.data.materials.append(LABEL)
    for o in (ball, txt):
        for c in list(o.users_collection):
            c.objects.unlink(o)
        markers.objects.link(o)


def camera_and_light():
    objs = [o for o in bpy.data.objects if o.type == "MESH" and o.visible_get()]
    pts = [o.matrix_world @ Vector(c) for o in objs for c in o.bound_box]
    lo = Vector([min(p[i] for p in pts) for i in range(3)])
    hi = Vector([max(p[i] for p in pts) for i in range(3)])
    mid, size = (lo + hi) / 2, max(hi - lo)
    if os.environ.get("CVP_SHOTS_FAST"):
        for o in objs:
            print(
                "bbox",
                o.name,
                [tuple(round(x, 3) for x in o.matrix_world @ Vector(c)) for c in o.bound_box][::7],
            )
    cam = bpy.data.objects.get("cam") or bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    if cam.name not in scene.collection.objects:
        scene.collection.objects.link(cam)
    cam.data.type, cam.data.ortho_scale = "ORTHO", 1.15 * max(hi.y - lo.y, hi.z - lo.z, hi.x - lo.x)
    view = Vector((3.0, -0.8, 0.6))  # from the characters' left, a little in front and above
    cam.location = mid + size * view
    cam.rotation_euler = (-view).to_track_quat("-Z", "Y").to_euler()
    scene.camera = cam
    if "sun" not in bpy.data.objects:
        sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
        sun.data.energy = 3.0
        sun.rotation_euler = (0.8, 0.2, -0.6)
        scene.collection.objects.link(sun)


def render(name):
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    fast = os.environ.get("CVP_SHOTS_FAST")  # a quick look at the framing
    scene.cycles.samples = 1 if fast else 24
    scene.cycles.use_denoising = False
    scene.render.resolution_x, scene.render.resolution_y = (240, 112) if fast else (1200, 560)
    scene.render.film_transparent = False
    world = scene.world or bpy.data.worlds.new("world")
    scene.world = world
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.55, 0.6, 0.68, 1.0)
    camera_and_light()
    scene.render.filepath = str(out_dir / name)
    bpy.ops.render.render(write_still=True)
    print("wrote", scene.render.filepath)


size = 0.012 * fox_size
for m in draw.marker_points(s):
    for key in ("source", "target"):
        if m[key] is not None:
            marker(m[key], m["number"], m["added"], size)
render("blender_pairs.png")


class Recorder:
    """A stand-in for bpy's UILayout that records what the panel's draw() asks for."""

    def __init__(self, kind="column"):
        self.kind, self.children, self.leaf = kind, [], None

    def _child(self, kind):
        c = Recorder(kind)
        self.children.append(c)
        return c

    def box(self):
        return self._child("box")

    def row(self, align=False):
        return self._child("row")

    def column(self, align=False):
        return self._child("column")

    def separator(self, **_kw):
        self._child("sep")

    def _leaf(self, kind, **kw):
        c = self._child(kind)
        c.leaf = kw

    def label(self, text="", icon="NONE"):
        self._leaf("label", text=text)

    def prop(self, data, attr, text=None, **_kw):
        p = data.bl_rna.properties[attr]
        v = getattr(data, attr)
        value = v.name if hasattr(v, "name") else v
        self._leaf("prop", text=p.name if text is None else text, value=value, type=p.type)

    def operator(self, idname, text=None, icon="NONE"):
        mod, name = idname.split(".")
        op = getattr(getattr(bpy.ops, mod), name)
        self._leaf("operator", text=op.get_rna_type().name if text is None else text, icon=icon)

    def template_list(self, _type, _id, data, prop, active_data, active_prop, rows=5):
        items = [
            {
                "text": f"{i + 1}  {p.name}",
                "right": f"{p.source_vertex} → {p.target_vertex}",
                "added": bool(p.added),
            }
            for i, p in enumerate(getattr(data, prop))
        ]
        self._leaf("list", items=items, active=getattr(active_data, active_prop), rows=rows)

    def tree(self):
        return {"kind": self.kind, "leaf": self.leaf, "children": [c.tree() for c in self.children]}


class _Panel:
    layout = Recorder()


import json  # noqa: E402

s.active = 2
bpy.types.CVP_PT_panel.draw(_Panel, bpy.context)
(out_dir / "blender_panel.json").write_text(json.dumps(_Panel.layout.tree(), default=str))

markers.hide_render = True
s.output_path = ""
bpy.ops.cvp_rs.transfer(background=False)
rig = next(o for o in bpy.data.objects if o.name.endswith("_rig"))
for o in list(bpy.data.objects):
    if o.name.startswith("Icosphere"):  # the Fox's helper mesh, carried into the result
        bpy.data.objects.remove(o)
for arm in (rig, s.source):
    # The importer stashes each clip in an NLA track named after it.
    walk = next(st.action for t in arm.animation_data.nla_tracks for st in t.strips if t.name == "Walk")
    arm.animation_data.action = walk
    if hasattr(arm.animation_data, "action_slot") and walk.slots:
        arm.animation_data.action_slot = walk.slots[0]
scene.frame_set(8)
render("blender_result.png")
