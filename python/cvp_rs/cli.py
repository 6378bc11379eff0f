"""The `cvp-rs` command line. Errors print one line naming the file and item, exit code 2."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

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


def _progress(quiet: bool):
    start = time.perf_counter()
    step = [0]

    def log(msg: str) -> None:
        step[0] += 1
        if not quiet:
            print(f"[{time.perf_counter() - start:6.2f}s] {msg}", file=sys.stderr, flush=True)

    return log


def _run_transfer(source, target, features, out, *, max_influences, clips, report, quiet) -> int:
    from .transfer import report_json, transfer

    log = _progress(quiet)
    tr = transfer(source, target, features, max_influences=max_influences, clips=clips, progress=log)
    path = tr.save(out)
    log(f"wrote {path} ({path.stat().st_size} bytes)")
    if report:
        from .transfer import write_atomic

        write_atomic(report, report_json(tr).encode())
        log(f"wrote report {report}")
    outside = tr.report["joints_outside_target"]
    if outside:
        log(f"note: {len(outside)} joint(s) landed outside the target: {', '.join(outside)}")
    return 0


def _cmd_transfer(args: argparse.Namespace) -> int:
    clips = [c for c in args.clips.split(",") if c] if args.clips else None
    return _run_transfer(
        args.source,
        args.target,
        args.features,
        args.output,
        max_influences=args.max_influences,
        clips=clips,
        report=args.report,
        quiet=args.quiet,
    )


def _cmd_demo(args: argparse.Namespace) -> int:
    from .examples import example_path

    out = Path(args.output)
    report = out.with_suffix(".report.json")
    code = _run_transfer(
        example_path("source"),
        example_path("target"),
        example_path("features"),
        out,
        max_influences=4,
        clips=None,
        report=report,
        quiet=args.quiet,
    )
    print(f"demo: {out} (the SMPL body rigged and animated with the knight's skeleton and 12 clips)")
    print(f"      report: {report}; models and licences: {example_path('attribution')}")
    return code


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
    p = sub.add_parser(
        "transfer", help="rig and animate TARGET with the skeleton, weights, UVs and clips of SOURCE"
    )
    p.add_argument("source", help="rigged, animated glTF (.glb/.gltf)")
    p.add_argument("target", help="static mesh (OBJ, PLY, STL, OFF, glTF)")
    p.add_argument("--features", required=True, help="cvp-features/1 JSON with the corresponding points")
    p.add_argument("-o", "--output", required=True, help="output .glb")
    p.add_argument(
        "--max-influences", type=int, choices=(4, 8), default=4, help="joints per vertex (8 uses JOINTS_1)"
    )
    p.add_argument("--clips", help="comma-separated clip names to keep (default: all)")
    p.add_argument("--report", help="write a JSON report (timings, joints outside the target, stage stats)")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(run=_cmd_transfer)
    p = sub.add_parser("demo", help="transfer the bundled knight onto the bundled SMPL body")
    p.add_argument("-o", "--output", default="cvp-demo.glb", help="output .glb (default: cvp-demo.glb)")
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
