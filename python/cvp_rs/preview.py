"""Preview pictures of a rig: the mesh shaded, the skeleton drawn as bones, the binding weights as
colours, and optionally a strip of posed frames next to another rig posed the same way.

Rendered headless with matplotlib's Agg canvas (no display, no GPU): triangles are projected
orthographically, sorted back to front (painter's algorithm) and filled as one PolyCollection per
panel; bones are drawn on top, so the skeleton shows through the surface like an X-ray. glTF is
Y-up and characters face +Z, so the front view looks down −Z and the side view down −X.

Colours: by default every vertex takes the colour of its dominant joint from a fixed 60-colour
palette indexed by joint index, so a transferred rig and its source (same joints, same order)
show corresponding regions in the same colour. With ``joint=NAME`` the weights of that one joint
are drawn as a heat map instead.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import ArgumentError, FileFormatError
from .geometry import forward_kinematics, trs_to_matrix
from .pose import local_pose, posed_positions
from .rig import Clip, Rig, load_rig

BACKGROUND = (1.0, 1.0, 1.0)
BONE_COLOUR = (0.0, 0.0, 0.0)
BONE_OUTLINE = (1.0, 1.0, 1.0)
BONE_WIDTH_PX = 3.0
CULL_ABOVE_FACES = 30000  # faces turned away are not drawn for meshes larger than this
NO_EDGES_ABOVE_FACES = 30000  # nor the crack-closing edge strokes
AMBIENT = 0.45  # shading = AMBIENT + (1 − AMBIENT)·|n·view|: dark palette colours stay visible
VIEWS = {
    # name: (screen x axis, screen y axis, towards the viewer), all in world coordinates
    "front": (np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0])),
    "side": (np.array([0, 0, -1.0]), np.array([0, 1.0, 0]), np.array([1.0, 0, 0])),
    "back": (np.array([-1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, -1.0])),
}


def joint_palette(count: int) -> np.ndarray:
    """(count, 3) RGB colours, one per joint index; neighbouring indices (usually parent and
    child) get distant colours because the index walks the 60-colour table with stride 7."""
    from matplotlib import colormaps

    table = np.concatenate(
        [colormaps[n](np.linspace(0, 1, 20))[:, :3] for n in ("tab20", "tab20b", "tab20c")]
    )
    return table[(np.arange(count) * 7) % len(table)]


@dataclass
class Panel:
    """One drawn view: what was drawn and how world points map to image pixels."""

    title: str
    rig_path: str
    clip: str | None
    time: float | None
    view: str
    vertices: np.ndarray  # (N, 3) world positions drawn
    faces: np.ndarray  # (F, 3)
    joints: np.ndarray  # (J, 3) world joint positions drawn
    bones: list[tuple[int, int]]  # (parent, child) joint pairs drawn as segments
    # Affine map from (screen x, screen y) in world units to (column, row) in image pixels.
    _scale: float = 0.0
    _offset: np.ndarray = field(default_factory=lambda: np.zeros(2))
    # The panel's drawing area in image pixels: (first column, first row, end column, end row).
    rect: tuple[int, int, int, int] = (0, 0, 0, 0)
    # Extra polylines drawn on top (the network's paths), and whether colours are per face.
    lines: list[np.ndarray] = field(default_factory=list)
    face_colours: bool = False

    def screen(self, points: np.ndarray) -> np.ndarray:
        """(P, 2) screen coordinates (world units) of world points in this panel's view."""
        ax_x, ax_y, _ = VIEWS[self.view]
        p = np.asarray(points, dtype=np.float64)
        return np.stack([p @ ax_x, p @ ax_y], axis=1)

    def pixels(self, points: np.ndarray) -> np.ndarray:
        """(P, 2) image pixel coordinates (column, row; row 0 at the top) of world points."""
        s = self.screen(points)
        return np.stack([self._offset[0] + self._scale * s[:, 0], self._offset[1] - self._scale * s[:, 1]], 1)


@dataclass
class Preview:
    """A rendered preview: the PNG bytes, the RGB image and the panels in it."""

    png: bytes
    image: np.ndarray  # (H, W, 3) uint8
    panels: list[Panel]

    def save(self, path: str | os.PathLike) -> Path:
        """Writes the PNG atomically (temporary file + rename)."""
        from .transfer import write_atomic

        p = Path(path)
        if p.suffix.lower() != ".png":
            raise FileFormatError(f"{p}: the preview must be a .png file")
        return write_atomic(p, self.png)


def _bind_state(rig: Rig) -> tuple[np.ndarray, np.ndarray]:
    return rig.to_world(rig.positions), rig.to_world(rig.bind_positions)


def _bones(rig: Rig) -> list[tuple[int, int]]:
    return [(int(p), j) for j, p in enumerate(rig.joint_parents) if p >= 0]


def _posed_panel(rig: Rig, clip: Clip, t: float, title: str) -> Panel:
    glob = forward_kinematics(trs_to_matrix(*local_pose(rig, clip, t)), rig.joint_parents)
    verts, joints = rig.to_world(posed_positions(rig, clip, t)), rig.to_world(glob[:, :3, 3])
    return Panel(title, rig.path, clip.name, t, "front", verts, rig.faces, joints, _bones(rig))


def vertex_colours(rig: Rig, joint: str | None = None) -> np.ndarray:
    """(N, 3) colour per vertex: its dominant joint's palette colour, or a heat map of `joint`."""
    if joint is None:
        w = rig.weights.astype(np.float64)
        dominant = rig.joints[np.arange(len(w)), np.argmax(w, axis=1)].astype(np.int64)
        return joint_palette(rig.joint_count)[dominant]
    from matplotlib import colormaps

    j = _joint_index(rig, joint)
    heat = np.where(rig.joints == j, rig.weights, 0).sum(axis=1).astype(np.float64)
    return colormaps["inferno"](0.08 + 0.87 * np.clip(heat, 0, 1))[:, :3]


def _joint_index(rig: Rig, name: str) -> int:
    if name not in rig.joint_names:
        shown = ", ".join(rig.joint_names[:12]) + (", ..." if rig.joint_count > 12 else "")
        raise ArgumentError(f"{rig.path}: joint {name!r} not found (joints: {shown})")
    return rig.joint_names.index(name)


def _find_clip(rig: Rig, name: str | None) -> Clip:
    if not rig.clips:
        raise ArgumentError(f"{rig.path}: has no animation clips to pose (use frames=0)")
    if name is None:
        # A walk (or run) shows a rig best; otherwise the first clip.
        for word in ("walk", "run"):
            for c in rig.clips:
                if word in c.name.lower():
                    return c
        return rig.clips[0]
    for c in rig.clips:
        if c.name == name:
            return c
    raise ArgumentError(
        f"{rig.path}: clip {name!r} not found (clips: {', '.join(c.name for c in rig.clips)})"
    )


def _clip_start(clip: Clip) -> float:
    starts = [float(ch.times[0]) for ch in clip.channels if len(ch.times)]
    return min(starts) if starts else 0.0


def frame_times(clip: Clip, frames: int) -> list[float]:
    """`frames` times spread evenly over the clip, first and last key included."""
    start = _clip_start(clip)
    end = start + clip.duration if clip.duration > 0 else start
    if frames == 1:
        return [start]
    return [float(start + (end - start) * k / (frames - 1)) for k in range(frames)]


def _shaded_faces(
    verts: np.ndarray, faces: np.ndarray, colours: np.ndarray, view: str, per_face: bool = False
):
    ax_x, ax_y, towards = VIEWS[view]
    tri = verts[faces]  # (F, 3, 3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ln = np.linalg.norm(n, axis=1)
    facing = np.abs(n @ towards) / np.where(ln > 0, ln, 1)
    depth = tri.mean(axis=1) @ towards
    order = np.argsort(depth, kind="stable")  # far first
    shade = AMBIENT + (1 - AMBIENT) * facing
    face_rgb = (colours if per_face else colours[faces].mean(axis=1)) * shade[:, None]
    poly = np.stack([tri @ ax_x, tri @ ax_y], axis=2)  # (F, 3, 2)
    if len(faces) > CULL_ABOVE_FACES:
        # Large meshes: skip faces turned away from the viewer (hidden on a closed surface;
        # through a hole of an open one they would show), halving the drawing time.
        # Inward-wound meshes (negative signed volume) face the other way.
        outward = np.einsum("ij,ij->", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) >= 0
        order = order[((n[order] @ towards) > 0) == outward]
    return poly[order], np.clip(face_rgb[order], 0, 1)


def _draw_panel(ax, panel: Panel, colours: np.ndarray) -> None:
    from matplotlib import patheffects
    from matplotlib.collections import LineCollection, PolyCollection

    poly, rgb = _shaded_faces(panel.vertices, panel.faces, colours, panel.view, panel.face_colours)
    # Edges in the face colour close the hairline cracks Agg leaves between filled triangles; on
    # large meshes the triangles are about a pixel and the strokes only cost time.
    edges = len(panel.faces) <= NO_EDGES_ABOVE_FACES
    ax.add_collection(
        PolyCollection(
            poly,
            facecolors=rgb,
            edgecolors=rgb if edges else "none",
            linewidths=0.25 if edges else 0.0,
            antialiased=False,
        )
    )
    if panel.lines:
        ax.add_collection(
            LineCollection([panel.screen(p) for p in panel.lines], colors="black", linewidths=0.8, zorder=5)
        )
    if panel.bones:
        s = panel.screen(panel.joints)
        segs = np.stack([s[[p for p, _ in panel.bones]], s[[c for _, c in panel.bones]]], axis=1)
        lc = LineCollection(
            segs, colors=[BONE_COLOUR], linewidths=BONE_WIDTH_PX * 72 / ax.figure.dpi, zorder=5
        )
        lc.set_path_effects(
            [
                patheffects.Stroke(
                    linewidth=(BONE_WIDTH_PX + 2) * 72 / ax.figure.dpi, foreground=BONE_OUTLINE
                ),
                patheffects.Normal(),
            ]
        )
        ax.add_collection(lc)
    ax.scatter(
        *panel.screen(panel.joints).T,
        s=(BONE_WIDTH_PX * 1.6 * 72 / ax.figure.dpi) ** 2,
        c=[BONE_COLOUR],
        edgecolors=[BONE_OUTLINE],
        linewidths=0.5,
        zorder=6,
    )
    # About 6.5 px per character at 8 pt: cut long titles so neighbouring panels stay readable.
    width_px = ax.get_position().width * ax.figure.get_figwidth() * ax.figure.dpi
    room = max(8, int(width_px / 6.5))
    title = panel.title if len(panel.title) <= room else panel.title[: room - 1] + "…"
    ax.set_title(title, fontsize=8, loc="left")


def render_preview(
    rig: str | os.PathLike | Rig,
    *,
    source: str | os.PathLike | Rig | None = None,
    joint: str | None = None,
    frames: int = 0,
    clip: str | None = None,
    panel_width: int = 360,
) -> Preview:
    """Renders a preview of `rig` (typically a transfer's output glb).

    Top row: the rig in its bind pose, front and side, weights as colours, bones on top. With
    ``frames=N > 0``: a row of N frames of `clip` spread over the clip (default: the first clip
    whose name contains "walk", else "run", else the first);
    with `source`, a second row with the source posed by its own clip of the same name at the same
    times, coloured by the same palette. Each row shares one scale, so motion and size compare.
    """
    rig = rig if isinstance(rig, Rig) else load_rig(rig)
    src = None if source is None else (source if isinstance(source, Rig) else load_rig(source))
    if rig.joint_count == 0:
        raise ArgumentError(f"{rig.path}: has no skin: a preview needs a rigged glTF")
    if not isinstance(frames, (int, np.integer)) or frames < 0 or frames > 24:
        raise ArgumentError(f"frames: must be an integer from 0 to 24, not {frames!r}")
    if not 120 <= panel_width <= 1200:
        raise ArgumentError(f"panel_width: must be from 120 to 1200 pixels, not {panel_width!r}")
    colours = vertex_colours(rig, joint)
    bones = _bones(rig)
    name = os.path.basename(rig.path)
    mode = f"weights of {joint}" if joint else "colour = dominant joint"
    rows: list[list[tuple[Panel, np.ndarray]]] = []
    v, jp = _bind_state(rig)
    rows.append(
        [
            (
                Panel(
                    f"{name}: bind pose, {view} ({mode})", rig.path, None, None, view, v, rig.faces, jp, bones
                ),
                colours,
            )
            for view in ("front", "side")
        ]
    )
    if frames:
        c = _find_clip(rig, clip)
        times = frame_times(c, frames)
        label = [f"{name}: {c.name} t={times[0]:.2f}s"] + [f"t={t:.2f}s" for t in times[1:]]
        rows.append([(_posed_panel(rig, c, t, lb), colours) for t, lb in zip(times, label)])
        if src is not None:
            if src.joint_names != rig.joint_names:
                raise ArgumentError(
                    f"{src.path}: its joints differ from {rig.path}'s: not the source of this rig"
                )
            sc = _find_clip(src, c.name)
            s_col = vertex_colours(src, joint)
            s_name = os.path.basename(src.path)
            label = [f"source {s_name}: {sc.name} t={times[0]:.2f}s"] + [f"t={t:.2f}s" for t in times[1:]]
            rows.append([(_posed_panel(src, sc, t, lb), s_col) for t, lb in zip(times, label)])
    return _compose(rows, panel_width)


def _compose(rows: list[list[tuple[Panel, np.ndarray]]], panel_width: int) -> Preview:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    dpi = 100
    cols = max(len(r) for r in rows)
    # One scale per row: the union of every panel's screen bounds, with a margin.
    row_bounds = []
    for r in rows:
        pts = np.concatenate([np.concatenate([p.screen(p.vertices), p.screen(p.joints)]) for p, _ in r])
        lo, hi = pts.min(0), pts.max(0)
        ext = hi - lo
        lo, hi = lo - 0.06 * ext.max(), hi + 0.06 * ext.max()
        row_bounds.append((lo, hi))
    # Every row spans the full width (a two-view row gets wider panels) and has its own height,
    # from its union bounds' aspect (tall characters, wide T-poses).
    width = cols * panel_width
    title_px = 22
    aspects = [float(np.clip((hi[1] - lo[1]) / max(hi[0] - lo[0], 1e-12), 0.4, 2.5)) for lo, hi in row_bounds]
    heights = [int(round(width / len(r) * a)) + title_px for r, a in zip(rows, aspects)]
    height = sum(heights)
    fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi, facecolor=BACKGROUND)
    canvas = FigureCanvasAgg(fig)
    axes = []
    top = 0
    for ri, r in enumerate(rows):
        lo, hi = row_bounds[ri]
        panel_w, panel_h, aspect = width / len(r), heights[ri] - title_px, aspects[ri]
        top += heights[ri]
        for ci, (panel, colours) in enumerate(r):
            ax = fig.add_axes((ci * panel_w / width, 1 - top / height, panel_w / width, panel_h / height))
            ax.set_facecolor(BACKGROUND)
            ax.set_axis_off()
            # Equal scale in x and y, centred: widen the narrower extent to the panel's shape.
            cx, cy = (lo + hi) / 2
            half = max((hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2 / aspect)
            ax.set_xlim(cx - half, cx + half)
            ax.set_ylim(cy - half * aspect, cy + half * aspect)
            _draw_panel(ax, panel, colours)
            axes.append((ax, panel))
    canvas.draw()
    for ax, panel in axes:
        # Data → display pixels (origin bottom left) → image rows from the top.
        (x0, y0), (x1, _) = ax.transData.transform([(0.0, 0.0), (1.0, 0.0)])
        panel._scale = float(x1 - x0)
        panel._offset = np.array([x0, height - y0])
        b = ax.get_window_extent()
        panel.rect = (
            int(round(b.x0)),
            int(round(height - b.y1)),
            int(round(b.x1)),
            int(round(height - b.y0)),
        )
    image = np.asarray(canvas.buffer_rgba())[:, :, :3].copy()
    # Encode the pixels already drawn (savefig would draw every triangle a second time).
    from PIL import Image, PngImagePlugin

    info = PngImagePlugin.PngInfo()
    info.add_text("Software", "cvp-rs")
    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="png", pnginfo=info)
    return Preview(png=buf.getvalue(), image=image, panels=[p for _, p in axes])


def render_network(cross_map, panel_width: int = 480) -> Preview:
    """The two path networks of a cross-parameterization, to see them: each mesh from the front
    and the back, faces coloured by patch (patch k has the same colour on both meshes, so a
    mismatch shows as a colour in the wrong place), the traced paths in black, the features as
    dots. Rigs are drawn in world coordinates, meshes in their own."""
    rows = []
    for side, obj, patch, paths, vertex in (
        (
            "source",
            cross_map.source,
            cross_map.source_patch,
            cross_map.source_paths,
            cross_map.pairs.source_vertex,
        ),
        (
            "target",
            cross_map.target,
            cross_map.target_patch,
            cross_map.target_paths,
            cross_map.pairs.target_vertex,
        ),
    ):
        world = obj.to_world if isinstance(obj, Rig) else (lambda p: np.asarray(p, dtype=np.float64))
        colours = np.where(
            (patch >= 0)[:, None], joint_palette(len(cross_map.base_triangles))[np.maximum(patch, 0)], 0.6
        )
        verts, lines = world(obj.positions), [world(p) for p in paths]
        name = os.path.basename(obj.path)
        rows.append(
            [
                (
                    Panel(
                        f"{side} {name}: {view}, colour = patch",
                        obj.path,
                        None,
                        None,
                        view,
                        verts,
                        obj.faces,
                        world(obj.positions[vertex]),
                        [],
                        lines=lines,
                        face_colours=True,
                    ),
                    colours,
                )
                for view in ("front", "back")
            ]
        )
    return _compose(rows, panel_width)
