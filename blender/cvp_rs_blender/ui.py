"""The sidebar panel: View3D → N → cvp-rs."""

from __future__ import annotations

import bpy


class CVP_UL_pairs(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        row = layout.row(align=True)
        row.label(text=f"{index + 1}", icon="DOT" if item.added else "DECORATE_KEYFRAME")
        row.prop(item, "name", text="", emboss=False)
        row.label(text=f"{item.source_vertex} → {item.target_vertex}")


class CVP_PT_panel(bpy.types.Panel):
    bl_label = "cvp-rs"
    bl_idname = "CVP_PT_panel"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "cvp-rs"

    def draw(self, context):
        s = context.scene.cvp_rs
        lay = self.layout
        box = lay.box()
        box.label(text="Source (rigged)", icon="ARMATURE_DATA")
        box.prop(s, "source", text="")
        row = box.row(align=True)
        row.prop(s, "source_path", text="")
        row.operator("cvp_rs.import_source", text="", icon="IMPORT")
        box.label(text="Target (mesh)", icon="MESH_DATA")
        box.prop(s, "target", text="")
        row = box.row(align=True)
        row.prop(s, "target_path", text="")
        row.operator("cvp_rs.import_target", text="", icon="IMPORT")

        box = lay.box()
        box.label(text=f"Pairs ({len(s.pairs)})", icon="STICKY_UVS_LOC")
        row = box.row()
        row.template_list("CVP_UL_pairs", "", s, "pairs", s, "active", rows=6)
        col = row.column(align=True)
        col.operator("cvp_rs.add_pair", text="", icon="ADD")
        col.operator("cvp_rs.remove_pair", text="", icon="REMOVE")
        col.separator()
        col.operator("cvp_rs.select_pair", text="", icon="RESTRICT_SELECT_OFF")
        col.operator("cvp_rs.mirror_pair", text="", icon="MOD_MIRROR")
        row = box.row(align=True)
        row.operator("cvp_rs.add_pair", text="Add Pair (Ctrl Alt P)")
        row.operator("cvp_rs.pick_pair", text="Pick", icon="EYEDROPPER")
        row = box.row(align=True)
        row.operator("cvp_rs.suggest")
        row.operator("cvp_rs.complete")
        row.operator("cvp_rs.clear_added", text="", icon="TRASH")
        row = box.row(align=True)
        row.operator("cvp_rs.load_features", text="Load", icon="FILEBROWSER")
        row.operator("cvp_rs.save_features", text="Save", icon="FILE_TICK")
        box.prop(s, "show_markers")

        box = lay.box()
        box.label(text="Transfer", icon="OUTLINER_OB_ARMATURE")
        row = box.row()
        row.prop(s, "complete")
        row.prop(s, "max_influences", text="")
        row = box.row()
        row.active = not s.normalize_pose  # normalized: bind and default pose are the source's rest
        row.prop(s, "rest")
        row = box.row()
        row.prop(s, "normalize_pose")
        row.prop(s, "refine_pose")
        box.prop(s, "output_path")
        box.prop(s, "hide_target")
        if s.running:
            box.prop(s, "progress", text=s.status[:60] or "running", slider=True)
        else:
            box.operator("cvp_rs.transfer", icon="PLAY")
            if s.status:
                box.label(text=s.status[:80])


classes = (CVP_UL_pairs, CVP_PT_panel)


def register() -> None:
    for c in classes:
        bpy.utils.register_class(c)


def unregister() -> None:
    for c in reversed(classes):
        bpy.utils.unregister_class(c)
