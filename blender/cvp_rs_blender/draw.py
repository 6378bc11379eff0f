"""Numbered markers on both meshes in the viewport (gpu + blf): given pairs white, added orange."""

from __future__ import annotations

import bpy
import numpy as np

GIVEN = (1.0, 1.0, 1.0, 1.0)
ADDED = (1.0, 0.55, 0.1, 1.0)
ACTIVE = (0.2, 0.9, 1.0, 1.0)

_handles: list = []


def _evaluated_world(obj, vertex: int, depsgraph) -> tuple[float, float, float] | None:
    """A vertex where the viewport shows it: the evaluated (posed, deformed) mesh, world space."""
    if obj is None or obj.type != "MESH":
        return None
    ev = obj.evaluated_get(depsgraph) if depsgraph is not None else obj
    me = ev.data
    if not (0 <= vertex < len(me.vertices)):
        return None
    return tuple(ev.matrix_world @ me.vertices[vertex].co)


def marker_points(s, depsgraph=None) -> list[dict]:
    """Per pair: its number (1-based), name, whether it was added, and the world positions of
    its source and target vertices (None for a vertex that is gone)."""
    if depsgraph is None:
        depsgraph = bpy.context.evaluated_depsgraph_get()
    out = []
    for i, p in enumerate(s.pairs):
        out.append(
            {
                "number": i + 1,
                "name": p.name,
                "added": bool(p.added),
                "active": i == s.active,
                "source": _evaluated_world(bpy.data.objects.get(p.source_object), p.source_vertex, depsgraph),
                "target": _evaluated_world(s.target, p.target_vertex, depsgraph),
            }
        )
    return out


def _draw_points() -> None:
    import gpu
    from gpu_extras.batch import batch_for_shader

    s = bpy.context.scene.cvp_rs
    if not s.show_markers or not len(s.pairs):
        return
    shader = gpu.shader.from_builtin("POINT_UNIFORM_COLOR")
    gpu.state.point_size_set(9.0)
    gpu.state.depth_test_set("NONE")
    groups: dict[tuple, list] = {}
    for m in marker_points(s):
        color = ACTIVE if m["active"] else ADDED if m["added"] else GIVEN
        size = 7.0 if m["added"] else 11.0
        for key in ("source", "target"):
            if m[key] is not None:
                groups.setdefault((color, size), []).append(m[key])
    for (color, size), pts in groups.items():
        gpu.state.point_size_set(size)
        batch = batch_for_shader(shader, "POINTS", {"pos": np.asarray(pts, dtype=np.float32)})
        shader.uniform_float("color", color)
        batch.draw(shader)
    gpu.state.point_size_set(1.0)


def _draw_numbers() -> None:
    import blf
    from bpy_extras.view3d_utils import location_3d_to_region_2d

    s = bpy.context.scene.cvp_rs
    if not s.show_markers or not len(s.pairs):
        return
    region, rv3d = bpy.context.region, bpy.context.region_data
    font = 0
    blf.size(font, 13)
    for m in marker_points(s):
        color = ACTIVE if m["active"] else ADDED if m["added"] else GIVEN
        blf.color(font, *color)
        for key in ("source", "target"):
            if m[key] is None:
                continue
            xy = location_3d_to_region_2d(region, rv3d, m[key])
            if xy is not None:
                blf.position(font, xy[0] + 6, xy[1] + 6, 0)
                blf.draw(font, str(m["number"]) if m["added"] else f"{m['number']} {m['name']}")


def tag_redraw() -> None:
    wm = bpy.context.window_manager
    for win in wm.windows if wm else []:
        for area in win.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()


def register() -> None:
    if bpy.app.background:  # no viewport to draw into
        return
    st = bpy.types.SpaceView3D
    _handles.append(st.draw_handler_add(_draw_points, (), "WINDOW", "POST_VIEW"))
    _handles.append(st.draw_handler_add(_draw_numbers, (), "WINDOW", "POST_PIXEL"))


def unregister() -> None:
    for h in _handles:
        bpy.types.SpaceView3D.draw_handler_remove(h, "WINDOW")
    _handles.clear()
