"""Preview pictures of a rig: the mesh shaded, the skeleton drawn as bones, the binding weights as
colours, and optionally a strip of posed frames next to another rig posed the same way.

Rendered headless with matplotlib's Agg canvas (no display, no GPU): triangles are projected
orthographically, sorted back to front (painter's algorithm) and filled as one PolyCollection per
panel; bones are drawn on top, so the skeleton shows through the surface like an X-ray.

Every character is drawn upright and facing the viewer, whatever its file's axes (a transfer onto
a Z-up OBJ is Z-up; glTF says Y-up but is not always obeyed). :func:`character_frame` decides up
and facing; the front view looks at the character's front, the side view at its left side. With
a `source`, the source's frame is carried over through the two rigs' skin frames (a transfer's
skin frame is the source's, placed by the armature similarity), so both strips show the same
motion from the same side.

With a `source`, the top row shows the output's bind pose and the source's rest (bind) pose side
by side, front and side view each: the target as modelled against the pose the source's clips
were made for, so a pose mismatch (a T-posed target under an A-posed source) shows at a glance.
A transfer's source is drawn through the output's armature (its skin frame placed by the
armature similarity), at the output's size and place; another rig is turned onto the output's
up and facing and scaled to its height.

Colours: by default every vertex takes the colour of its dominant joint from a fixed 60-colour
palette indexed by joint index, so a transferred rig and its source (same joints, same order)
show corresponding regions in the same colour. With ``joint=NAME`` the weights of that one joint
are drawn as a heat map instead.
"""

from __future__ import annotations

import io
import os
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal, Union, cast

import numpy as np

from .errors import ArgumentError, FileFormatError
from .geometry import forward_kinematics, trs_to_matrix
from .pose import local_pose, posed_positions
from .rig import Clip, Rig, load_rig

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from .cross import CrossMap
    from .features import FeaturePairs
    from .rig import Mesh

BACKGROUND = (1.0, 1.0, 1.0)
BONE_COLOUR = (0.0, 0.0, 0.0)
BONE_OUTLINE = (1.0, 1.0, 1.0)
BONE_WIDTH_PX = 3.0
ADDED_COLOUR = (0.95, 0.45, 0.0)  # feature pairs the completion added
CULL_ABOVE_FACES = 30000  # faces turned away are not drawn for meshes larger than this
NO_EDGES_ABOVE_FACES = 30000  # nor the crack-closing edge strokes
AMBIENT = 0.45  # shading = AMBIENT + (1 − AMBIENT)·|n·view|: dark palette colours stay visible
#: A panel's view of the character.
View = Literal["front", "side", "back"]
VIEWS: tuple[View, ...] = ("front", "side", "back")
#: A world axis by name (case and surrounding spaces are ignored at run time), as ``--up``/``--facing`` take.
AxisName = Literal["x", "y", "z", "+x", "+y", "+z", "-x", "-y", "-z"]
#: A direction: an axis name or a 3-vector.
Axis = Union[AxisName, np.ndarray, Sequence[float]]
GLTF_UP, GLTF_FACING = np.array([0, 1.0, 0]), np.array([0, 0, 1.0])  # glTF 2.0 §3.4
#: A decided up or facing this close (degrees) to a world axis is taken as that axis: files stand
#: their characters along an axis, and the armature fit or the cues are off by a degree or two.
SNAP_DEGREES = 10.0


def joint_palette(count: int) -> np.ndarray:
    """(count, 3) RGB colours, one per joint index; neighbouring indices (usually parent and
    child) get distant colours because the index walks the 60-colour table with stride 7."""
    from matplotlib import colormaps

    table = np.concatenate(
        [colormaps[n](np.linspace(0, 1, 20))[:, :3] for n in ("tab20", "tab20b", "tab20c")]
    )
    return table[(np.arange(count) * 7) % len(table)]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def parse_axis(value: str | np.ndarray | Sequence[float], what: str) -> np.ndarray:
    """A direction given as ``x``, ``+y``, ``-z`` (world axes) or as a 3-vector, made unit length."""
    if isinstance(value, str):
        m = re.fullmatch(r"\s*([+-]?)([xyz])\s*", value.lower())
        if not m:
            raise ArgumentError(f"{what}: must be one of x, y, z, -x, -y, -z, not {value!r}")
        v = np.zeros(3)
        v["xyz".index(m.group(2))] = -1.0 if m.group(1) == "-" else 1.0
        return v
    v = np.asarray(value, dtype=np.float64)
    if v.shape != (3,) or not np.isfinite(v).all() or np.linalg.norm(v) < 1e-12:
        raise ArgumentError(f"{what}: must be an axis name or a non-zero 3-vector, not {value!r}")
    return _unit(v)


def view_basis(view: View, up: np.ndarray, facing: np.ndarray) -> np.ndarray:
    """(3, 3) rows: screen x, screen y, towards the viewer, for a character standing along `up`
    and facing `facing`. Front: its left side on the screen's right, as a person facing you.
    Side: its left side towards the viewer. Back: its back. Always right-handed (no mirror)."""
    u = _unit(np.asarray(up, dtype=np.float64))
    f = _unit(facing - (facing @ u) * u)
    left = np.cross(u, f)  # a glTF character (Y up, facing +Z) has its left at +X
    if view == "front":
        return np.stack([left, u, f])
    if view == "side":
        return np.stack([-f, u, left])
    if view == "back":
        return np.stack([-left, u, -f])
    raise ArgumentError(f"view: must be one of {', '.join(VIEWS)}, not {view!r}")


_TOKEN = re.compile(r"[A-Z]?[a-z0-9]+|[A-Z]+(?![a-z])")
FOOT_WORDS = ("foot", "toe", "paw", "ankle", "ball", "heel")
NOT_FOOT_WORDS = {"ik", "pole", "target", "ctrl", "control"}  # IK handles may float anywhere


def _tokens(name: str) -> list[str]:
    """`b_LeftFoot01_017` → b, left, foot01, 017; `UpperArmL` → upper, arm, l; `thigh.l` → thigh, l."""
    return [t.lower() for part in re.split(r"[^A-Za-z0-9]+", name) for t in _TOKEN.findall(part)]


def _side(name: str) -> int:
    """+1 for a joint named as the character's left, −1 for its right, 0 otherwise."""
    t = set(_tokens(name))
    left, right = bool(t & {"l", "left"}), bool(t & {"r", "right"})
    return int(left) - int(right)


def foot_joints(rig: Rig) -> list[int]:
    """Joints named foot, toe, paw, ankle, ball or heel (not IK handles); without any, the leaf
    joints of chains named leg (quadruped rigs often end their legs without a foot joint)."""
    tokens = [_tokens(n) for n in rig.joint_names]
    feet = [
        j
        for j, t in enumerate(tokens)
        if any(w.startswith(FOOT_WORDS) for w in t) and not NOT_FOOT_WORDS & set(t)
    ]
    if feet:
        return feet
    has_child = np.zeros(rig.joint_count, dtype=bool)
    has_child[rig.joint_parents[rig.joint_parents >= 0]] = True
    return [
        j
        for j, t in enumerate(tokens)
        if not has_child[j] and any("leg" in w for w in t) and not NOT_FOOT_WORDS & set(t)
    ]


def _axes(rig: Rig) -> tuple[np.ndarray, np.ndarray]:
    """The six signed world axes, and the six signed axes of the rig's skin frame in world
    coordinates (a rig turned by an odd angle still stands along its skin frame's axes)."""
    world = np.concatenate([np.eye(3), -np.eye(3)])
    m = rig.skin_to_world[:3, :3]
    skin = (m / np.linalg.norm(m, axis=0)).T
    return world, np.concatenate([skin, -skin])


def _snap(v: np.ndarray, rig: Rig, perpendicular_to: np.ndarray | None = None) -> np.ndarray:
    """`v`, or the world axis (else skin axis) within SNAP_DEGREES of it; with
    `perpendicular_to`, only axes perpendicular to that direction are candidates."""
    for axes in _axes(rig):
        if perpendicular_to is not None:
            axes = axes - np.outer(axes @ perpendicular_to, perpendicular_to)
            keep = np.linalg.norm(axes, axis=1) > 0.5
            if not keep.any():
                continue
            axes = axes[keep] / np.linalg.norm(axes[keep], axis=1, keepdims=True)
        cos = axes @ v
        if cos.max() >= np.cos(np.radians(SNAP_DEGREES)):
            return axes[int(np.argmax(cos))]
    return v


def _up_from_feet(
    rig: Rig, verts: np.ndarray, joints: np.ndarray, across: np.ndarray | None
) -> np.ndarray | None:
    """The axis (world or skin, perpendicular to `across` if given) along which the feet are
    lowest: feet stand at the bottom of a character, biped or quadruped, while along its length
    or width they sit in the middle (measured: feet at 0–18 % of the height, 33–50 % of the
    length for the shared sources). The feet are the skin their joints dominate; None without
    feet."""
    feet = foot_joints(rig)
    if not feet:
        return None
    dominant = rig.joints[np.arange(len(rig.weights)), np.argmax(rig.weights, axis=1)]
    on_feet = np.isin(dominant, feet)
    feet_at = verts[on_feet].mean(0) if on_feet.any() else joints[feet].mean(0)
    axes = np.concatenate(_axes(rig))
    if across is not None:
        axes = axes[np.abs(axes @ across) < 1e-6]
    if not len(axes):
        return None
    proj = verts @ axes.T
    lo, span = proj.min(0), np.maximum(np.ptp(proj, axis=0), 1e-30)
    return axes[int(np.argmin((feet_at @ axes.T - lo) / span))]


def _facing_from_skeleton(
    rig: Rig, verts: np.ndarray, joints: np.ndarray, up: np.ndarray
) -> np.ndarray | None:
    """Facing perpendicular to `up`: from the joints named left and right (a character faces
    left × up), else from where toes point (a foot joint's offset from its foot-joint parent),
    else from where the head sits off the body's centre (quadrupeds); None without any cue."""
    flat = lambda v: v - (v @ up) * up  # noqa: E731
    size = float(np.ptp(verts, axis=0).max()) or 1.0
    side = np.array([_side(n) for n in rig.joint_names])
    if (side > 0).any() and (side < 0).any():
        left = flat(joints[side > 0].mean(0) - joints[side < 0].mean(0))
        if np.linalg.norm(left) > 0.01 * size:
            return _unit(np.cross(left, up))
    feet = set(foot_joints(rig))
    toes = [j for j in feet if rig.joint_parents[j] in feet]
    if toes:
        ahead = flat((joints[toes] - joints[rig.joint_parents[toes]]).mean(0))
        if np.linalg.norm(ahead) > 0.01 * size:
            return _unit(ahead)
    heads = [j for j, n in enumerate(rig.joint_names) if "head" in _tokens(n)]
    if heads:
        ahead = flat(joints[heads[0]] - verts.mean(0))
        if np.linalg.norm(ahead) > 0.05 * size:
            return _unit(ahead)
    return None


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit `a` to unit `b` (half a turn about an axis
    perpendicular to `a` when they are opposite)."""
    v, c = np.cross(a, b), float(a @ b)
    if c < -1 + 1e-9:
        p = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        p = _unit(p)
        return 2 * np.outer(p, p) - np.eye(3)
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k / (1 + c)


def character_frame(
    rig: Rig, up: Axis | None = None, facing: Axis | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(up, facing): unit directions in `rig`'s world coordinates, perpendicular.

    Up is the axis along which the feet are lowest (:func:`foot_joints`); facing is left × up
    from the joints named left and right, else where the toes or the head point. Both are
    snapped to a world axis within SNAP_DEGREES. Without feet, up is glTF's +Y; without a facing
    cue, facing is glTF's +Z turned as +Y was turned onto up (Blender's −Y for a Z-up rig).
    `up` and `facing` (``"x"``, ``"-z"``, … or vectors) override either.
    """
    u = None if up is None else parse_axis(up, "up")
    f = None if facing is None else parse_axis(facing, "facing")
    if u is not None and f is not None and abs(u @ f) > 1e-3:
        raise ArgumentError(f"facing: must be perpendicular to up ({up!r}), not {facing!r}")
    verts, joints = _bind_state(rig)
    if u is None:
        u = _up_from_feet(rig, verts, joints, f)
        if u is None:
            g = GLTF_UP if f is None else GLTF_UP - (GLTF_UP @ f) * f
            # Facing ±Y leaves glTF's up nowhere to go: take +Z (Blender's up).
            u = _unit(g) if np.linalg.norm(g) > 1e-6 else np.array([0, 0, 1.0])
        u = _snap(u, rig, f)
    if f is None:
        f = _facing_from_skeleton(rig, verts, joints, u)
        if f is None:
            f = _rotation_between(GLTF_UP, u) @ GLTF_FACING
        f = _snap(_unit(f - (f @ u) * u), rig, u)
    return u, f


def carry_frame(frame: tuple[np.ndarray, np.ndarray], src: Rig, dst: Rig) -> tuple[np.ndarray, np.ndarray]:
    """`src`'s (up, facing) in `dst`'s world, through their skin frames: a transfer's skin frame
    is its source's (same joints, same bind orientations), placed in the target by the armature
    similarity, so this is where the source's up and facing went. Snapped as in
    :func:`character_frame`."""
    to_skin = np.linalg.inv(src.skin_to_world[:3, :3])
    m = dst.skin_to_world[:3, :3] @ to_skin
    u = _snap(_unit(m @ frame[0]), dst)
    f = m @ frame[1]
    return u, _snap(_unit(f - (f @ u) * u), dst, u)


@dataclass
class Panel:
    """One drawn view: what was drawn and how world points map to image pixels."""

    title: str
    rig_path: str
    clip: str | None
    time: float | None
    view: View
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
    # The character's up and facing directions in world coordinates (the screen's up is `up`).
    up: np.ndarray = field(default_factory=lambda: GLTF_UP.copy())
    facing: np.ndarray = field(default_factory=lambda: GLTF_FACING.copy())
    # Numbers written beside the joint dots (feature pairs), and which are added (orange) rather
    # than given (black).
    labels: list[str] = field(default_factory=list)
    label_added: list[bool] = field(default_factory=list)

    @property
    def basis(self) -> np.ndarray:
        """(3, 3) rows: screen x, screen y and towards the viewer, in world coordinates."""
        return view_basis(self.view, self.up, self.facing)

    def screen(self, points: np.ndarray) -> np.ndarray:
        """(P, 2) screen coordinates (world units) of world points in this panel's view."""
        return np.asarray(points, dtype=np.float64) @ self.basis[:2].T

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

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Writes the PNG atomically (temporary file + rename)."""
        from .atomic import write_atomic

        p = Path(path)
        if p.suffix.lower() != ".png":
            raise FileFormatError(f"{p}: the preview must be a .png file")
        return write_atomic(p, self.png)


def _bind_state(rig: Rig) -> tuple[np.ndarray, np.ndarray]:
    return rig.to_world(rig.positions), rig.to_world(rig.bind_positions)


def _bones(rig: Rig) -> list[tuple[int, int]]:
    return [(int(p), j) for j, p in enumerate(rig.joint_parents) if p >= 0]


def _posed_panel(rig: Rig, clip: Clip, t: float, title: str, frame: tuple[np.ndarray, np.ndarray]) -> Panel:
    glob = forward_kinematics(trs_to_matrix(*local_pose(rig, clip, t)), rig.joint_parents)
    verts, joints = rig.to_world(posed_positions(rig, clip, t)), rig.to_world(glob[:, :3, 3])
    return Panel(
        title,
        rig.path,
        clip.name,
        t,
        "front",
        verts,
        rig.faces,
        joints,
        _bones(rig),
        up=frame[0],
        facing=frame[1],
    )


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
    verts: np.ndarray, faces: np.ndarray, colours: np.ndarray, basis: np.ndarray, per_face: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    ax_x, ax_y, towards = basis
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


def _draw_panel(ax: Axes, panel: Panel, colours: np.ndarray) -> None:
    from matplotlib import patheffects
    from matplotlib.collections import LineCollection, PolyCollection

    poly, rgb = _shaded_faces(panel.vertices, panel.faces, colours, panel.basis, panel.face_colours)
    # Edges in the face colour close the hairline cracks Agg leaves between filled triangles; on
    # large meshes the triangles are about a pixel and the strokes only cost time.
    edges = len(panel.faces) <= NO_EDGES_ABOVE_FACES
    ax.add_collection(
        PolyCollection(
            # An (F, 3, 2) array works and is what we have; matplotlib's stubs only admit sequences.
            cast("Sequence[np.ndarray]", poly),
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
            list(segs), colors=[BONE_COLOUR], linewidths=BONE_WIDTH_PX * 72 / ax.figure.dpi, zorder=5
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
    dots = panel.screen(panel.joints)
    dot_colours = (
        [ADDED_COLOUR if a else BONE_COLOUR for a in panel.label_added] if panel.labels else [BONE_COLOUR]
    )
    ax.scatter(
        dots[:, 0],
        dots[:, 1],
        s=(BONE_WIDTH_PX * (2.4 if panel.labels else 1.6) * 72 / ax.figure.dpi) ** 2,
        c=dot_colours,
        edgecolors=[BONE_OUTLINE],
        linewidths=0.5,
        zorder=6,
    )
    for (x, y), text, added in zip(dots, panel.labels, panel.label_added):
        label = ax.annotate(
            text,
            (x, y),
            xytext=(3, 3),
            textcoords="offset points",
            fontsize=6,
            color=ADDED_COLOUR if added else BONE_COLOUR,
            zorder=7,
        )
        label.set_path_effects([patheffects.withStroke(linewidth=1.5, foreground=BONE_OUTLINE)])
    # About 6.5 px per character at 8 pt: cut long titles so neighbouring panels stay readable.
    fig = cast("Figure", ax.figure)  # _compose draws on a Figure, never a SubFigure
    width_px = ax.get_position().width * fig.get_figwidth() * fig.dpi
    room = max(8, int(width_px / 6.5))
    title = panel.title if len(panel.title) <= room else panel.title[: room - 1] + "…"
    # A fixed y: the axes are off, so the automatic placement (tick bounding boxes, ~30 ms a panel)
    # would put it at 1.0 too.
    ax.set_title(title, fontsize=8, loc="left", y=1.0)


def render_preview(
    rig: str | os.PathLike[str] | Rig,
    *,
    source: str | os.PathLike[str] | Rig | None = None,
    joint: str | None = None,
    frames: int = 0,
    clip: str | None = None,
    panel_width: int = 360,
    up: Axis | None = None,
    facing: Axis | None = None,
) -> Preview:
    """Renders a preview of `rig` (typically a transfer's output glb).

    Top row: the rig in its bind pose, front and side, weights as colours, bones on top; with
    `source`, the source's rest (bind) pose beside each view (panels: rig front, source front, rig
    side, source side), in the same view and scale (:func:`source_rest_panels`). With
    ``frames=N > 0``: a row of N frames of `clip` spread over the clip (default: the first clip
    whose name contains "walk", else "run", else the first);
    with `source`, a second row with the source posed by its own clip of the same name at the same
    times, coloured by the same palette. Each row shares one scale, so motion and size compare.

    Characters are drawn upright, facing the viewer: `rig` by :func:`character_frame` (`up` and
    `facing`, e.g. ``"z"`` and ``"-y"``, override it in `rig`'s world axes), the source by the
    same frame carried through the armature (:func:`carry_frame`), so the strips line up. An
    unrelated source (other joints) gets its own frame.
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
    related = src is not None and src.joint_names == rig.joint_names
    s_frame: tuple[np.ndarray, np.ndarray] | None
    if src is not None and related and up is None and facing is None:
        # The source's own frame, carried into the rig: the armature fit says where it went.
        s_frame = character_frame(src)
        frame = carry_frame(s_frame, src, rig)
    else:
        frame = character_frame(rig, up, facing)
        s_frame = None if src is None else carry_frame(frame, rig, src) if related else character_frame(src)
    name = os.path.basename(rig.path)
    mode = f"weights of {joint}" if joint else "colour = dominant joint"
    rows: list[list[tuple[Panel, np.ndarray]]] = []
    v, jp = _bind_state(rig)
    first = [
        (
            Panel(
                f"{name}: bind pose, {view} ({mode})",
                rig.path,
                None,
                None,
                view,
                v,
                rig.faces,
                jp,
                bones,
                up=frame[0],
                facing=frame[1],
            ),
            colours,
        )
        for view in ("front", "side")
    ]
    if src is not None:
        rest = source_rest_panels(src, rig, frame, s_frame, joint)
        first = [first[0], rest[0], first[1], rest[1]]
    rows.append(first)
    if frames:
        c = _find_clip(rig, clip)
        times = frame_times(c, frames)
        label = [f"{name}: {c.name} t={times[0]:.2f}s"] + [f"t={t:.2f}s" for t in times[1:]]
        rows.append([(_posed_panel(rig, c, t, lb, frame), colours) for t, lb in zip(times, label)])
        if src is not None:
            if src.joint_names != rig.joint_names:
                raise ArgumentError(
                    f"{src.path}: its joints differ from {rig.path}'s: not the source of this rig"
                )
            sc = _find_clip(src, c.name)
            s_col = vertex_colours(src, joint)
            s_name = os.path.basename(src.path)
            label = [f"source {s_name}: {sc.name} t={times[0]:.2f}s"] + [f"t={t:.2f}s" for t in times[1:]]
            src_frame = s_frame if s_frame is not None else character_frame(src)
            rows.append([(_posed_panel(src, sc, t, lb, src_frame), s_col) for t, lb in zip(times, label)])
    return _compose(rows, panel_width)


def _apply(m: np.ndarray, points: np.ndarray) -> np.ndarray:
    return np.asarray(points, dtype=np.float64) @ m[:3, :3].T + m[:3, 3]


def _frame_basis(frame: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """(3, 3) rows: left, up, facing of a character frame (the front view's basis)."""
    return view_basis("front", frame[0], frame[1])


def source_placement(
    src: Rig,
    rig: Rig,
    frame: tuple[np.ndarray, np.ndarray],
    s_frame: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """(4, 4) source skin space → `rig`'s world, where the source's rest pose is drawn beside
    `rig`'s bind pose. A transfer's source (same joints) goes through `rig`'s skin frame (its
    armature: the similarity the transfer fitted), so it stands where and as large as the output.
    Another rig is turned so its own frame `s_frame` (up, facing) lands on `frame`, scaled to
    `rig`'s height along up and centred on it."""
    if src.joint_names == rig.joint_names:
        return np.array(rig.skin_to_world, dtype=np.float64)
    s_frame = s_frame if s_frame is not None else character_frame(src)
    rot = _frame_basis(frame).T @ _frame_basis(s_frame)
    sv = src.to_world(src.positions) @ rot.T
    tv = rig.to_world(rig.positions)
    up = frame[0]
    height = lambda p: float(np.ptp(p @ up)) or 1.0  # noqa: E731
    scale = height(tv) / height(sv)
    centre = lambda p: (p.min(0) + p.max(0)) / 2  # noqa: E731
    m = np.eye(4)
    m[:3, :3] = scale * rot
    m[:3, 3] = centre(tv) - scale * centre(sv)
    return m @ src.skin_to_world


def source_rest_panels(
    src: Rig,
    rig: Rig,
    frame: tuple[np.ndarray, np.ndarray],
    s_frame: tuple[np.ndarray, np.ndarray] | None = None,
    joint: str | None = None,
) -> list[tuple[Panel, np.ndarray]]:
    """The source's rest (bind) pose, front and side, placed by :func:`source_placement` and
    seen in `rig`'s `frame`: its IBMs' bind pose, not the pose its nodes store (the knight's
    nodes hold its arms down while it is bound in a T-pose)."""
    m = source_placement(src, rig, frame, s_frame)
    verts, joints = _apply(m, src.positions), _apply(m, src.bind_positions)
    colours = vertex_colours(src, joint if joint in src.joint_names else None)
    name = os.path.basename(src.path)
    return [
        (
            Panel(
                f"source {name}: rest pose, {view}",
                src.path,
                None,
                None,
                view,
                verts,
                src.faces,
                joints,
                _bones(src),
                up=frame[0],
                facing=frame[1],
            ),
            colours,
        )
        for view in ("front", "side")
    ]


def _compose(
    rows: list[list[tuple[Panel, np.ndarray]]], panel_width: int, same_scale: bool = False
) -> Preview:
    """The panels drawn row by row. One scale and window per row (the union of its panels' screen
    bounds); with `same_scale` (rows of equal length in one world), one for the whole picture."""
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
    if same_scale:
        lo, hi = np.min([b[0] for b in row_bounds], axis=0), np.max([b[1] for b in row_bounds], axis=0)
        row_bounds = [(lo, hi)] * len(rows)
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


def _world(obj: Rig | Mesh) -> Callable[[np.ndarray], np.ndarray]:
    """A rig's skin-space points in its world coordinates; a mesh's as they are."""
    return obj.to_world if isinstance(obj, Rig) else (lambda p: np.asarray(p, dtype=np.float64))


def _front_and_back(
    obj: Rig | Mesh, side: str, note: str, markers: np.ndarray, colours: np.ndarray, **panel: object
) -> list[tuple[Panel, np.ndarray]]:
    """One mesh from the front and the back, titled "`side` FILE: VIEW`note`", `markers` (raw
    vertices) drawn as dots."""
    world = _world(obj)
    verts = world(obj.positions)
    return [
        (
            Panel(
                f"{side} {os.path.basename(obj.path)}: {view}{note}",
                obj.path,
                None,
                None,
                view,
                verts,
                obj.faces,
                world(obj.positions[markers]),
                [],
                **panel,  # type: ignore[arg-type]
            ),
            colours,
        )
        for view in ("front", "back")
    ]


def render_network(cross_map: CrossMap, panel_width: int = 480) -> Preview:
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
        colours = np.where(
            (patch >= 0)[:, None], joint_palette(len(cross_map.base_triangles))[np.maximum(patch, 0)], 0.6
        )
        lines = [_world(obj)(p) for p in paths]
        rows.append(
            _front_and_back(obj, side, ", colour = patch", vertex, colours, lines=lines, face_colours=True)
        )
    return _compose(rows, panel_width)


def _kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The proper rotation best turning the centred points `a` onto `b`."""
    u, _, vt = np.linalg.svd((b - b.mean(0)).T @ (a - a.mean(0)))
    d = np.ones(3)
    d[2] = np.sign(np.linalg.det(u @ vt)) or 1.0
    return (u * d) @ vt


def render_pairs(source: Rig, target: Rig | Mesh, pairs: FeaturePairs, panel_width: int = 360) -> Preview:
    """Both meshes from the front and the back with the feature pairs as numbered dots (the
    number is the pair's index in the file, given pairs black, added ones orange), so a wrong
    pair shows at a glance. The source stands in its :func:`character_frame`; the target in that
    frame carried over by the rotation that best fits the pairs (in world coordinates)."""
    up, facing = character_frame(source)
    s_world = source.to_world(source.positions[pairs.source_vertex])
    rot = _kabsch(s_world, _world(target)(target.positions[pairs.target_vertex]))
    frames = ((up, facing), (rot @ up, rot @ facing))
    added = [bool(a) for a in (pairs.added or ("",) * len(pairs))]
    labels = [str(i) for i in range(len(pairs))]
    rows = []
    for (side, obj, vertex), (u, f) in zip(
        (("source", source, pairs.source_vertex), ("target", target, pairs.target_vertex)), frames
    ):
        note = f", {len(added) - sum(added)} given (black) + {sum(added)} added (orange)"
        grey = np.full((len(obj.positions), 3), 0.8)
        rows.append(
            _front_and_back(obj, side, note, vertex, grey, up=u, facing=f, labels=labels, label_added=added)
        )
    return _compose(rows, panel_width)
