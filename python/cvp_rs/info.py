"""`cvp-rs info`: what a user needs to know about a file before a transfer."""

from __future__ import annotations

import os

from .envelope import envelope_of, envelope_reason, enveloped
from .proxy import PROXY_ABOVE, PROXY_VERTICES
from .results import EnvelopeSummary, FileInfo, MeshInfo, RigInfo
from .rig import GLTF_SUFFIXES, Mesh, Rig, load_mesh, load_rig


def describe(path: str | os.PathLike[str]) -> FileInfo:
    """Facts about a rig or mesh file as plain data (what ``cvp-rs info --json`` prints)."""
    p = os.fspath(path)
    is_gltf = os.path.splitext(p)[1].lower() in GLTF_SUFFIXES
    obj: Rig | Mesh
    if is_gltf:
        from . import _core

        try:
            obj = load_rig(p)
        except _core.FileFormatError as e:
            if "has no skin" not in str(e):
                raise
            obj = load_mesh(p)
    else:
        obj = load_mesh(p)
    s = obj.surface()
    envelope: EnvelopeSummary | None = None
    if envelope_reason(obj) is not None:
        wrapped = enveloped(envelope_of(obj))
        envelope = wrapped.summary if wrapped is not None else None
    if isinstance(obj, Rig):
        return RigInfo(
            file=p,
            kind="rig",
            **s.summary(),
            bbox_diagonal=s.bbox_diagonal,
            parts=len(obj.parts),
            parts_skinned=sum(1 for q in obj.parts if q.binding == "skinned"),
            parts_rigid=sum(1 for q in obj.parts if q.binding == "rigid"),
            envelope=envelope,
            joints=obj.joint_count,
            joint_roots=[obj.joint_names[j] for j in range(obj.joint_count) if obj.joint_parents[j] < 0],
            influences_per_vertex=4 * obj.influence_sets,
            uv_sets=max((q.uv_sets for q in obj.parts), default=0),
            clips=[
                {"name": c.name, "duration": round(c.duration, 6), "channels": len(c.channels)}
                for c in obj.clips
            ],
        )
    return MeshInfo(
        file=p,
        kind="mesh",
        **s.summary(),
        bbox_diagonal=s.bbox_diagonal,
        parts=len(obj.part_names),
        envelope=envelope,
    )


def format_info(d: FileInfo) -> str:
    """Human-readable form of :func:`describe`."""
    lines = [f"{os.path.basename(d['file'])}  ({'rigged glTF' if d['kind'] == 'rig' else 'static mesh'})"]

    def row(k: str, v: object) -> None:
        lines.append(f"  {k:<16} {v}")

    if d["kind"] == "rig":
        row(
            "primitives",
            f"{d['parts']} ({d['parts_skinned']} skinned, {d['parts_rigid']} rigid below joints)",
        )
    else:
        row("primitives", d["parts"])
    row("vertices", f"{d['vertices_raw']} raw / {d['vertices_welded']} welded")
    row("faces", f"{d['faces']} ({d['degenerate_faces']} degenerate, {d['duplicate_faces']} duplicate)")
    row("components", f"{d['components']} (connected parts after welding)")
    row("boundary loops", d["boundary_loops"])
    row(
        "non-manifold",
        f"{d['non_manifold_edges']} edges, {d['non_manifold_vertices']} vertices; "
        f"{d['misoriented_edges']} misoriented edges",
    )
    genus = "unknown (not an orientable manifold)" if d["main_genus"] is None else d["main_genus"]
    closed = (
        "closed"
        if d["main_closed"]
        else f"open ({d['main_boundary_loops']} holes, filled for the volume map)"
    )
    row(
        "main surface",
        f"component {d['main_component']}: {d['main_vertices']} vertices, {d['main_faces']} faces, "
        f"{closed}, genus {genus}",
    )
    e = d["envelope"]
    if e is None:
        row("envelope", "not needed: the main surface covers the character")
    else:
        row("envelope", f"used: {e['reason']}")
        row(
            "",
            f"{e['vertices']} vertices, genus 0; parts within {e['max_distance_from_parts']:.1%} of "
            f"the diagonal; envelope to parts {e['mean_distance_to_parts']:.2%} mean, "
            f"{e['max_distance_to_parts']:.1%} max",
        )
    if e is None and d["main_vertices"] > PROXY_ABOVE:
        row(
            "proxy",
            f"used: {d['main_vertices']} main-surface vertices > {PROXY_ABOVE}: a transfer maps it through "
            f"a decimated proxy of {PROXY_VERTICES} (--proxy-above, --full-resolution)",
        )
    row("size", f"bbox diagonal {d['bbox_diagonal']:.4g}")
    if d["kind"] == "rig":
        row("joints", f"{d['joints']} (roots: {', '.join(d['joint_roots'])})")
        row("influences", f"up to {d['influences_per_vertex']} per vertex; {d['uv_sets']} UV set(s)")
        row("clips", len(d["clips"]))
        width = max((len(c["name"]) for c in d["clips"]), default=0)
        for c in d["clips"]:
            lines.append(f"    {c['name']:<{width}}  {c['duration']:8.3f} s  {c['channels']:4d} channels")
    return "\n".join(lines)
