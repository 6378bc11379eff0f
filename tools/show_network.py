"""Debug picture of a cross-parameterization: both meshes from the front and the back, faces
coloured by patch (the same colour for corresponding patches), paths in black, features as dots.

python tools/show_network.py SOURCE TARGET FEATURES out.png
"""

from __future__ import annotations

import sys

import cvp_rs
from cvp_rs.preview import render_network


def main(src_path: str, tgt_path: str, feat_path: str, out: str) -> None:
    cm = cvp_rs.cross_parameterize(src_path, tgt_path, feat_path)
    render_network(cm).save(out)
    print(out, cm.stats["distortion"])


if __name__ == "__main__":
    main(*sys.argv[1:5])
