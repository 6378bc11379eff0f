"""Writes the seed inputs of the fuzz targets (rust/fuzz, tests/fuzz/): small files that reach
every branch of the readers a real model reaches, plus truncated and minimised variants.

    python tools/fuzz_seeds.py OUT_DIR      # writes OUT_DIR/{gltf,text_mesh,features}/

The campaign (benches/README.md, "Fuzzing") starts from these and the models in tests/data; the
committed corpus (tests/fuzz/corpus/) is what libFuzzer's -merge=1 kept of the campaign.
"""

from __future__ import annotations

import base64
import json
import struct
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
from gltf_edit import join_glb, split_glb  # noqa: E402

TETRA = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)]
TETRA_FACES = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]
IDENTITY = [1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0]


class Blob:
    """A BIN chunk built view by view, with the JSON entries that describe it."""

    def __init__(self) -> None:
        self.data = b""
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def add(self, raw: bytes, stride: int | None = None) -> int:
        self.data += b"\0" * (-len(self.data) % 4)
        view = {"buffer": 0, "byteOffset": len(self.data), "byteLength": len(raw)}
        if stride:
            view["byteStride"] = stride
        self.views.append(view)
        self.data += raw
        return len(self.views) - 1

    def accessor(self, fmt: str, rows: list, ctype: int, kind: str, **extra) -> int:
        raw = b"".join(struct.pack("<" + fmt, *(r if isinstance(r, (list, tuple)) else [r])) for r in rows)
        acc = {"bufferView": self.add(raw), "componentType": ctype, "count": len(rows), "type": kind}
        acc.update(extra)
        self.accessors.append(acc)
        return len(self.accessors) - 1


def rigged_glb() -> bytes:
    """A skinned tetrahedron on two joints, a rigid part below joint 1, normals, UVs, a morph
    target with a sparse accessor, and three clips (linear, step, cubic spline)."""
    b = Blob()
    pos = b.accessor("3f", TETRA, 5126, "VEC3", min=[0, 0, 0], max=[1, 1, 1])
    nrm = b.accessor("3f", [(0, 0, 1)] * 4, 5126, "VEC3")
    uv = b.accessor("2H", [(0, 0), (65535, 0), (0, 65535), (1, 1)], 5123, "VEC2", normalized=True)
    idx = b.accessor("H", [i for f in TETRA_FACES for i in f], 5123, "SCALAR")
    jnt = b.accessor("4B", [(0, 1, 0, 0)] * 4, 5121, "VEC4")
    wgt = b.accessor(
        "4B",
        [(255, 0, 0, 0), (128, 127, 0, 0), (0, 255, 0, 0), (255, 0, 0, 0)],
        5121,
        "VEC4",
        normalized=True,
    )
    ibm = b.accessor("16f", [IDENTITY, [*IDENTITY[:12], 0, -1, 0, 1]], 5126, "MAT4")
    sparse_idx = b.add(struct.pack("<2B", 1, 3))
    sparse_val = b.add(struct.pack("<6f", 0, 0.1, 0, 0, 0, 0.2))
    b.accessors.append(
        {
            "componentType": 5126,
            "count": 4,
            "type": "VEC3",
            "sparse": {
                "count": 2,
                "indices": {"bufferView": sparse_idx, "componentType": 5121},
                "values": {"bufferView": sparse_val},
            },
        }
    )
    morph = len(b.accessors) - 1
    times = b.accessor("f", [0.0, 0.5, 1.0], 5126, "SCALAR", min=[0], max=[1])
    rot = b.accessor("4f", [(0, 0, 0, 1), (0, 0.7071, 0, 0.7071), (0, 0, 0, 1)], 5126, "VEC4")
    tr = b.accessor("3f", [(0, 1, 0), (0, 2, 0), (0, 1, 0)], 5126, "VEC3")
    cubic = b.accessor("3f", [(0, 0, 0), (1, 1, 1), (0, 0, 0)] * 3, 5126, "VEC3")
    mw = b.accessor("f", [0.0, 1.0, 0.0], 5126, "SCALAR")
    small = b.accessor("3f", TETRA, 5126, "VEC3", min=[0, 0, 0], max=[1, 1, 1])
    strip = b.accessor("B", [0, 1, 2, 3], 5121, "SCALAR")
    doc = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0, 2]}],
        "nodes": [
            {"name": "root", "children": [1]},
            {"name": "arm", "translation": [0, 1, 0], "children": [3]},
            {"name": "body", "mesh": 0, "skin": 0},
            {"name": "hat", "mesh": 1, "matrix": [*IDENTITY[:12], 0, 0.5, 0, 1]},
        ],
        "skins": [{"joints": [0, 1], "inverseBindMatrices": ibm, "skeleton": 0}],
        "meshes": [
            {
                "name": "body",
                "primitives": [
                    {
                        "attributes": {
                            "POSITION": pos,
                            "NORMAL": nrm,
                            "TEXCOORD_0": uv,
                            "JOINTS_0": jnt,
                            "WEIGHTS_0": wgt,
                        },
                        "indices": idx,
                        "material": 0,
                        "targets": [{"POSITION": morph}],
                    }
                ],
                "weights": [0.0],
            },
            {"name": "hat", "primitives": [{"attributes": {"POSITION": small}, "indices": strip, "mode": 5}]},
        ],
        "materials": [{"name": "skin"}],
        "animations": [
            {
                "name": "wave",
                "samplers": [
                    {"input": times, "output": rot},
                    {"input": times, "output": tr, "interpolation": "STEP"},
                ],
                "channels": [
                    {"sampler": 0, "target": {"node": 1, "path": "rotation"}},
                    {"sampler": 1, "target": {"node": 1, "path": "translation"}},
                ],
            },
            {
                "samplers": [
                    {"input": times, "output": cubic, "interpolation": "CUBICSPLINE"},
                    {"input": times, "output": mw},
                ],
                "channels": [
                    {"sampler": 0, "target": {"node": 0, "path": "scale"}},
                    {"sampler": 1, "target": {"node": 2, "path": "weights"}},
                ],
            },
        ],
        "accessors": b.accessors,
        "bufferViews": b.views,
        "buffers": [{"byteLength": len(b.data)}],
    }
    return join_glb(doc, b.data)


def static_gltf() -> tuple[bytes, bytes]:
    """A static tetrahedron (fan mode, interleaved strided view) as .glb and as .gltf with a data
    URI."""
    b = Blob()
    inter = b"".join(struct.pack("<3f3f", *p, 0, 0, 1) for p in TETRA)
    view = b.add(inter, stride=24)
    b.accessors += [
        {
            "bufferView": view,
            "componentType": 5126,
            "count": 4,
            "type": "VEC3",
            "min": [0, 0, 0],
            "max": [1, 1, 1],
        },
        {"bufferView": view, "byteOffset": 12, "componentType": 5126, "count": 4, "type": "VEC3"},
    ]
    fan = b.accessor("I", [0, 1, 2, 3, 1], 5125, "SCALAR")
    doc = {
        "asset": {"version": "2.0"},
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "rotation": [0, 0, 0.7071, 0.7071], "scale": [2, 2, 2]}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "NORMAL": 1}, "indices": fan, "mode": 6}]}],
        "accessors": b.accessors,
        "bufferViews": b.views,
        "buffers": [{"byteLength": len(b.data)}],
    }
    glb = join_glb(doc, b.data)
    doc["buffers"] = [
        {
            "byteLength": len(b.data),
            "uri": "data:application/octet-stream;base64," + base64.b64encode(b.data).decode(),
        }
    ]
    return glb, json.dumps(doc).encode()


def gltf_seeds() -> dict[str, bytes]:
    rig = rigged_glb()
    glb, gltf = static_gltf()
    out = {"rigged.glb": rig, "static.glb": glb, "static.gltf": gltf}
    out["rigged_truncated.glb"] = rig[: len(rig) * 2 // 3]
    out["minimal.gltf"] = b'{"asset":{"version":"2.0"}}'
    fox = ROOT / "tests" / "data" / "sources" / "Fox.glb"
    if fox.exists():  # a real document's JSON, its binary chunk cut to nothing
        doc, _ = split_glb(fox.read_bytes())
        out["fox_json_only.glb"] = join_glb(doc, b"")
    return out


def text_mesh_seeds() -> dict[str, bytes]:
    obj = "# tetra\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nvt 0 0\nvn 0 0 1\n"
    obj += "f 1/1/1 3/1/1 2/1/1\nf 1//1 2//1 4//1\nf -4 -1 -2\nf 2 3 4 1\ng x\nusemtl m\n"
    off = "OFF\n# tetra\n4 4 6\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n4 1 2 3 0\n"
    coff = "COFF 4 2 0\n0 0 0 255 0 0 255\n1 0 0 0 255 0 255\n0 1 0 0 0 255 255\n1e-3 2.5E1 -0\n"
    coff += "3 0 1 2 1 1 1\n3 1 2 3\n"
    out = {
        "tetra.obj": obj,
        "tetra.off": off,
        "colour.off": coff,
        "obj_truncated.obj": obj[:40],
        "noff.off": "NOFF\n3 1\n0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 0 1\n3 0 1 2\n",
    }
    return {k: v.encode() for k, v in out.items()}


def feature_seeds() -> dict[str, bytes]:
    pairs = [{"name": f"p{i}", "source": i, "target": i} for i in range(4)]
    pairs[1]["source"] = [1.0, 0.0, 0.0]
    pairs[2]["target"] = [0, 1, 0.0]
    pairs[3]["added"] = "completion"
    out = {
        "indices.json": {"format": "cvp-features/1", "pairs": pairs},
        "unnamed.json": {
            "format": "cvp-features/1",
            "pairs": [{"source": i, "target": 3 - i} for i in range(4)],
        },
        "few.json": {"format": "cvp-features/1", "pairs": pairs[:2]},
    }
    return {k: json.dumps(v).encode() for k, v in out.items()}


def main() -> None:
    out = Path(sys.argv[1])
    for target, seeds in (
        ("gltf", gltf_seeds()),
        ("text_mesh", text_mesh_seeds()),
        ("features", feature_seeds()),
    ):
        d = out / target
        d.mkdir(parents=True, exist_ok=True)
        for name, data in seeds.items():
            (d / name).write_bytes(data)
        print(f"{d}: {len(seeds)} seeds, {sum(map(len, seeds.values()))} bytes")


if __name__ == "__main__":
    main()
