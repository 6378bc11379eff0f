"""The panel's properties and operators (bpy)."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

import bpy
import numpy as np
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)
from bpy_extras.io_utils import ExportHelper, ImportHelper

from . import core, draw, spaces
from .pairs import PairError, PairList

FILE_KEY = "cvp_file"  # custom property: the file an object was imported from
K_KEY = "cvp_file_from_local"  # custom property: 16 floats, the object's file-from-local matrix


# ---------------------------------------------------------------------------------------------
# Properties


def _rename(self, context) -> None:
    """A renamed pair keeps the rules: an empty or already used name is given a free one."""
    s = context.scene.cvp_rs
    others = [p.name for p in s.pairs if p.as_pointer() != self.as_pointer()]
    if not self.name.strip() or self.name in others:
        base = self.name.strip() or "pair"
        name, k = base, 2
        while name in others:
            name, k = f"{base}{k}", k + 1
        if name != self.name:
            self.name = name


class CVP_PairItem(bpy.types.PropertyGroup):
    name: StringProperty(name="Name", update=_rename)
    source_object: StringProperty(name="Source object")
    source_vertex: IntProperty(name="Source vertex", min=0)
    target_vertex: IntProperty(name="Target vertex", min=0)
    added: StringProperty(name="Added", description="Why the completion or the suggestion added it")


class CVP_Settings(bpy.types.PropertyGroup):
    source: PointerProperty(
        name="Source",
        type=bpy.types.Object,
        poll=lambda _s, o: o.type == "ARMATURE",
        description="The imported rigged character (its armature)",
    )
    source_path: StringProperty(
        name="Source .glb", subtype="FILE_PATH", description="The glTF the source was imported from"
    )
    target: PointerProperty(name="Target", type=bpy.types.Object, description="The mesh to rig")
    target_path: StringProperty(
        name="Target file",
        subtype="FILE_PATH",
        description="The file the target was imported from: saved pairs use its coordinates",
    )
    pairs: CollectionProperty(type=CVP_PairItem)
    active: IntProperty(name="Pair", default=0)
    show_markers: BoolProperty(name="Markers", default=True, description="Draw the pairs in the viewport")
    complete: BoolProperty(
        name="Complete pairs",
        default=True,
        description="Let the transfer add pairs where the skeleton needs them (cvp-rs --no-complete)",
    )
    max_influences: EnumProperty(name="Influences", items=[("4", "4", ""), ("8", "8", "")], default="4")
    rest: EnumProperty(
        name="Rest pose",
        items=[
            (
                "target",
                "Target as modelled",
                "With no action playing, the result stands as the target was modelled",
            ),
            (
                "source",
                "Source rest pose",
                "With no action playing, the result stands in the source's rest (T-/A-) pose; "
                "the actions play the same",
            ),
        ],
        default="target",
        description="The pose the result shows when no action plays (cvp-rs --rest)",
    )
    normalize_pose: BoolProperty(
        name="Normalize pose",
        default=False,
        description="Re-pose the target's vertices into the source's rest pose and use that as the "
        "rigged mesh, same weights and UVs (cvp-rs --normalize-pose)",
    )
    refine_pose: BoolProperty(
        name="Refine pose",
        default=False,
        description="For a target modelled in another pose than the source's: map it a second time "
        "re-posed into the source's rest pose (about twice the time; cvp-rs --refine-pose always)",
    )
    output_path: StringProperty(
        name="Also save .glb", subtype="FILE_PATH", description="Keep the transfer's glTF here (optional)"
    )
    hide_target: BoolProperty(
        name="Hide target", default=True, description="Hide the target after a transfer"
    )
    progress: FloatProperty(name="Progress", min=0.0, max=1.0, subtype="FACTOR")
    status: StringProperty(name="Status")
    running: BoolProperty(name="Running", default=False)


# ---------------------------------------------------------------------------------------------
# The scene's source and target as cvp_rs sees them


def settings(context=None):
    return (context or bpy.context).scene.cvp_rs


def _matrix(m) -> np.ndarray:
    return np.array([list(r) for r in m], dtype=np.float64)


def _mesh(obj):
    """The object's mesh data, with the edits of Edit Mode written into it."""
    if obj.mode == "EDIT":
        obj.update_from_editmode()
    return obj.data


def _vertices(mesh) -> np.ndarray:
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    return co.reshape(-1, 3).astype(np.float64)


def _selected(obj) -> np.ndarray:
    if obj.mode == "EDIT":
        obj.update_from_editmode()
    sel = np.zeros(len(obj.data.vertices), dtype=bool)
    obj.data.vertices.foreach_get("select", sel)
    return np.flatnonzero(sel)


def source_path(s) -> str:
    path = bpy.path.abspath(s.source_path) if s.source_path else ""
    if not path and s.source is not None:
        path = str(s.source.get(FILE_KEY, ""))
    if not path:
        raise core_error("ArgumentError", "source: set the source .glb (the file the character came from)")
    return path


def core_error(kind: str, msg: str):
    import cvp_rs

    return getattr(cvp_rs, kind)(msg)


def source_armature(s):
    if s.source is None:
        raise core_error("ArgumentError", "source: choose the imported character's armature")
    if s.source.type != "ARMATURE":
        raise core_error(
            "ArgumentError", f"source '{s.source.name}': not an armature (it is {s.source.type})"
        )
    return s.source


def source_meshes(arm) -> list:
    """The mesh objects the armature deforms (or that hang from it)."""
    out = []
    for o in bpy.data.objects:
        if o.type != "MESH":
            continue
        mods = [m for m in o.modifiers if m.type == "ARMATURE" and m.object == arm]
        if mods or o.parent == arm:
            out.append(o)
    return sorted(out, key=lambda o: o.name)


def target_object(s):
    t = s.target
    if t is None:
        raise core_error("ArgumentError", "target: choose the mesh object to rig")
    if t.type != "MESH":
        raise core_error("ArgumentError", f"target '{t.name}': not a mesh object (it is {t.type})")
    return t


def target_file_from_local(s, t) -> np.ndarray:
    """K of the target: recorded at import by the add-on, else as its importer leaves it."""
    if K_KEY in t:
        return np.array(list(t[K_KEY]), dtype=np.float64).reshape(4, 4)
    path = target_file(s, t)
    return spaces.file_from_local(_matrix(t.matrix_world), Path(path).suffix if path else ".obj")


def target_file(s, t) -> str:
    if s.target_path:
        return bpy.path.abspath(s.target_path)
    return str(t.get(FILE_KEY, ""))


def target_arrays(s, t) -> tuple[np.ndarray, np.ndarray]:
    """The target's vertices in its file's coordinates and its triangles, Blender's order."""
    me = _mesh(t)
    me.calc_loop_triangles()
    tri = np.empty(len(me.loop_triangles) * 3, dtype=np.int32)
    me.loop_triangles.foreach_get("vertices", tri)
    return spaces.transform(target_file_from_local(s, t), _vertices(me)), tri.reshape(-1, 3).astype(np.int64)


@contextlib.contextmanager
def _at_rest(arm):
    """The armature in its rest position for a moment: objects parented to bones (a robot's
    rigid parts) are then where the file has them, whatever frame the scene is at."""
    if arm is None or arm.data.pose_position == "REST":
        yield
        return
    arm.data.pose_position = "REST"
    bpy.context.view_layer.update()
    try:
        yield
    finally:
        arm.data.pose_position = "POSE"
        bpy.context.view_layer.update()


class Scene:
    """Everything the operators need from the scene, gathered in the main thread."""

    def __init__(self, context):
        s = self.settings = settings(context)
        # The source is its .glb; its armature in the scene is optional (without it, pairs keep
        # the file's raw source vertices and only the target's markers are drawn).
        self.arm = source_armature(s) if s.source is not None else None
        self.path = source_path(s)
        self.rig = core.load_rig(self.path)
        self.match = None
        self.meshes = []
        if self.arm is not None:
            heads = {b.name: tuple(b.head_local) for b in self.arm.data.bones}
            self.match = core.source_match(self.rig, heads)
            self.meshes = source_meshes(self.arm)
            if not self.meshes:
                raise core_error(
                    "ArgumentError", f"source '{self.arm.name}': no mesh object uses this armature"
                )
        self.target = target_object(s)
        self.k = target_file_from_local(s, self.target)
        self.target_positions, self.target_faces = target_arrays(s, self.target)
        self.target_mesh = core.target_mesh(self.target.name, self.target_positions, self.target_faces)

    @property
    def skin_vertices(self) -> np.ndarray:
        """The source's raw vertices in skin space, in the pose Blender shows at rest."""
        return self.match.pose.vertices if self.match is not None else core.source_poses(self.rig)[0].vertices

    def armature_points(self, obj_name: str, vertices) -> np.ndarray:
        o = bpy.data.objects.get(obj_name)
        if o is None:
            raise core_error("FeatureError", f"source object '{obj_name}' no longer exists")
        co = _vertices(_mesh(o))
        v = np.asarray(vertices, dtype=np.int64)
        if len(v) and v.max() >= len(co):
            raise core_error(
                "FeatureError", f"source object '{obj_name}': vertex {int(v.max())} out of range"
            )
        with _at_rest(self.arm):
            m = np.linalg.inv(_matrix(self.arm.matrix_world)) @ _matrix(o.matrix_world)
        return spaces.transform(m, co[v])

    def source_raw(self, pairs) -> np.ndarray:
        """Raw rig vertices of the pairs' source ends: matched from Blender's vertices, or kept as
        the file's raw vertex where the pair has no source object."""
        raw = np.zeros(len(pairs), dtype=np.int64)
        n = len(self.rig.positions)
        on_mesh = [i for i, p in enumerate(pairs) if p.source_object]
        for i, p in enumerate(pairs):
            if not p.source_object:
                if p.source_vertex >= n:
                    raise core_error(
                        "FeatureError", f"pair '{p.name}': source vertex {p.source_vertex} out of range ({n})"
                    )
                raw[i] = p.source_vertex
        if on_mesh:
            if self.match is None:
                raise core_error("ArgumentError", "source: choose the armature the pairs were marked on")
            pts = np.concatenate(
                [self.armature_points(pairs[i].source_object, [pairs[i].source_vertex]) for i in on_mesh]
            )
            raw[on_mesh] = core.raw_source_vertices(
                self.match, pts, [pairs[i].name for i in on_mesh], self.rig
            )
        return raw

    def blender_source_vertex(self, raw: np.ndarray) -> list[tuple[str, int]]:
        """Per raw rig vertex, the nearest Blender source vertex (object name, index); without an
        armature, ("", the raw vertex)."""
        if self.match is None:
            return [("", int(r)) for r in raw]
        want = self.match.armature_points(raw)
        best = [("", -1, np.inf)] * len(want)
        with _at_rest(self.arm):
            mats = {
                o.name: np.linalg.inv(_matrix(self.arm.matrix_world)) @ _matrix(o.matrix_world)
                for o in self.meshes
            }
        for o in self.meshes:
            m = mats[o.name]
            pts = spaces.transform(m, _vertices(_mesh(o)))
            if not len(pts):
                continue
            idx, dist = spaces.nearest(pts, want)
            best = [b if b[2] <= d else (o.name, int(i), float(d)) for b, i, d in zip(best, idx, dist)]
        return [(n, i) for n, i, _ in best]

    def check_target_vertices(self, pairs) -> None:
        n = len(self.target.data.vertices)
        for p in pairs:
            if p.target_vertex >= n:
                raise core_error(
                    "FeatureError",
                    f"pair '{p.name}': target vertex {p.target_vertex} out of range ({n} vertices)",
                )


def pair_list(s) -> PairList:
    pl = PairList()
    pl.pairs = [
        core.Pair(p.name, p.source_object, p.source_vertex, p.target_vertex, p.added) for p in s.pairs
    ]
    return pl


def store_pairs(s, pl: PairList) -> None:
    s.pairs.clear()
    for p in pl:
        item = s.pairs.add()
        item.source_object, item.source_vertex = p.source_object, p.source_vertex
        item.target_vertex, item.added = p.target_vertex, p.added
        item["name"] = p.name  # not through the update callback: the list is already checked
    s.active = min(s.active, max(len(pl) - 1, 0))
    draw.tag_redraw()


def _errors(op, fn):
    """Runs fn(); a cvp_rs error or a pair rule becomes one ERROR report and CANCELLED."""
    import cvp_rs

    try:
        return fn()
    except (cvp_rs.CvpError, PairError) as e:
        op.report({"ERROR"}, str(e))
        return {"CANCELLED"}


# ---------------------------------------------------------------------------------------------
# Import


def _new_objects(before: set) -> list:
    return [o for o in bpy.data.objects if o.as_pointer() not in before]


class CVP_OT_import_source(bpy.types.Operator, ImportHelper):
    """Import a rigged glTF character as the source"""

    bl_idname = "cvp_rs.import_source"
    bl_label = "Import Source"
    bl_options = {"REGISTER", "UNDO"}
    filter_glob: StringProperty(default="*.glb;*.gltf", options={"HIDDEN"})

    def execute(self, context):
        before = {o.as_pointer() for o in bpy.data.objects}
        bpy.ops.import_scene.gltf(filepath=self.filepath)
        new = _new_objects(before)
        arms = [o for o in new if o.type == "ARMATURE"]
        if not arms:
            self.report({"ERROR"}, f"{self.filepath}: no armature in the file (a source must be rigged)")
            return {"CANCELLED"}
        s = settings(context)
        s.source, s.source_path = arms[0], self.filepath
        arms[0][FILE_KEY] = self.filepath
        return {"FINISHED"}


TARGET_IMPORTERS = {
    ".obj": lambda p: bpy.ops.wm.obj_import(filepath=p),
    ".glb": lambda p: bpy.ops.import_scene.gltf(filepath=p),
    ".gltf": lambda p: bpy.ops.import_scene.gltf(filepath=p),
    ".ply": lambda p: bpy.ops.wm.ply_import(filepath=p),
    ".stl": lambda p: bpy.ops.wm.stl_import(filepath=p),
}


class CVP_OT_import_target(bpy.types.Operator, ImportHelper):
    """Import a static mesh (OBJ, glTF, PLY, STL) as the target, remembering its file's space"""

    bl_idname = "cvp_rs.import_target"
    bl_label = "Import Target"
    bl_options = {"REGISTER", "UNDO"}
    filter_glob: StringProperty(default="*.obj;*.glb;*.gltf;*.ply;*.stl", options={"HIDDEN"})

    def execute(self, context):
        suffix = Path(self.filepath).suffix.lower()
        if suffix not in TARGET_IMPORTERS:
            self.report({"ERROR"}, f"{self.filepath}: unsupported target format '{suffix}'")
            return {"CANCELLED"}
        before = {o.as_pointer() for o in bpy.data.objects}
        TARGET_IMPORTERS[suffix](self.filepath)
        meshes = [o for o in _new_objects(before) if o.type == "MESH"]
        if len(meshes) != 1:
            self.report(
                {"ERROR"}, f"{self.filepath}: expected one mesh object, the import made {len(meshes)}"
            )
            return {"CANCELLED"}
        t = meshes[0]
        t[FILE_KEY] = self.filepath
        t[K_KEY] = [float(x) for x in spaces.file_from_local(_matrix(t.matrix_world), suffix).ravel()]
        s = settings(context)
        s.target, s.target_path = t, self.filepath
        return {"FINISHED"}


# ---------------------------------------------------------------------------------------------
# Pairs


class CVP_OT_add_pair(bpy.types.Operator):
    """Add a pair from the one selected vertex on the source and the one on the target"""

    bl_idname = "cvp_rs.add_pair"
    bl_label = "Add Pair"
    bl_options = {"REGISTER", "UNDO"}
    name: StringProperty(name="Name", default="")

    def execute(self, context):
        s = settings(context)

        def run():
            arm, t = source_armature(s), target_object(s)
            picked = [(o.name, int(v)) for o in source_meshes(arm) for v in _selected(o)]
            if len(picked) != 1:
                raise PairError(
                    f"select exactly one source vertex (on '{arm.name}''s meshes); {len(picked)} selected"
                )
            tv = _selected(t)
            if len(tv) != 1:
                raise PairError(f"select exactly one vertex on the target '{t.name}'; {len(tv)} selected")
            pl = pair_list(s)
            p = pl.add(picked[0][0], picked[0][1], int(tv[0]), self.name)
            store_pairs(s, pl)
            s.active = len(pl) - 1
            self.report(
                {"INFO"},
                f"pair '{p.name}': source {p.source_object}[{p.source_vertex}], target [{p.target_vertex}]",
            )
            return {"FINISHED"}

        return _errors(self, run)


def _pick(context, event):
    """(object, vertex) under the mouse: the vertex of the hit face nearest to the hit point,
    on the mesh as the viewport shows it (posed), or None."""
    from bpy_extras import view3d_utils

    region, rv3d = context.region, context.region_data
    xy = (event.mouse_region_x, event.mouse_region_y)
    origin = view3d_utils.region_2d_to_origin_3d(region, rv3d, xy)
    direction = view3d_utils.region_2d_to_vector_3d(region, rv3d, xy)
    dg = context.evaluated_depsgraph_get()
    hit, loc, _n, face, obj, _m = context.scene.ray_cast(dg, origin, direction)
    if not hit or obj is None or obj.type != "MESH":
        return None
    ev = obj.evaluated_get(dg)
    me = ev.data
    if not (0 <= face < len(me.polygons)):
        return None
    verts = list(me.polygons[face].vertices)
    corners = [tuple(ev.matrix_world @ me.vertices[v].co) for v in verts]
    return obj.original, spaces.nearest_corner(corners, verts, tuple(loc))


class CVP_OT_pick_pair(bpy.types.Operator):
    """Click a point on the source and one on the target to add a pair (Esc / right click: stop)"""

    bl_idname = "cvp_rs.pick_pair"
    bl_label = "Pick Pair"
    bl_options = {"REGISTER", "UNDO"}

    def invoke(self, context, event):
        if context.area is None or context.area.type != "VIEW_3D":
            self.report({"ERROR"}, "pick pairs in a 3D viewport")
            return {"CANCELLED"}
        self._source = None
        self._target = None
        context.window_manager.modal_handler_add(self)
        context.workspace.status_text_set("cvp-rs: click the source, then the target (Esc: stop)")
        return {"RUNNING_MODAL"}

    def _stop(self, context, result):
        context.workspace.status_text_set(None)
        return result

    def modal(self, context, event):
        if event.type in {"ESC", "RIGHTMOUSE"} and event.value == "PRESS":
            return self._stop(context, {"FINISHED"})
        if event.type != "LEFTMOUSE" or event.value != "PRESS":
            return {"PASS_THROUGH"}
        s = settings(context)
        picked = _pick(context, event)
        if picked is None:
            return {"RUNNING_MODAL"}
        obj, v = picked
        if s.source is not None and obj in source_meshes(s.source):
            self._source = (obj.name, v)
        elif s.target is not None and obj == s.target:
            self._target = v
        else:
            self.report({"WARNING"}, f"'{obj.name}' is neither the source's mesh nor the target")
            return {"RUNNING_MODAL"}
        if self._source is not None and self._target is not None:
            pl = pair_list(s)
            try:
                p = pl.add(self._source[0], self._source[1], self._target)
            except PairError as e:
                self.report({"ERROR"}, str(e))
            else:
                store_pairs(s, pl)
                s.active = len(pl) - 1
                self.report({"INFO"}, f"pair '{p.name}' added")
            self._source = self._target = None
        draw.tag_redraw()
        return {"RUNNING_MODAL"}


class CVP_OT_remove_pair(bpy.types.Operator):
    """Delete the active pair"""

    bl_idname = "cvp_rs.remove_pair"
    bl_label = "Delete Pair"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        s = settings(context)
        if not (0 <= s.active < len(s.pairs)):
            return {"CANCELLED"}
        s.pairs.remove(s.active)
        s.active = min(s.active, max(len(s.pairs) - 1, 0))
        draw.tag_redraw()
        return {"FINISHED"}


class CVP_OT_clear_added(bpy.types.Operator):
    """Delete the pairs the suggestion or the completion added"""

    bl_idname = "cvp_rs.clear_added"
    bl_label = "Clear Added"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        s = settings(context)
        pl = pair_list(s)
        n = pl.clear_added()
        store_pairs(s, pl)
        self.report({"INFO"}, f"{n} added pairs deleted")
        return {"FINISHED"}


def _select_only(obj, vertex: int) -> None:
    me = obj.data
    if obj.mode == "EDIT":
        bpy.ops.object.mode_set(mode="OBJECT")
    sel = np.zeros(len(me.vertices), dtype=bool)
    if 0 <= vertex < len(sel):
        sel[vertex] = True
    me.vertices.foreach_set("select", sel)
    me.update()


class CVP_OT_select_pair(bpy.types.Operator):
    """Select the active pair's two vertices (and frame them in the viewport)"""

    bl_idname = "cvp_rs.select_pair"
    bl_label = "Select Pair"
    bl_options = {"REGISTER", "UNDO"}
    frame: BoolProperty(name="Frame", default=True)

    def execute(self, context):
        s = settings(context)
        if not (0 <= s.active < len(s.pairs)):
            return {"CANCELLED"}
        p = s.pairs[s.active]
        src = bpy.data.objects.get(p.source_object)
        for o, v in ((src, p.source_vertex), (s.target, p.target_vertex)):
            if o is not None and o.type == "MESH":
                _select_only(o, v)
        if self.frame and context.area is not None and context.area.type == "VIEW_3D":
            pts = [q for q in draw.marker_points(s) if q["name"] == p.name]
            if pts:
                view = context.space_data.region_3d
                view.view_location = pts[0]["target"]
        return {"FINISHED"}


class CVP_OT_mirror_pair(bpy.types.Operator):
    """Add the active pair's mirror image (across each mesh's left-right middle plane)"""

    bl_idname = "cvp_rs.mirror_pair"
    bl_label = "Mirror Pair"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        s = settings(context)

        def run():
            if not (0 <= s.active < len(s.pairs)):
                raise PairError("no pair to mirror: select one in the list")
            sc = Scene(context)
            p = s.pairs[s.active]
            # Source: across the plane x = middle of the rig in skin space (glTF characters are
            # left-right symmetric across x); target: across its file's x middle likewise.
            raw = sc.source_raw([p])
            skin = sc.skin_vertices
            mid = 0.5 * (skin[:, 0].min() + skin[:, 0].max())
            q = skin[raw[0]].copy()
            q[0] = 2 * mid - q[0]
            raw_m = spaces.nearest(skin, q[None])[0]
            ((obj, sv),) = sc.blender_source_vertex(raw_m)
            tp = sc.target_positions
            mid_t = 0.5 * (tp[:, 0].min() + tp[:, 0].max())
            qt = tp[p.target_vertex].copy()
            qt[0] = 2 * mid_t - qt[0]
            tv = int(spaces.nearest(tp, qt[None])[0][0])
            pl = pair_list(s)
            from .pairs import mirror_name

            new = pl.add(obj, sv, tv, pl.free_name(mirror_name(p.name)))
            store_pairs(s, pl)
            s.active = len(pl) - 1
            self.report({"INFO"}, f"pair '{new.name}' added")
            return {"FINISHED"}

        return _errors(self, run)


def _add_auto(op, context, kind: str):
    s = settings(context)

    def run():
        sc = Scene(context)
        pl = pair_list(s)
        doc = core.index_document(list(pl), sc.source_raw(list(pl))) if len(pl) else None
        new, notes = core.auto_pairs(kind, sc.rig, sc.target_mesh, doc)
        blender = sc.blender_source_vertex(np.array([n[1] for n in new], dtype=np.int64)) if new else []
        for (name, _raw, tv, why), (obj, sv) in zip(new, blender):
            pl.add(obj, sv, tv, pl.free_name(name), why)
        store_pairs(s, pl)
        for n in notes:
            op.report({"WARNING"}, n)
        op.report({"INFO"}, f"{kind}: {len(new)} pairs added")
        return {"FINISHED"}

    return _errors(op, run)


class CVP_OT_suggest(bpy.types.Operator):
    """Find pairs automatically (standing bipeds and quadrupeds; cvp-rs features suggest)"""

    bl_idname = "cvp_rs.suggest"
    bl_label = "Suggest"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        return _add_auto(self, context, "suggest")


class CVP_OT_complete(bpy.types.Operator):
    """Add the pairs the source's skeleton needs (cvp-rs features complete)"""

    bl_idname = "cvp_rs.complete"
    bl_label = "Complete"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        return _add_auto(self, context, "complete")


# ---------------------------------------------------------------------------------------------
# Feature files


class CVP_OT_save_features(bpy.types.Operator, ExportHelper):
    """Save the pairs as a cvp-features/1 file in the files' own coordinates"""

    bl_idname = "cvp_rs.save_features"
    bl_label = "Save Pairs"
    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={"HIDDEN"})

    def execute(self, context):
        s = settings(context)

        def run():
            sc = Scene(context)
            pl = list(pair_list(s))
            sc.check_target_vertices(pl)
            tfile = target_file(s, sc.target)
            doc = core.file_document(
                pl,
                sc.rig,
                sc.source_raw(pl),
                sc.target_positions,
                os.path.basename(sc.path),
                os.path.basename(tfile) if tfile else sc.target.name,
                "the file's own coordinates"
                if tfile
                else f"object '{sc.target.name}' in Y-up world coordinates",
            )
            core.write_document(doc, self.filepath)
            self.report({"INFO"}, f"{self.filepath}: {len(pl)} pairs saved")
            return {"FINISHED"}

        return _errors(self, run)


class CVP_OT_load_features(bpy.types.Operator, ImportHelper):
    """Load a cvp-features/1 file: its pairs replace the list"""

    bl_idname = "cvp_rs.load_features"
    bl_label = "Load Pairs"
    filter_glob: StringProperty(default="*.json", options={"HIDDEN"})

    def execute(self, context):
        s = settings(context)

        def run():
            sc = Scene(context)
            fp = core.read_document(self.filepath, sc.rig, sc.target_mesh)
            blender = sc.blender_source_vertex(np.asarray(fp.source_vertex, dtype=np.int64))
            pl = PairList()
            added = fp.added or ("",) * len(fp)
            for i, name in enumerate(fp.names):
                pl.add(blender[i][0], blender[i][1], int(fp.target_vertex[i]), name, added[i])
            store_pairs(s, pl)
            self.report({"INFO"}, f"{self.filepath}: {len(pl)} pairs loaded")
            return {"FINISHED"}

        return _errors(self, run)


# ---------------------------------------------------------------------------------------------
# Transfer

_running: list[core.TransferJob] = []  # the transfer in progress (one at a time)


def transfer_inputs(context, output: str) -> tuple[core.TransferInputs, dict]:
    s = settings(context)
    sc = Scene(context)
    pl = list(pair_list(s))
    sc.check_target_vertices(pl)
    doc = core.index_document(pl, sc.source_raw(pl))
    inputs = core.TransferInputs(
        source_path=sc.path,
        target_name=sc.target.name,
        target_positions=sc.target_positions,
        target_faces=sc.target_faces,
        document=doc,
        output=output,
        complete=s.complete,
        max_influences=int(s.max_influences),
        rest=s.rest,
        normalize_pose=s.normalize_pose,
        refine_pose=s.refine_pose,
    )
    place = spaces.result_placement(_matrix(sc.target.matrix_world), sc.k)
    return inputs, {"target": sc.target.name, "placement": place}


_ID_TYPES = (
    "objects", "meshes", "armatures", "actions", "materials", "images", "collections", "textures",
    "node_groups", "cameras", "lights",
)  # fmt: skip


def _snapshot() -> dict[str, set[int]]:
    return {k: {d.as_pointer() for d in getattr(bpy.data, k)} for k in _ID_TYPES}


def _remove_new(before: dict[str, set[int]]) -> None:
    """Removes every datablock created since `before` (nothing half-created stays)."""
    for k in _ID_TYPES:
        coll = getattr(bpy.data, k)
        for d in [d for d in coll if d.as_pointer() not in before[k]]:
            coll.remove(d)


def build_result(context, glb: str, meta: dict) -> list:
    """Imports the transfer's glTF, names and places the result; all or nothing."""
    s = settings(context)
    target = bpy.data.objects.get(meta["target"])
    if target is None:
        raise core_error("ArgumentError", f"target '{meta['target']}' was deleted during the transfer")
    if context.object is not None and context.object.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    before = _snapshot()
    try:
        bpy.ops.import_scene.gltf(filepath=glb)
        new = _new_objects(before["objects"])
        arms = [o for o in new if o.type == "ARMATURE"]
        skinned = [o for o in new if o.type == "MESH" and o.vertex_groups]
        if len(arms) != 1 or len(skinned) != 1:
            raise core_error(
                "InternalError",
                f"{glb}: the import made {len(arms)} armatures, {len(skinned)} skinned meshes",
            )
        arm, mesh = arms[0], skinned[0]
        stand_in_default_pose(context, arm, glb)
        coll = bpy.data.collections.new(f"cvp-rs {target.name}")
        context.scene.collection.children.link(coll)
        for o in new:
            for c in list(o.users_collection):
                c.objects.unlink(o)
            coll.objects.link(o)
        from mathutils import Matrix

        x = Matrix([list(r) for r in meta["placement"]])
        for o in new:
            if o.parent is None:
                o.matrix_world = x @ o.matrix_world
        arm.name, arm.data.name = f"{target.name}_rig", f"{target.name}_rig"
        mesh.name = f"{target.name}_rigged"
        for a in bpy.data.actions:
            if a.as_pointer() not in before["actions"]:
                a.use_fake_user = True
        if s.hide_target:
            target.hide_set(True)
        return [arm, mesh]
    except BaseException:
        _remove_new(before)
        raise


def stand_in_default_pose(context, arm, glb: str) -> None:
    """The result with no action active, its bones in the file's default pose (the panel's Rest
    pose; the importer leaves the first action playing). The actions stay in their NLA tracks."""
    if arm.animation_data is not None:
        arm.animation_data.action = None
    import cvp_rs
    from mathutils import Matrix

    rest = {b.name: _matrix(b.matrix_local) for b in arm.data.bones}
    # Not cached: a temporary file. Before the result is placed (the importer's world matrix).
    mats = core.default_pose_matrices(cvp_rs.load_rig(glb), rest, _matrix(arm.matrix_world))

    def depth(b) -> int:
        return 0 if b.parent is None else 1 + depth(b.parent)

    # A pose bone's matrix is set against its parent's evaluated pose: one level at a time.
    by_depth: dict[int, list] = {}
    for pb in arm.pose.bones:
        by_depth.setdefault(depth(pb.bone), []).append(pb)
    for level in sorted(by_depth):
        for pb in by_depth[level]:
            if pb.name in mats:
                pb.matrix = Matrix([list(r) for r in mats[pb.name]])
        context.view_layer.update()


def _report_status(context, text: str | None) -> None:
    ws = getattr(context, "workspace", None)
    if ws is not None:
        ws.status_text_set(text)


class CVP_OT_transfer(bpy.types.Operator):
    """Rig and animate the target with the source's skeleton, weights, UVs and clips"""

    bl_idname = "cvp_rs.transfer"
    bl_label = "Transfer"
    bl_options = {"REGISTER"}
    background: BoolProperty(
        name="In the background",
        default=True,
        description="Run in a worker thread and keep the scene usable (needs a window)",
    )

    _timer = None
    _job: core.TransferJob | None = None
    _meta: dict | None = None
    _tmp: str = ""

    def _prepare(self, context) -> bool:
        s = settings(context)
        out = bpy.path.abspath(s.output_path) if s.output_path else ""
        if out:
            self._tmp = ""
            glb = out
        else:
            fd, self._tmp = tempfile.mkstemp(prefix="cvp-rs-", suffix=".glb")
            os.close(fd)
            os.unlink(self._tmp)  # Transfer.save writes it atomically
            glb = self._tmp
        inputs, self._meta = transfer_inputs(context, glb)
        self._job = core.TransferJob(inputs).start()
        _running[:] = [self._job]
        s.running, s.progress, s.status = True, 0.0, "transfer: starting"
        return True

    def _finish(self, context):
        s = settings(context)
        job = self._job
        assert job is not None
        s.running, s.progress = False, 1.0
        _report_status(context, None)
        try:
            if job.error is not None:
                s.status = job.error
                self.report({"ERROR"}, job.error)
                return {"CANCELLED"}
            import cvp_rs

            try:
                arm, mesh = build_result(context, job.inputs.output, self._meta or {})
            except Exception as e:  # the import failed: build_result removed what it made
                msg = str(e) if isinstance(e, cvp_rs.CvpError) else f"internal error: {type(e).__name__}: {e}"
                s.status = msg
                self.report({"ERROR"}, msg)
                return {"CANCELLED"}
            for w in (job.report or {}).get("warnings", []):
                self.report({"WARNING"}, w)
            line, notes = core.rest_pose_messages(job.report)
            for n in notes:
                self.report({"WARNING"}, n)
            if line:
                self.report({"INFO"}, line)
            s.status = f"transfer: {arm.name} and {mesh.name}"
            self.report({"INFO"}, s.status)
            return {"FINISHED"}
        finally:
            if self._tmp and os.path.exists(self._tmp):
                os.unlink(self._tmp)

    def execute(self, context):
        import cvp_rs

        if _running and _running[0].thread is not None and _running[0].thread.is_alive():
            self.report({"ERROR"}, "a transfer is already running")
            return {"CANCELLED"}
        try:
            self._prepare(context)
        except (cvp_rs.CvpError, PairError) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        if not self.background or context.window is None:
            assert self._job is not None
            self._job.wait()
            return self._finish(context)
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.25, window=context.window)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        job = self._job
        assert job is not None
        s = settings(context)
        s.progress, s.status = core.progress(list(job.messages))
        _report_status(context, f"cvp-rs {s.status} ({100 * s.progress:.0f} %)")
        for area in context.screen.areas if context.screen else []:
            area.tag_redraw()
        if not job.done:
            return {"PASS_THROUGH"}
        context.window_manager.event_timer_remove(self._timer)
        return self._finish(context)


classes = (
    CVP_PairItem,
    CVP_Settings,
    CVP_OT_import_source,
    CVP_OT_import_target,
    CVP_OT_add_pair,
    CVP_OT_pick_pair,
    CVP_OT_remove_pair,
    CVP_OT_clear_added,
    CVP_OT_select_pair,
    CVP_OT_mirror_pair,
    CVP_OT_suggest,
    CVP_OT_complete,
    CVP_OT_save_features,
    CVP_OT_load_features,
    CVP_OT_transfer,
)
_keymaps: list = []


def register() -> None:
    for c in classes:
        bpy.utils.register_class(c)
    bpy.types.Scene.cvp_rs = PointerProperty(type=CVP_Settings)
    draw.register()
    kc = bpy.context.window_manager.keyconfigs.addon if bpy.context.window_manager else None
    if kc is not None:
        for km_name in ("Mesh", "Object Mode"):
            km = kc.keymaps.new(name=km_name, space_type="EMPTY")
            kmi = km.keymap_items.new(CVP_OT_add_pair.bl_idname, "P", "PRESS", ctrl=True, alt=True)
            _keymaps.append((km, kmi))


def unregister() -> None:
    for km, kmi in _keymaps:
        km.keymap_items.remove(kmi)
    _keymaps.clear()
    draw.unregister()
    del bpy.types.Scene.cvp_rs
    for c in reversed(classes):
        bpy.utils.unregister_class(c)
