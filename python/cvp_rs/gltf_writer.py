"""Writing a transferred rig as binary glTF 2.0 (pygltflib).

Layout: node 0 is the skinned target mesh at the scene root (no transform; positions in the
target's own coordinates), then one node per joint in the source's joint order, then an
``Armature`` node carrying the similarity that aligns the source with the target
(``Transfer.armature``) with the root joints as its children, as Blender's exporter lays out a
rig. Joint TRS and keys stay in the source's armature frame (root translations scaled to the
target's size); the IBMs are written against the mesh's (world) frame, so glTF skinning puts the
bind pose exactly on the target. Which pose the nodes hold by default, and the one-key channels
that make every clip pose the joints it does not animate as the source does, follow
:mod:`cvp_rs.rest_pose`. Everything is written deterministically (same inputs → same
bytes).
"""

from __future__ import annotations

import os
import struct
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pygltflib as gl

from .rig import Rig

if TYPE_CHECKING:
    from .transfer import Transfer

ARRAY_BUFFER = 34962
ELEMENT_ARRAY_BUFFER = 34963


class _Blob:
    """Accumulates aligned buffer views and accessors."""

    def __init__(self, doc: gl.GLTF2):
        self.doc = doc
        self.data = bytearray()

    def view(self, raw: bytes, target: int | None = None) -> int:
        self.data += b"\0" * (-len(self.data) % 4)
        self.doc.bufferViews.append(
            gl.BufferView(buffer=0, byteOffset=len(self.data), byteLength=len(raw), target=target)
        )
        self.data += raw
        return len(self.doc.bufferViews) - 1

    def accessor(
        self,
        a: np.ndarray,
        kind: str,
        target: int | None = None,
        minmax: bool = False,
        normalized: bool | None = None,
    ) -> int:
        comp = {
            np.dtype("float32"): gl.FLOAT,
            np.dtype("uint32"): gl.UNSIGNED_INT,
            np.dtype("uint16"): gl.UNSIGNED_SHORT,
        }[a.dtype]
        a = np.ascontiguousarray(a)
        view = self.view(a.tobytes(), target)
        flat = a.reshape(len(a), -1)
        acc = gl.Accessor(bufferView=view, componentType=comp, count=len(a), type=kind, normalized=normalized)
        if minmax:
            acc.min = [float(x) for x in flat.min(axis=0)]
            acc.max = [float(x) for x in flat.max(axis=0)]
        self.doc.accessors.append(acc)
        return len(self.doc.accessors) - 1


def _vertex_normals(p: np.ndarray, f: np.ndarray) -> np.ndarray:
    fn = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
    n = np.zeros_like(p)
    for k in range(3):
        np.add.at(n, f[:, k], fn)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.where(length > 0, n / np.where(length > 0, length, 1), np.array([0.0, 1.0, 0.0]))
    return n.astype(np.float32)


def _read_source_json(path: str) -> tuple[dict[str, Any], list[bytes]]:
    """The JSON document and buffers of the source (GLB chunks, data URIs or files); plain json
    and struct, because pygltflib's dataclass decoding costs ~1 s on a textured character."""
    import base64
    import json
    from urllib.parse import unquote

    raw = Path(path).read_bytes()
    blob = b""
    if raw[:4] == b"glTF":
        off, doc = 12, {}
        while off + 8 <= len(raw):
            n, kind = struct.unpack_from("<I4s", raw, off)
            chunk = raw[off + 8 : off + 8 + n]
            if kind == b"JSON":
                doc = json.loads(chunk)
            elif kind == b"BIN\x00":
                blob = chunk
            off += 8 + n
    else:
        doc = json.loads(raw)
    buffers = []
    for b in doc.get("buffers", []):
        uri = b.get("uri")
        if uri is None:
            buffers.append(blob)
        elif uri.startswith("data:"):
            buffers.append(base64.b64decode(uri.split(",", 1)[1]))
        else:
            buffers.append((Path(path).parent / unquote(uri)).read_bytes())
    return doc, buffers


def _copy_material(doc: gl.GLTF2, blob: _Blob, tr: Transfer) -> int | None:
    """Copies the source material most of the target lands on, with its base colour texture."""
    # The faces the map landed on are the mapped source's: an envelope's, for a pieced source.
    src = tr.cross_map.source
    assert isinstance(src, Rig)
    faces = tr.cross_map.target_to_source.face
    faces = faces[faces >= 0]
    if not len(faces):
        return None
    part = np.bincount(src.face_part[faces], minlength=len(src.parts)).argmax()
    mat_index = src.parts[part].material
    if mat_index < 0:
        return None
    sdoc, buffers = _read_source_json(src.path)
    m = sdoc["materials"][mat_index]
    pbr = m.get("pbrMetallicRoughness", {})
    out = gl.Material(
        name=m.get("name"),
        doubleSided=m.get("doubleSided", False),
        alphaMode=m.get("alphaMode", "OPAQUE"),
        alphaCutoff=m.get("alphaCutoff"),
        pbrMetallicRoughness=gl.PbrMetallicRoughness(
            baseColorFactor=pbr.get("baseColorFactor", [1.0, 1.0, 1.0, 1.0]),
            metallicFactor=pbr.get("metallicFactor", 1.0),
            roughnessFactor=pbr.get("roughnessFactor", 1.0),
        ),
    )
    tex = pbr.get("baseColorTexture")
    if tex is not None and tr.uv is not None and tex.get("texCoord", 0) == 0:
        stex = sdoc["textures"][tex["index"]]
        img = sdoc["images"][stex["source"]]
        data = None
        if "bufferView" in img:
            bv = sdoc["bufferViews"][img["bufferView"]]
            start = bv.get("byteOffset", 0)
            data = buffers[bv["buffer"]][start : start + bv["byteLength"]]
        elif "uri" in img:
            import base64
            from urllib.parse import unquote

            uri = img["uri"]
            if uri.startswith("data:"):
                data = base64.b64decode(uri.split(",", 1)[1])
            else:
                data = (Path(src.path).parent / unquote(uri)).read_bytes()
        if data is not None:
            mime = img.get("mimeType") or ("image/jpeg" if data[:2] == b"\xff\xd8" else "image/png")
            doc.images.append(
                gl.Image(bufferView=blob.view(bytes(data)), mimeType=mime, name=img.get("name"))
            )
            sampler = None
            if "sampler" in stex:
                sm = sdoc["samplers"][stex["sampler"]]
                doc.samplers.append(
                    gl.Sampler(
                        magFilter=sm.get("magFilter"),
                        minFilter=sm.get("minFilter"),
                        wrapS=sm.get("wrapS", 10497),
                        wrapT=sm.get("wrapT", 10497),
                    )
                )
                sampler = len(doc.samplers) - 1
            doc.textures.append(gl.Texture(source=len(doc.images) - 1, sampler=sampler))
            out.pbrMetallicRoughness.baseColorTexture = gl.TextureInfo(
                index=len(doc.textures) - 1, texCoord=0
            )
    doc.materials.append(out)
    return len(doc.materials) - 1


def write_transfer(tr: Transfer) -> bytes:
    from .geometry import matrix_to_quat
    from .rest_pose import fill_channels, map_values, node_pose, root_translation_scale

    src, tgt = tr.source, tr.target
    doc = gl.GLTF2(asset=gl.Asset(generator="cvp-rs", version="2.0"))
    doc.buffers.append(gl.Buffer())
    blob = _Blob(doc)

    # Output vertices: the target's own, then copies split along UV seams (same position,
    # normal and weights as the vertex they copy).
    src_of = tr.vertex_of_output
    pos = tgt.positions[src_of].astype(np.float32)
    faces = tr.faces.astype(np.uint32)
    attrs = gl.Attributes(
        POSITION=blob.accessor(pos, gl.VEC3, ARRAY_BUFFER, minmax=True),
        NORMAL=blob.accessor(_vertex_normals(tgt.positions, tgt.faces)[src_of], gl.VEC3, ARRAY_BUFFER),
    )
    if tr.uv is not None:
        attrs.TEXCOORD_0 = blob.accessor(tr.uv.astype(np.float32), gl.VEC2, ARRAY_BUFFER)
    wj, ww = tr.weight_joints[src_of], tr.weights[src_of]
    attrs.JOINTS_0 = blob.accessor(wj[:, :4].astype(np.uint16), gl.VEC4, ARRAY_BUFFER)
    attrs.WEIGHTS_0 = blob.accessor(ww[:, :4].astype(np.float32), gl.VEC4, ARRAY_BUFFER)
    if ww.shape[1] > 4:
        attrs.JOINTS_1 = blob.accessor(wj[:, 4:8].astype(np.uint16), gl.VEC4, ARRAY_BUFFER)
        attrs.WEIGHTS_1 = blob.accessor(ww[:, 4:8].astype(np.float32), gl.VEC4, ARRAY_BUFFER)
    indices = blob.accessor(faces.reshape(-1), gl.SCALAR, ELEMENT_ARRAY_BUFFER, minmax=True)
    material = _copy_material(doc, blob, tr)
    doc.meshes.append(
        gl.Mesh(
            name=os.path.splitext(os.path.basename(tgt.path))[0],
            primitives=[gl.Primitive(attributes=attrs, indices=indices, material=material)],
        )
    )

    parents = src.joint_parents
    world_bind = tr.armature[None] @ tr.bind
    # The nodes' default pose is the bind pose or the source's rest pose (cvp_rs.rest_pose); keys
    # map against the bind offsets in the armature frame (before the similarity).
    t_node, q_node, s_node = node_pose(tr)
    rho = root_translation_scale(tr)
    src_t = src.bind_local_trs()[0]
    first = 1
    doc.nodes.append(gl.Node(name=doc.meshes[0].name, mesh=0, skin=0))
    for j in range(src.joint_count):
        kids = [first + c for c in range(src.joint_count) if parents[c] == j]
        q = q_node[j] / np.linalg.norm(q_node[j])
        doc.nodes.append(
            gl.Node(
                name=src.joint_names[j],
                translation=t_node[j].tolist(),
                rotation=q.tolist(),
                scale=s_node[j].tolist(),
                children=kids or None,
            )
        )
    ibm = np.linalg.inv(world_bind)
    ibm[:, 3, :] = [0.0, 0.0, 0.0, 1.0]  # exact last row, as glTF requires
    ibm_acc = blob.accessor(ibm.transpose(0, 2, 1).reshape(-1, 16).astype(np.float32), gl.MAT4)
    roots = [first + j for j in range(src.joint_count) if parents[j] < 0]
    doc.skins.append(
        gl.Skin(
            joints=[first + j for j in range(src.joint_count)],
            inverseBindMatrices=ibm_acc,
            # Not the Armature node: Blender 5.0's importer mis-poses rigs whose skin.skeleton is a
            # non-joint ancestor (Husky → koala: up to 3.6× the diagonal off, against < 1e-4 without).
            skeleton=roots[0] if len(roots) == 1 else None,
            name="skin",
        )
    )
    a = tr.armature
    sc = float(np.cbrt(np.linalg.det(a[:3, :3])))
    doc.nodes.append(
        gl.Node(
            name="Armature",
            translation=a[:3, 3].tolist(),
            rotation=matrix_to_quat(a[:3, :3] / sc).tolist(),
            scale=[sc, sc, sc],
            children=roots,
        )
    )
    doc.scenes.append(gl.Scene(nodes=[0, len(doc.nodes) - 1]))
    doc.scene = 0

    skipped = filled = 0
    for clip in src.clips:
        if clip.name not in tr.clips:
            continue
        anim = gl.Animation(name=clip.name)

        def channel(
            joint: int,
            path: str,
            times: np.ndarray,
            vals: np.ndarray,
            interpolation: str,
            anim: gl.Animation = anim,
        ) -> None:
            inp = blob.accessor(times.astype(np.float32), gl.SCALAR, minmax=True)
            kind = gl.VEC4 if path == "rotation" else gl.VEC3
            out = blob.accessor(vals.astype(np.float32), kind)
            anim.samplers.append(gl.AnimationSampler(input=inp, output=out, interpolation=interpolation))
            anim.channels.append(
                gl.AnimationChannel(
                    sampler=len(anim.samplers) - 1,
                    target=gl.AnimationChannelTarget(node=first + joint, path=path),
                )
            )

        for ch in clip.channels:
            if ch.joint < 0 or ch.path == "weights":
                skipped += 1
                continue
            cubic = ch.interpolation == "CUBICSPLINE"
            vals = map_values(tr, ch.joint, ch.path, ch.values, cubic, t_node, src_t, rho)
            if ch.path == "rotation" and not cubic:
                vals = vals / np.linalg.norm(vals, axis=1, keepdims=True)
            channel(ch.joint, ch.path, ch.times, vals, ch.interpolation)
        if anim.channels:
            starts = [float(ch.times[0]) for ch in clip.channels if ch.joint >= 0 and len(ch.times)]
            t0 = np.array([min(starts) if starts else 0.0])
            for joint, path, value in fill_channels(tr, clip, rho):
                channel(joint, path, t0, value[None], "LINEAR")
                filled += 1
            doc.animations.append(anim)
    tr.report["channels_skipped"] = skipped
    tr.report["channels_filled"] = filled
    tr.report["root_translation_scale"] = rho

    doc.buffers[0].byteLength = len(blob.data)
    doc.set_binary_blob(bytes(blob.data))
    parts = doc.save_to_bytes()
    data = b"".join(parts)
    assert struct.unpack_from("<I", data, 8)[0] == len(data)
    return data
