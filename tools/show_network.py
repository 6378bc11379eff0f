"""Debug picture of a cross-parameterization: both meshes coloured by patch, paths drawn.

python tools/show_network.py SOURCE TARGET FEATURES out.png
"""

from __future__ import annotations

import sys

import matplotlib

matplotlib.use("Agg")
import cvp_rs  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
from cvp_rs.cross import cross_parameterize  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402


def draw(ax, positions, faces, patch, paths, features, title, elev, azim):
    ok = patch >= 0
    tri = positions[faces[ok]]
    cmap = plt.get_cmap("tab20")
    colors = cmap((patch[ok] % 20) / 19.0)
    ax.add_collection3d(Poly3DCollection(tri, facecolors=colors, edgecolors="none", alpha=1.0))
    for p in paths:
        ax.plot(p[:, 0], p[:, 1], p[:, 2], "k-", lw=0.8)
    f = positions[features]
    ax.scatter(f[:, 0], f[:, 1], f[:, 2], c="r", s=8)
    lo, hi = positions.min(0), positions.max(0)
    c, r = (lo + hi) / 2, (hi - lo).max() / 2
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.view_init(elev=elev, azim=azim)
    ax.set_title(title, fontsize=8)
    ax.set_axis_off()


def main(src_path, tgt_path, feat_path, out):
    src = cvp_rs.load_rig(src_path) if src_path.endswith((".glb", ".gltf")) else cvp_rs.load_mesh(src_path)
    tgt = cvp_rs.load_mesh(tgt_path)
    cm = cross_parameterize(src, tgt, feat_path)
    fig = plt.figure(figsize=(12, 6), dpi=110)
    for k, (obj, patch, paths, feats, label) in enumerate(
        [
            (src, cm.source_patch, cm.source_paths, cm.pairs.source_vertex, "source"),
            (tgt, cm.target_patch, cm.target_paths, cm.pairs.target_vertex, "target"),
        ]
    ):
        for j, azim in enumerate((-60, 120)):
            ax = fig.add_subplot(2, 2, 1 + 2 * k + j, projection="3d")
            up = "y" if k == 1 else None
            draw(ax, obj.positions, obj.faces, patch, paths, feats, f"{label} azim {azim}", 15, azim)
            del up
    fig.tight_layout()
    fig.savefig(out)
    print(out, cm.stats["distortion"])


if __name__ == "__main__":
    main(*sys.argv[1:5])
