"""A crowd scene (issue 18): cloned rigs in one glTF scene, in formation, each with its own time
offset; its picture; and the batch's contact sheet.

:func:`crowd` copies every rig's nodes, skin, meshes, materials and textures into one glTF scene
(identical images are stored once), each clone under a placement node that stands it upright on
the floor (its up, from :func:`cvp_rs.preview.character_frame`, along +Y; facing +Z) at its place
in the formation: ``grid`` (rows along −Z), ``circle`` (facing the centre) or ``random`` (seeded,
at least 0.8 × `spacing` apart, random headings). Each clip becomes *one* animation holding every
clone's channels (Blender imports one action per clip, with a slot per armature), so playing
"Walk" walks the whole crowd. Clone k plays the clip from its own offset δ_k (``random``: uniform
in the clip; ``stagger``: k/N of it; ``none``): its keys are shifted cyclically within the clip's
window [t0, t1], and a key at the cut is added at both ends, so a clip that loops seamlessly
still does and every clone's animation keeps the window. LINEAR and STEP keys are exact; a
CUBICSPLINE segment is split exactly (value and derivative of its Hermite cubic at the cut).

:func:`render_crowd` draws one frame of the crowd with the preview renderer (each clone posed by
its shifted clip, an elevated three-quarter view); :func:`contact_sheet` draws every result of a
batch in one grid.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from .atomic import write_atomic
from .errors import ArgumentError, FileFormatError
from .rig import Channel, Clip, Rig, load_rig

if TYPE_CHECKING:
    from .preview import Panel, Preview

Layout = Literal["grid", "circle", "random"]
LAYOUTS: tuple[Layout, ...] = ("grid", "circle", "random")
TimeOffset = Literal["random", "stagger", "none"]
TIME_OFFSETS: tuple[TimeOffset, ...] = ("random", "stagger", "none")
#: Default spacing: this many times the widest clone's footprint.
SPACING_FACTOR = 1.5
#: Where a loop that is not seamless jumps, the two keys are this share of the clip apart.
JUMP = 1e-4
_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}
_FLOAT = 5126


@dataclass
class Clone:
    """One character of the crowd."""

    name: str
    path: str
    rig: Rig
    placement: np.ndarray  # (4, 4) crowd world ← the rig's world
    offset: float  # share of each clip the clone starts into (0–1)
    spot: tuple[float, float] = (0.0, 0.0)  # (x, z) of its place in the formation
    heading: float = 0.0  # its yaw about +Y from facing +Z, radians
    clips: dict[str, Clip] = field(default_factory=dict)  # the shifted clips written


@dataclass
class CrowdResult:
    path: Path
    clones: list[Clone]
    animations: list[str]
    spacing: float


# --- cyclic shift of keyframes ------------------------------------------------------------------


def _hermite(
    p0: np.ndarray, m0: np.ndarray, p1: np.ndarray, m1: np.ndarray, dt: float, u: float
) -> tuple[np.ndarray, np.ndarray]:
    """Value and d/dt at u ∈ [0, 1] of glTF's cubic segment (tangents per second)."""
    u2, u3 = u * u, u * u * u
    v = (
        (2 * u3 - 3 * u2 + 1) * p0
        + (u3 - 2 * u2 + u) * dt * m0
        + (-2 * u3 + 3 * u2) * p1
        + (u3 - u2) * dt * m1
    )
    d = (
        (6 * u2 - 6 * u) * p0
        + (3 * u2 - 4 * u + 1) * dt * m0
        + (-6 * u2 + 6 * u) * p1
        + (3 * u2 - 2 * u) * dt * m1
    )
    return v, d / dt if dt > 0 else np.zeros_like(v)


def _slerp(a: np.ndarray, b: np.ndarray, u: float) -> np.ndarray:
    from .pose import _slerp as slerp

    return slerp(a, b, u)


def shift_keys(
    times: np.ndarray,
    values: np.ndarray,
    interpolation: str,
    path: str,
    t0: float,
    t1: float,
    delta: float,
) -> tuple[np.ndarray, np.ndarray]:
    """A channel's keys shifted cyclically by `delta` seconds within the window [t0, t1]: the
    result at time t is the input at t0 + ((t − t0 + delta) mod (t1 − t0)) (module docs)."""
    times = np.asarray(times, dtype=np.float64)
    vals = np.asarray(values, dtype=np.float64)
    cubic = interpolation == "CUBICSPLINE"
    width = vals.shape[1]
    k = vals.reshape(len(times), 3 if cubic else 1, width).copy()  # cubic: (in, value, out)
    span = t1 - t0
    d = delta % span if span > 0 else 0.0
    if len(times) < 2 or span <= 0 or d <= 1e-9 * span or span - d <= 1e-9 * span:
        return times.astype(np.float32), vals.astype(np.float32)
    # Keys over the whole window (glTF clamps outside a channel's keys): a constant segment
    # (zero tangents) to each added end key.
    if times[0] > t0:
        first = k[:1].copy()
        if cubic:
            first[0, 0] = first[0, 2] = k[0, 0] = 0.0
        times, k = np.concatenate([[t0], times]), np.concatenate([first, k])
    if times[-1] < t1:
        last = k[-1:].copy()
        if cubic:
            last[0, 0] = last[0, 2] = k[-1, 2] = 0.0
        times, k = np.concatenate([times, [t1]]), np.concatenate([k, last])
    if cubic:
        # The key at t0 follows the key at t1 after the shift: it comes in as that one did.
        k[0, 0] = k[-1, 0]
    c = t0 + d  # the cut, in the input's time
    i = int(np.searchsorted(times, c, side="right") - 1)
    dt = float(times[i + 1] - times[i])
    u = (c - times[i]) / dt if dt > 0 else 0.0
    if interpolation == "STEP":
        at = k[i].copy()
    elif cubic and u == 0.0:
        at = k[i].copy()  # a cut on a key: its own tangents
    elif cubic:
        v, dv = _hermite(k[i, 1], k[i, 2], k[i + 1, 1], k[i + 1, 0], dt, u)
        at = np.stack([dv, v, dv])
    elif path == "rotation":
        at = _slerp(k[i, 0], k[i + 1, 0], u)[None]
    else:
        at = (k[i, 0] + u * (k[i + 1, 0] - k[i, 0]))[None]
    after = (times > c) & (times < t1)  # → [t0, t1 − d)
    before = times < c  # → [t1 − d, t1)
    # The keys at t1 and t0 meet at t1 − d. A seamless loop has the same value there: one key.
    # Else the loop jumps there, as the clip played in a loop does: the t1 key just before the
    # t0 one (JUMP of the window later, at most half the next key gap).
    wrap = np.empty((0, *k.shape[1:]))
    wrap_t = np.empty(0)
    vi = 1 if cubic else 0
    if not np.allclose(k[-1, vi], k[0, vi], rtol=1e-6, atol=1e-7):
        nxt = times[1] - times[0] if len(times) > 1 else span
        eps = min(JUMP * span, 0.5 * nxt, 0.5 * (span - d), 0.5 * d)
        wrap, wrap_t = k[-1:], np.array([t1 - d - eps])
    new_t = np.concatenate([[t0], times[after] - d, wrap_t, times[before] + (span - d), [t1]])
    new_k = np.concatenate([at[None], k[after], wrap, k[before], at[None]])
    t32 = new_t.astype(np.float32)
    keep = np.concatenate([[True], np.diff(t32) > 0])  # glTF: strictly increasing (in float32)
    keep[-1] = True
    keep[-2] &= t32[-2] < t32[-1] if len(t32) > 1 else True
    return t32[keep], new_k[keep].reshape(-1, width).astype(np.float32)


def _window(clip: Clip) -> tuple[float, float]:
    ts = [ch.times for ch in clip.channels if len(ch.times)]
    if not ts:
        return 0.0, 0.0
    return float(min(t[0] for t in ts)), float(max(t[-1] for t in ts))


def shift_clip(clip: Clip, share: float) -> Clip:
    """The clip started `share` (0–1) into itself, every channel shifted the same (:func:`shift_keys`)."""
    t0, t1 = _window(clip)
    chans = []
    for ch in clip.channels:
        t, v = shift_keys(ch.times, ch.values, ch.interpolation, ch.path, t0, t1, share * (t1 - t0))
        chans.append(Channel(ch.node, ch.joint, ch.path, ch.interpolation, t, v))
    return Clip(clip.name, clip.duration, chans)


# --- placement ----------------------------------------------------------------------------------


def clone_frames(rigs: Sequence[Rig]) -> list[tuple[np.ndarray, np.ndarray]]:
    """(up, facing) of every rig in its world. Clones of one source (the same joints) share the
    source's skin frame, so their frames are one frame carried through each one's skin-to-world
    map (:func:`cvp_rs.preview.carry_frame`): the frame of the clone whose own
    :func:`~cvp_rs.preview.character_frame` agrees best with the others' (a medoid), so that one
    clone whose feet or facing read badly (a remesh turned at random) does not stand askew."""
    from .preview import carry_frame, character_frame

    own = [character_frame(r) for r in rigs]
    out = list(own)
    groups: dict[tuple[str, ...], list[int]] = {}
    for i, r in enumerate(rigs):
        groups.setdefault(tuple(r.joint_names), []).append(i)
    for members in groups.values():
        if len(members) < 2:
            continue
        skin = []
        for i in members:
            inv = np.linalg.inv(rigs[i].skin_to_world[:3, :3])
            u, f = inv @ own[i][0], inv @ own[i][1]
            skin.append((u / np.linalg.norm(u), f / np.linalg.norm(f)))
        score = [sum(float(u @ v + f @ g) for v, g in skin) for u, f in skin]
        best = members[int(np.argmax(score))]
        for i in members:
            out[i] = own[i] if i == best else carry_frame(own[best], rigs[best], rigs[i])
    return out


def _upright(rig: Rig, frame: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(4, 4): the rig's world → upright (up +Y, facing +Z), feet on y = 0, centred on x = z = 0."""
    from .preview import character_frame

    up, facing = frame if frame is not None else character_frame(rig)
    left = np.cross(up, facing)
    m = np.eye(4)
    m[:3, :3] = np.stack([left, up, facing])
    p = rig.to_world(rig.positions) @ m[:3, :3].T
    lo, hi = p.min(0), p.max(0)
    m[:3, 3] = [-(lo[0] + hi[0]) / 2, -lo[1], -(lo[2] + hi[2]) / 2]
    return m


def _yaw(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    m = np.eye(4)
    m[0, 0], m[0, 2], m[2, 0], m[2, 2] = c, s, -s, c
    return m


def layout_positions(
    count: int, layout: Layout, spacing: float, rng: np.random.Generator
) -> list[tuple[float, float, float]]:
    """(x, z, heading) per clone: heading is the yaw (radians about +Y) of its facing from +Z."""
    if layout == "grid":
        cols = max(1, math.ceil(math.sqrt(count)))
        rows = math.ceil(count / cols)
        return [
            ((i % cols - (cols - 1) / 2) * spacing, -(i // cols - (rows - 1) / 2) * spacing, 0.0)
            for i in range(count)
        ]
    if layout == "circle":
        if count == 1:
            return [(0.0, 0.0, 0.0)]
        r = spacing / (2 * math.sin(math.pi / count))  # neighbours `spacing` apart (the chord)
        out = []
        for i in range(count):
            th = 2 * math.pi * i / count
            # At (r sin θ, r cos θ), facing the centre: heading θ + π.
            out.append((r * math.sin(th), r * math.cos(th), th + math.pi))
        return out
    side = spacing * math.ceil(math.sqrt(count)) * 1.2
    pts: list[tuple[float, float, float]] = []
    for _ in range(count):
        for _attempt in range(1000):
            x, z = rng.uniform(-side / 2, side / 2, size=2)
            if all((x - a) ** 2 + (z - b) ** 2 >= (0.8 * spacing) ** 2 for a, b, _h in pts):
                break
        pts.append((float(x), float(z), float(rng.uniform(0, 2 * math.pi))))
    return pts


# --- glTF merging -------------------------------------------------------------------------------


class _Merged:
    def __init__(self) -> None:
        self.doc: dict[str, Any] = {
            "asset": {"version": "2.0", "generator": "cvp-rs crowd"},
            "scene": 0,
            "scenes": [{"name": "crowd", "nodes": []}],
        }
        self.blob = bytearray()
        self.images: dict[str, int] = {}

    def list(self, key: str) -> list[Any]:
        return self.doc.setdefault(key, [])

    def view(self, raw: bytes, target: int | None = None) -> int:
        self.blob += b"\0" * (-len(self.blob) % 4)
        v: dict[str, Any] = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": len(raw)}
        if target is not None:
            v["target"] = target
        self.blob += raw
        self.list("bufferViews").append(v)
        return len(self.doc["bufferViews"]) - 1

    def accessor(self, a: np.ndarray, kind: str, minmax: bool = False) -> int:
        a = np.ascontiguousarray(a, dtype=np.float32)
        acc: dict[str, Any] = {
            "bufferView": self.view(a.tobytes()),
            "componentType": _FLOAT,
            "count": len(a),
            "type": kind,
        }
        if minmax:
            flat = a.reshape(len(a), -1)
            acc["min"] = [float(x) for x in flat.min(0)]
            acc["max"] = [float(x) for x in flat.max(0)]
        self.list("accessors").append(acc)
        return len(self.doc["accessors"]) - 1

    def glb(self) -> bytes:
        self.blob += b"\0" * (-len(self.blob) % 4)
        self.doc["buffers"] = [{"byteLength": len(self.blob)}]
        js = json.dumps(self.doc, separators=(",", ":")).encode()
        js += b" " * (-len(js) % 4)
        total = 12 + 8 + len(js) + 8 + len(self.blob)
        return b"".join(
            [
                struct.pack("<4sII", b"glTF", 2, total),
                struct.pack("<I4s", len(js), b"JSON"),
                js,
                struct.pack("<I4s", len(self.blob), b"BIN\x00"),
                bytes(self.blob),
            ]
        )


def _view_bytes(doc: dict, buffers: list[bytes], index: int) -> bytes:
    v = doc["bufferViews"][index]
    off = v.get("byteOffset", 0)
    return buffers[v["buffer"]][off : off + v["byteLength"]]


def _read_accessor(doc: dict, buffers: list[bytes], index: int, where: str) -> np.ndarray:
    a = doc["accessors"][index]
    if a.get("componentType") != _FLOAT or "bufferView" not in a or "sparse" in a:
        raise FileFormatError(f"{where}: accessor {index}: animation data must be plain FLOAT")
    v = doc["bufferViews"][a["bufferView"]]
    n = _COMPONENTS[a["type"]]
    if v.get("byteStride", 4 * n) != 4 * n:
        raise FileFormatError(f"{where}: accessor {index}: interleaved animation data is not supported")
    raw = _view_bytes(doc, buffers, a["bufferView"])
    off = a.get("byteOffset", 0)
    return np.frombuffer(raw, dtype="<f4", count=a["count"] * n, offset=off).reshape(a["count"], n)


def _copy_clone(m: _Merged, doc: dict, buffers: list[bytes], prefix: str) -> tuple[list[int], dict[int, int]]:
    """Copies one rig's nodes, meshes, skins, materials, textures and images (not its
    animations) into `m`: (its scene's root nodes, node index map)."""
    used_acc: set[int] = set()
    for mesh in doc.get("meshes", []):
        for p in mesh.get("primitives", []):
            used_acc.update(p.get("attributes", {}).values())
            if "indices" in p:
                used_acc.add(p["indices"])
            for t in p.get("targets", []):
                used_acc.update(t.values())
    for s in doc.get("skins", []):
        if "inverseBindMatrices" in s:
            used_acc.add(s["inverseBindMatrices"])
    acc_map: dict[int, int] = {}
    view_map: dict[int, int] = {}

    def view(i: int) -> int:
        if i not in view_map:
            src = doc["bufferViews"][i]
            view_map[i] = m.view(_view_bytes(doc, buffers, i), src.get("target"))
            if "byteStride" in src:
                m.doc["bufferViews"][view_map[i]]["byteStride"] = src["byteStride"]
        return view_map[i]

    for i in sorted(used_acc):
        a = dict(doc["accessors"][i])
        if "bufferView" in a:
            a["bufferView"] = view(a["bufferView"])
        if "sparse" in a:
            sp = json.loads(json.dumps(a["sparse"]))
            sp["indices"]["bufferView"] = view(sp["indices"]["bufferView"])
            sp["values"]["bufferView"] = view(sp["values"]["bufferView"])
            a["sparse"] = sp
        acc_map[i] = len(m.list("accessors"))
        m.list("accessors").append(a)
    image_map: dict[int, int] = {}
    for i, img in enumerate(doc.get("images", [])):
        img = dict(img)
        data = (
            _view_bytes(doc, buffers, img["bufferView"])
            if "bufferView" in img
            else img.get("uri", "").encode()
        )
        key = hashlib.sha256(data + str(img.get("mimeType")).encode()).hexdigest()
        if key not in m.images:
            if "bufferView" in img:
                img["bufferView"] = m.view(data)
            img.pop("name", None)
            m.images[key] = len(m.list("images"))
            m.list("images").append(img)
        image_map[i] = m.images[key]
    sampler_base = len(m.list("samplers"))
    m.list("samplers").extend(doc.get("samplers", []))
    tex_base = len(m.list("textures"))
    for t in doc.get("textures", []):
        t = dict(t)
        if "source" in t:
            t["source"] = image_map[t["source"]]
        if "sampler" in t:
            t["sampler"] += sampler_base
        m.list("textures").append(t)
    mat_base = len(m.list("materials"))
    for mat in doc.get("materials", []):
        mat = json.loads(json.dumps(mat))

        def retex(o: Any) -> None:
            if isinstance(o, dict):
                for k, v in o.items():
                    if k.endswith("Texture") and isinstance(v, dict) and "index" in v:
                        v["index"] += tex_base
                    retex(v)
            elif isinstance(o, list):
                for v in o:
                    retex(v)

        retex(mat)
        if "name" in mat:
            mat["name"] = f"{prefix}/{mat['name']}"
        m.list("materials").append(mat)
    mesh_base = len(m.list("meshes"))
    for mesh in doc.get("meshes", []):
        mesh = json.loads(json.dumps(mesh))
        for p in mesh.get("primitives", []):
            p["attributes"] = {k: acc_map[v] for k, v in p.get("attributes", {}).items()}
            if "indices" in p:
                p["indices"] = acc_map[p["indices"]]
            if "material" in p:
                p["material"] += mat_base
            if "targets" in p:
                p["targets"] = [{k: acc_map[v] for k, v in t.items()} for t in p["targets"]]
        mesh["name"] = f"{prefix}/{mesh.get('name', 'mesh')}"
        m.list("meshes").append(mesh)
    node_base = len(m.list("nodes"))
    skin_base = len(m.list("skins"))
    joints = {j for s in doc.get("skins", []) for j in s.get("joints", [])}
    node_map = {i: node_base + i for i in range(len(doc.get("nodes", [])))}
    for i, n in enumerate(doc.get("nodes", [])):
        n = dict(n)
        if "children" in n:
            n["children"] = [node_map[c] for c in n["children"]]
        if "mesh" in n:
            n["mesh"] += mesh_base
        if "skin" in n:
            n["skin"] += skin_base
        n.pop("camera", None)
        if i not in joints:  # bones keep their names; objects get the clone's
            n["name"] = f"{prefix}/{n.get('name', f'node{i}')}"
        m.list("nodes").append(n)
    for s in doc.get("skins", []):
        s = dict(s)
        s["joints"] = [node_map[j] for j in s["joints"]]
        if "inverseBindMatrices" in s:
            s["inverseBindMatrices"] = acc_map[s["inverseBindMatrices"]]
        if "skeleton" in s:
            s["skeleton"] = node_map[s["skeleton"]]
        s["name"] = f"{prefix}/{s.get('name', 'skin')}"
        m.list("skins").append(s)
    for key in ("extensionsUsed", "extensionsRequired"):
        for e in doc.get(key, []):
            if e not in m.list(key):
                m.list(key).append(e)
    scene = doc.get("scenes", [{}])[doc.get("scene", 0)] if doc.get("scenes") else {}
    roots = scene.get("nodes") if scene else None
    if roots is None:
        children = {c for n in doc.get("nodes", []) for c in n.get("children", [])}
        roots = [i for i in range(len(doc.get("nodes", []))) if i not in children]
    return [node_map[r] for r in roots], node_map


def _unique_names(paths: Sequence[str]) -> list[str]:
    out: list[str] = []
    for p in paths:
        base = Path(p).stem
        name, k = base, 2
        while name in out:
            name, k = f"{base}_{k}", k + 1
        out.append(name)
    return out


def crowd(
    rigs: Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    *,
    layout: Layout = "grid",
    spacing: float | None = None,
    clip: str | None = None,
    time_offset: TimeOffset = "random",
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
) -> CrowdResult:
    """Writes one glTF scene with every rig of `rigs` placed in formation, each playing its
    clips from its own offset (module docs), to `out` (a .glb, atomically)."""
    from .geometry import matrix_to_quat
    from .gltf_writer import _read_source_json

    log = progress or (lambda _m: None)
    if layout not in LAYOUTS:
        raise ArgumentError(f"layout: must be one of {', '.join(LAYOUTS)}, not {layout!r}")
    if time_offset not in TIME_OFFSETS:
        raise ArgumentError(f"time_offset: must be one of {', '.join(TIME_OFFSETS)}, not {time_offset!r}")
    if spacing is not None and not (math.isfinite(spacing) and spacing > 0):
        raise ArgumentError(f"spacing: must be a positive number, not {spacing!r}")
    outp = Path(out)
    if outp.suffix.lower() != ".glb":
        raise FileFormatError(f"{outp}: the crowd must be a .glb file")
    if not rigs:
        raise ArgumentError("crowd: no rigs given")
    paths = [str(p) for p in rigs]
    loaded = []
    for p in paths:
        rig = load_rig(p)
        if rig.joint_count == 0:
            raise ArgumentError(f"{p}: has no skin: a crowd needs rigged glTF files")
        loaded.append(rig)
    names = [c.name for c in loaded[0].clips]
    if clip is not None:
        for p, rig in zip(paths, loaded):
            if clip not in [c.name for c in rig.clips]:
                raise ArgumentError(
                    f"{p}: has no clip {clip!r} (has {', '.join(c.name for c in rig.clips) or 'none'})"
                )
        chosen = [clip]
    else:
        chosen = [n for n in names if all(n in [c.name for c in r.clips] for r in loaded[1:])]
    log(f"loaded {len(loaded)} rigs; clips {', '.join(chosen) or 'none'}")
    upright = [_upright(r, fr) for r, fr in zip(loaded, clone_frames(loaded))]
    feet = []
    for r, m in zip(loaded, upright):
        p = r.to_world(r.positions) @ m[:3, :3].T + m[:3, 3]
        ext = p.max(0) - p.min(0)
        feet.append(float(max(ext[0], ext[2])))
    step = float(spacing) if spacing is not None else SPACING_FACTOR * max(feet)
    rng = np.random.default_rng([seed, 0])
    spots = layout_positions(len(loaded), layout, step, rng)
    offs_rng = np.random.default_rng([seed, 1])
    if time_offset == "random":
        offsets = [float(x) for x in offs_rng.uniform(0, 1, size=len(loaded))]
    elif time_offset == "stagger":
        offsets = [i / len(loaded) for i in range(len(loaded))]
    else:
        offsets = [0.0] * len(loaded)
    merged = _Merged()
    clones: list[Clone] = []
    anims: dict[str, dict[str, Any]] = {n: {"name": n, "samplers": [], "channels": []} for n in chosen}
    for k, (p, rig, name) in enumerate(zip(paths, loaded, _unique_names(paths))):
        doc, buffers = _read_source_json(p)
        roots, node_map = _copy_clone(merged, doc, buffers, name)
        x, z, heading = spots[k]
        place = np.eye(4)
        place[:3, 3] = [x, 0.0, z]
        place = place @ _yaw(heading) @ upright[k]
        r = place[:3, :3]
        merged.list("nodes").append(
            {
                "name": name,
                "translation": [float(v) for v in place[:3, 3]],
                "rotation": [float(v) for v in matrix_to_quat(r)],
                "children": roots,
            }
        )
        merged.doc["scenes"][0]["nodes"].append(len(merged.doc["nodes"]) - 1)
        clone = Clone(name, p, rig, place, offsets[k], (x, z), heading)
        by_name = {a.get("name"): a for a in doc.get("animations", [])}
        for cname in chosen:
            a = by_name.get(cname)
            src_clip = next(c for c in rig.clips if c.name == cname)
            clone.clips[cname] = shift_clip(src_clip, offsets[k])
            if a is None:
                continue
            # The window over this clip's channels in the file (as shift_clip takes it).
            data = []
            for ch in a.get("channels", []):
                s = a["samplers"][ch["sampler"]]
                if "node" not in ch.get("target", {}):
                    continue
                t = _read_accessor(doc, buffers, s["input"], p)[:, 0]
                v = _read_accessor(doc, buffers, s["output"], p)
                data.append((ch, s, t, v))
            if not data:
                continue
            t0 = min(float(t[0]) for _, _, t, _ in data)
            t1 = max(float(t[-1]) for _, _, t, _ in data)
            out_anim = anims[cname]
            for ch, s, t, v in data:
                interp = s.get("interpolation", "LINEAR")
                nt, nv = shift_keys(t, v, interp, ch["target"]["path"], t0, t1, offsets[k] * (t1 - t0))
                kind = {1: "SCALAR", 3: "VEC3", 4: "VEC4"}.get(nv.shape[1], "SCALAR")
                inp = merged.accessor(nt[:, None], "SCALAR", minmax=True)
                outp_acc = merged.accessor(nv if kind != "SCALAR" else nv.reshape(-1, 1), kind)
                out_anim["samplers"].append({"input": inp, "output": outp_acc, "interpolation": interp})
                out_anim["channels"].append(
                    {
                        "sampler": len(out_anim["samplers"]) - 1,
                        "target": {"node": node_map[ch["target"]["node"]], "path": ch["target"]["path"]},
                    }
                )
        clones.append(clone)
    merged.doc["animations"] = [a for a in anims.values() if a["channels"]]
    if not merged.doc["animations"]:
        del merged.doc["animations"]
    for key in ("samplers", "textures", "materials", "images"):
        if key in merged.doc and not merged.doc[key]:
            del merged.doc[key]
    path = write_atomic(outp, merged.glb())
    log(f"{layout} of {len(clones)} clones, spacing {step:.4g}, time offsets {time_offset}")
    return CrowdResult(path, clones, [a["name"] for a in merged.doc.get("animations", [])], step)


# --- pictures -----------------------------------------------------------------------------------


def _placed_panel(
    title: str, parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]], view_from: np.ndarray
) -> tuple[Panel, np.ndarray]:
    from .preview import Panel

    verts, faces, cols = [], [], []
    base = 0
    for v, f, c in parts:
        verts.append(v)
        faces.append(np.asarray(f, dtype=np.int64) + base)
        cols.append(c)
        base += len(v)
    f = view_from / np.linalg.norm(view_from)
    up = np.array([0.0, 1.0, 0.0])
    up = up - (up @ f) * f
    up /= np.linalg.norm(up)
    panel = Panel(
        title,
        "",
        None,
        None,
        "front",
        np.concatenate(verts),
        np.concatenate(faces),
        np.zeros((0, 3)),
        [],
        up=up,
        facing=f,
    )
    return panel, np.concatenate(cols)


def _floor(points: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A chequered floor at y = 0 under `points`, in tiles of half the spacing (small, so that
    the painter's sort puts them behind what stands on them)."""
    lo, hi = points[:, [0, 2]].min(0) - spacing / 4, points[:, [0, 2]].max(0) + spacing / 4
    tile = max(spacing / 2, float((hi - lo).max()) / 60)
    nx, nz = (int(math.ceil(float(e) / tile)) for e in hi - lo)
    v: list[list[float]] = []
    f: list[list[int]] = []
    c: list[list[float]] = []
    for i in range(nx):
        for k in range(nz):
            x0, z0 = lo[0] + i * tile, lo[1] + k * tile
            base = len(v)
            v += [[x0, 0, z0], [x0 + tile, 0, z0], [x0 + tile, 0, z0 + tile], [x0, 0, z0 + tile]]
            f += [[base, base + 2, base + 1], [base, base + 3, base + 2]]
            # Brighter than white: the renderer shades by the view angle, and the floor is seen
            # at a slant; these come out light greys.
            c += [[1.25] * 3 if (i + k) % 2 else [1.36] * 3] * 4
    return np.array(v, dtype=np.float64), np.array(f, dtype=np.int64), np.array(c)


def render_crowd(
    res: CrowdResult,
    time: float = 0.0,
    clip: str | None = None,
    panel_width: int = 1200,
    floor: bool = True,
) -> Preview:
    """One frame of the crowd at `time` (seconds) of `clip` (default: a walk, else a run, else
    the first animation; none at all: the bind pose), every clone posed by its shifted clip, seen
    from above the front right, on a chequered floor."""
    from .pose import posed_positions
    from .preview import _compose, vertex_colours

    if clip is None and res.animations:
        walks = [a for w in ("walk", "run") for a in res.animations if w in a.lower()]
        clip = (walks or res.animations)[0]
    elif clip is not None and clip not in res.animations:
        raise ArgumentError(f"{res.path}: no animation {clip!r} (has {', '.join(res.animations) or 'none'})")
    parts = []
    for c in res.clones:
        if clip is not None and clip in c.clips:
            sk = posed_positions(c.rig, c.clips[clip], time)
        else:
            sk = c.rig.positions
        w = c.rig.to_world(sk) @ c.placement[:3, :3].T + c.placement[:3, 3]
        parts.append((w, c.rig.faces, vertex_colours(c.rig)))
    if floor:
        every = np.concatenate([w for w, _, _ in parts])
        parts.insert(0, _floor(every, res.spacing))
    title = f"{res.path.name}: {len(res.clones)} clones" + (
        f", {clip} t={time:.2f}s" if clip else ", bind pose"
    )
    panel, cols = _placed_panel(title, parts, np.array([0.5, 0.55, 1.0]))
    return _compose([[(panel, cols)]], panel_width)


def contact_sheet(items: Sequence[Any], path: str | os.PathLike[str], panel_width: int = 200) -> Path:
    """Every batch result (``BatchResult.items``) in one grid: each output's bind pose from the
    front (upright, weights as colours), a failed target as an empty tile titled FAILED."""
    from .preview import Panel, _bind_state, _bones, _compose, character_frame, vertex_colours

    tiles: list[tuple[Panel, np.ndarray]] = []
    for r in items:
        out = r.get("output")
        if r.get("status") != "failed" and out and Path(out).is_file():
            rig = load_rig(out)
            up, facing = character_frame(rig)
            v, j = _bind_state(rig)
            centre = (v.min(0) + v.max(0)) / 2  # every tile centred on its character
            v, j = v - centre, j - centre
            panel = Panel(
                r["name"], rig.path, None, None, "front", v, rig.faces, j, _bones(rig), up=up, facing=facing
            )
            tiles.append((panel, vertex_colours(rig)))
        else:
            empty = np.zeros((0, 3))
            panel = Panel(
                f"{r['name']}: FAILED", "", None, None, "front", empty, np.zeros((0, 3), np.int64), empty, []
            )
            tiles.append((panel, np.zeros((0, 3))))
    if not tiles:
        raise ArgumentError("contact sheet: no results")
    cols = min(10, max(1, math.ceil(math.sqrt(len(tiles)))))
    rows = [tiles[i : i + cols] for i in range(0, len(tiles), cols)]
    while len(rows[-1]) < cols:
        empty = np.zeros((0, 3))
        rows[-1].append(
            (Panel("", "", None, None, "front", empty, np.zeros((0, 3), np.int64), empty, []), empty)
        )
    for row in rows:  # a row needs one point for its scale
        if not any(len(p.vertices) or len(p.joints) for p, _ in row):
            row[0][0].joints = np.zeros((1, 3))
    # The panels of a row share one scale: sizes compare along a row.
    pv = _compose(rows, panel_width)
    return pv.save(path)
