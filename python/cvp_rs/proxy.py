"""Large characters mapped through decimated *proxies* (docs/method.md §1.4).

The feature completion (a non-rigid registration) and the cross-parameterization grow faster
than linearly with the vertex count, and what they find (where the limbs, paths and patches
go) does not need 200k vertices. Above :data:`PROXY_ABOVE` main-surface vertices a character is
mapped through a proxy: its main surface decimated by quadric-error half-edge collapses
(:func:`cvp_rs._core.decimate`) to :data:`PROXY_VERTICES` vertices, every one a vertex of the
original, with the feature vertices and every boundary vertex kept. The proxies' maps are then
*lifted* to the full meshes: a full vertex goes to its closest point on its own proxy, through
the proxy map (the images of that face's corners, blended by the point's barycentrics), and onto
the closest point of the other character's full main surface. The volume map, weights and UVs
are then computed at full resolution, as for any pair.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Callable, TypeVar, cast

import numpy as np

from . import _core
from .cross import CrossMap, SurfaceMap
from .envelope import enveloped, stand_in_mesh, stand_in_rig
from .errors import ArgumentError
from .features import FeaturePairs
from .results import ProxySummary
from .rig import Mesh, Rig

_T = TypeVar("_T", bound="Rig | Mesh")

#: A main surface with more vertices than this is mapped through a proxy.
PROXY_ABOVE = 30_000
#: Vertices of a proxy.
PROXY_VERTICES = 8_000


@dataclass(frozen=True, eq=False)
class ProxyOf:
    """What a proxy stand-in (made by :func:`proxy_of`) stands for."""

    original: Rig | Mesh
    #: Raw vertex of the original for each proxy vertex.
    raw_of_proxy: np.ndarray
    #: Per main-surface vertex of the original: its closest point on the proxy (face, bary).
    main_face: np.ndarray
    main_bary: np.ndarray
    summary: ProxySummary


def proxied(obj: Rig | Mesh) -> ProxyOf | None:
    """The :class:`ProxyOf` of a stand-in made by :func:`proxy_of`, else None."""
    p = obj.__dict__.get("proxy")
    return p if isinstance(p, ProxyOf) else None


def proxy_of(
    obj: Rig | Mesh, vertices: int = PROXY_VERTICES, keep_raw: np.ndarray | None = None
) -> Rig | Mesh:
    """A stand-in for `obj` whose mesh is its main surface decimated to `vertices` vertices
    (keeping the raw vertices `keep_raw`, which must be on the main surface). A rig's stand-in
    has the joints, weights, normals and first UV set of the kept vertices."""
    t0 = time.perf_counter()
    s = obj.surface()
    locked = (
        np.zeros(0, np.int64) if keep_raw is None else s.main_vertex_of_raw[np.asarray(keep_raw, np.int64)]
    )
    if (locked < 0).any():
        raise ArgumentError(f"proxy_of: {obj.path}: a vertex to keep is not on the main surface")
    mp = np.ascontiguousarray(s.main_positions, dtype=np.float64)
    kept, faces = _core.decimate(
        mp, np.ascontiguousarray(s.main_faces, dtype=np.int64), vertices, locked, os.path.basename(obj.path)
    )
    raw = s.raw_of_main_vertex[kept]
    pos = np.ascontiguousarray(obj.positions[raw], dtype=np.float64)
    face, bary, dist = _core.closest_points(mp, pos, faces)
    diag = float(np.linalg.norm(np.ptp(mp, axis=0)))
    summary: ProxySummary = {
        "vertices": int(len(kept)),
        "faces": int(len(faces)),
        "main_vertices": int(len(mp)),
        "max_distance": float(dist.max()) / diag,
        "mean_distance": float(dist.mean()) / diag,
        "seconds": 0.0,
    }
    out: Rig | Mesh
    if isinstance(obj, Rig):
        out = stand_in_rig(
            obj, pos, faces, obj.joints[raw], obj.weights[raw], obj.uv0[raw], obj.normals[raw], "proxy"
        )
    else:
        out = stand_in_mesh(obj, pos, faces, obj.vertex_part[raw], "proxy")
    summary["seconds"] = time.perf_counter() - t0
    out.__dict__["proxy"] = ProxyOf(
        original=obj, raw_of_proxy=raw, main_face=face, main_bary=bary, summary=summary
    )
    return out


def _needs_proxy(obj: Rig | Mesh, above: int | None) -> bool:
    if above is None or enveloped(obj) is not None or proxied(obj) is not None:
        return False
    s = obj.surface()
    # A main surface the maps refuse anyway (not a manifold) keeps its own error message.
    return len(s.main_positions) > above and s.main.manifold


def with_proxies(
    source: Rig,
    target: _T,
    pairs: FeaturePairs,
    above: int | None,
    vertices: int,
    log: Callable[[str], None],
) -> tuple[Rig, _T, FeaturePairs, dict[str, ProxySummary]]:
    """The source, target and pairs as the completion and the maps take them: each side with
    more than `above` main-surface vertices replaced by its proxy (feature vertices kept), the
    pairs on the proxies; with the summaries of the proxies used, by side."""
    if vertices < 100:
        raise ArgumentError(f"proxy_vertices: must be at least 100, not {vertices}")
    out: list[Rig | Mesh] = []
    summaries: dict[str, ProxySummary] = {}
    sides: tuple[tuple[str, Rig | Mesh, np.ndarray], ...] = (
        ("source", source, pairs.source_vertex),
        ("target", target, pairs.target_vertex),
    )
    # The decimation runs in Rust without the GIL: both sides at once.
    with ThreadPoolExecutor(max_workers=2) as pool:
        made = [
            pool.submit(proxy_of, obj, vertices, raw) if _needs_proxy(obj, above) else None
            for _, obj, raw in sides
        ]
        stand_ins: list[Rig | Mesh] = [
            obj if m is None else m.result() for (_, obj, _), m in zip(sides, made)
        ]
    for (side, obj, _), stand_in in zip(sides, stand_ins):
        if stand_in is obj:
            out.append(obj)
            continue
        p = proxied(stand_in)
        assert p is not None
        summaries[side] = p.summary
        log(
            f"{side} {os.path.basename(obj.path)}: {p.summary['main_vertices']} vertices: mapped through a "
            f"proxy of {p.summary['vertices']} (within {p.summary['max_distance']:.2%} of the diagonal)"
        )
        out.append(stand_in)
    src, tgt = out
    # proxy_of keeps the type of what it stands for.
    assert isinstance(src, Rig) and isinstance(tgt, type(target))
    tgt = cast(_T, tgt)
    if not summaries:
        return source, target, pairs, summaries
    sv, ss = _onto_proxy(src, pairs.source_vertex)
    tv, ts = _onto_proxy(tgt, pairs.target_vertex)
    registered = pairs.registered
    p = proxied(src)
    if registered is not None and p is not None:
        # A completion's registration, per main vertex of the source: the proxy's main vertices'.
        full_main = source.surface().main_vertex_of_raw[p.raw_of_proxy[src.surface().raw_of_main_vertex]]
        registered = np.asarray(registered)[full_main]
    on_proxy = replace(
        pairs, source_vertex=sv, source_main=ss, target_vertex=tv, target_main=ts, registered=registered
    )
    return src, tgt, on_proxy, summaries


def _onto_proxy(obj: Rig | Mesh, raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(proxy raw vertices, proxy main vertices) of the original's raw vertices `raw`, whose main
    vertices are all kept (a raw vertex may be any copy of its welded vertex: a UV seam's)."""
    p = proxied(obj)
    if p is None:
        return raw, obj.surface().main_vertex_of_raw[raw]
    main_of = p.original.surface().main_vertex_of_raw
    kept = main_of[p.raw_of_proxy]  # ascending: proxy_of keeps main vertices in order
    want = main_of[np.asarray(raw, np.int64)]
    v = np.minimum(np.searchsorted(kept, want), len(kept) - 1)
    assert (kept[v] == want).all(), "a feature vertex was not kept in the proxy"
    return v, obj.surface().main_vertex_of_raw[v]


def _to_original(obj: Rig | Mesh, proxy_raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(raw vertices, main vertices) of the original for the stand-in's raw vertices."""
    p = proxied(obj)
    if p is None:
        return proxy_raw, obj.surface().main_vertex_of_raw[proxy_raw]
    raw = p.raw_of_proxy[np.asarray(proxy_raw, np.int64)]
    return raw, p.original.surface().main_vertex_of_raw[raw]


def original(obj: Rig | Mesh) -> Rig | Mesh:
    p = proxied(obj)
    return obj if p is None else p.original


class _Hits:
    """Closest points of an original's main vertices on its stand-in (identity without proxy)."""

    def __init__(self, stand_in: Rig | Mesh):
        p = proxied(stand_in)
        self.full = stand_in if p is None else p.original
        self.stand_in = stand_in
        self.proxied = p is not None
        if p is not None:
            self.face, self.bary = p.main_face, p.main_bary

    def blend(self, per_stand_in_vertex: np.ndarray) -> np.ndarray:
        """Per main vertex of the original: the stand-in's per-vertex values at its closest point."""
        if not self.proxied:
            return per_stand_in_vertex[self.full.surface().raw_of_main_vertex]
        corners = np.asarray(self.stand_in.faces, dtype=np.int64)[self.face]
        return np.einsum("nk,nkd->nd", self.bary, per_stand_in_vertex[corners])


def _lift_map(hits: _Hits, images: np.ndarray, onto: Rig | Mesh) -> SurfaceMap:
    """The full-resolution map of `hits.full` onto `onto` from the stand-in's `images` (3D, per
    stand-in raw vertex): blended at each main vertex's closest stand-in point, then projected
    onto the closest point of `onto`'s main surface faces."""
    full = hits.full
    s, so = full.surface(), onto.surface()
    main_img = hits.blend(images)
    raw_faces = np.asarray(so.raw_face_of_main_face, dtype=np.int64)
    f, b, _ = _core.closest_points(
        np.ascontiguousarray(main_img, dtype=np.float64),
        np.ascontiguousarray(onto.positions, dtype=np.float64),
        np.ascontiguousarray(onto.faces[raw_faces], dtype=np.int64),
    )
    n = len(full.positions)
    face = np.full(n, -1, np.int64)
    bary = np.zeros((n, 3))
    m = s.main_vertex_of_raw
    on = m >= 0
    face[on] = raw_faces[f[m[on]]]
    bary[on] = b[m[on]]
    return SurfaceMap(face, bary, onto.positions, onto.faces)


def _lift_patches(hits: _Hits, stand_in_patch: np.ndarray) -> np.ndarray:
    """Per raw face of the original: the patch most of its corners' closest stand-in faces lie in."""
    full = hits.full
    s = full.surface()
    n = len(full.faces)
    out = np.full(n, -1, np.int64)
    if not hits.proxied:
        return np.asarray(stand_in_patch, np.int64)
    per_main = np.asarray(stand_in_patch, np.int64)[hits.face]
    raw_faces = np.asarray(s.raw_face_of_main_face, dtype=np.int64)
    c = per_main[np.asarray(s.main_faces, dtype=np.int64)]
    out[raw_faces] = np.where(c[:, 1] == c[:, 2], c[:, 1], c[:, 0])
    return out


def lift_pairs(
    pairs: FeaturePairs, source: Rig | Mesh, target: Rig | Mesh, given: FeaturePairs | None = None
) -> FeaturePairs:
    """Pairs on the stand-ins as pairs on the originals (every proxy vertex is an original one);
    the registration, when there is one, lifted to the source's main vertices. The first
    ``len(given)`` pairs get `given`'s raw vertices back exactly (a UV seam's copy stays that
    copy rather than its welded twin)."""
    sv, ss = _to_original(source, pairs.source_vertex)
    tv, ts = _to_original(target, pairs.target_vertex)
    if given is not None:
        k = len(given)
        sv, tv = sv.copy(), tv.copy()
        sv[:k], tv[:k] = given.source_vertex, given.target_vertex
    registered = pairs.registered
    if registered is not None and proxied(source) is not None:
        reg = np.zeros((len(source.positions), 3))
        reg[source.surface().raw_of_main_vertex] = registered
        registered = _Hits(source).blend(reg)
    return replace(
        pairs, source_vertex=sv, source_main=ss, target_vertex=tv, target_main=ts, registered=registered
    )


def lift_cross_map(cm: CrossMap, pairs: FeaturePairs) -> CrossMap:
    """The cross-parameterization of two stand-ins (either or both a proxy) as one of the
    originals: both surface maps lifted (see the module docs), each raw face in the patch of its
    corners' closest stand-in faces; base triangles, paths (3D polylines) and statistics as they
    are. `pairs` are the pairs on the originals (:func:`lift_pairs`)."""
    hs, ht = _Hits(cm.source), _Hits(cm.target)
    t2s = _lift_map(ht, cm.target_to_source.positions(), hs.full)
    s2t = _lift_map(hs, cm.source_to_target.positions(), ht.full)
    return replace(
        cm,
        pairs=pairs,
        source_patch=_lift_patches(hs, cm.source_patch),
        target_patch=_lift_patches(ht, cm.target_patch),
        target_to_source=t2s,
        source_to_target=s2t,
        source=hs.full,
        target=ht.full,
    )
