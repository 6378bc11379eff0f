"""The `cvp-rs` command line. Errors print one line naming the file and item, exit code 2."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from . import __version__
from .errors import CvpError


def _cmd_info(args: argparse.Namespace) -> int:
    from .info import describe, format_info

    for i, f in enumerate(args.files):
        d = describe(f)
        if args.json:
            print(json.dumps(d, indent=2))
        else:
            if i:
                print()
            print(format_info(d))
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from .examples import example_path
    from .features import load_features
    from .info import describe, format_info
    from .rig import load_mesh, load_rig

    src, tgt, feats = (example_path(k) for k in ("source", "target", "features"))
    log = (lambda *a: None) if args.quiet else (lambda *a: print(*a, file=sys.stderr))
    log(f"[1/3] source {src.name}")
    print(format_info(describe(src)))
    log(f"[2/3] target {tgt.name}")
    print()
    print(format_info(describe(tgt)))
    log(f"[3/3] features {feats.name}")
    pairs = load_features(feats, load_rig(src), load_mesh(tgt))
    print()
    print(f"{feats.name}: {len(pairs)} feature pairs snapped onto both main surfaces")
    print(
        f"  max snap distance: source {pairs.source_snap_distance.max():.3g}, "
        f"target {pairs.target_snap_distance.max():.3g}"
    )
    print("Attribution of the bundled models: see", example_path("attribution"))
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="cvp-rs",
        description="Skeleton-driven animation transfer by consistent volume parameterization.",
    )
    ap.add_argument("--version", action="version", version=f"cvp-rs {__version__}")
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("info", help="describe a rig or mesh: parts, vertices, topology, joints, clips")
    p.add_argument("files", nargs="+", help="glTF (.glb/.gltf), OBJ, PLY, STL or OFF files")
    p.add_argument("--json", action="store_true", help="print machine-readable JSON")
    p.set_defaults(run=_cmd_info)
    p = sub.add_parser("demo", help="run on the bundled example (source rig, target mesh, features)")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(run=_cmd_demo)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.run(args))
    except CvpError as e:
        print(f"cvp-rs: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("cvp-rs: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
