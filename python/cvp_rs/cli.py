"""The `cvp-rs` command line. Errors print one line naming the file and item, exit code 2."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from . import __version__
from .errors import CvpError

if TYPE_CHECKING:
    from .envelope import EnvelopeMode, PartsMode
    from .rest_pose import RefineMode, RestMode
    from .results import MaxInfluences, RestPoseSummary

# cvp_rs.envelope's ENVELOPE_MODES and PARTS_RULES and cvp_rs.suggest's KINDS, here so that the
# parser imports no numpy (tests/test_envelope.py and tests/test_suggest.py check they agree).
ENVELOPE_MODES = ("auto", "always", "never")
PARTS_RULES = ("auto", "nearest", "rigid")
SUGGEST_KINDS = ("auto", "biped", "quadruped")
#: `transfer --features` value that finds the pairs first (a file of that name wins).
SUGGEST = "suggest"
# cvp_rs.proxy's PROXY_ABOVE and PROXY_VERTICES (tests/test_proxy.py checks they agree).
PROXY_ABOVE = 30_000
PROXY_VERTICES = 8_000
# cvp_rs.rest_pose's REST_MODES and REFINE_MODES (tests/test_rest_pose_cli.py checks they agree).
REST_MODES = ("target", "source")
REFINE_MODES = ("auto", "always", "never")
#: Bones named in the `rest pose:` line after a transfer (the largest corrections first).
REST_LINE_BONES = 5


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {v}")
    return v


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


def _progress(quiet: bool) -> Callable[[str], None]:
    start = time.perf_counter()
    step = [0]

    def log(msg: str) -> None:
        step[0] += 1
        if not quiet:
            print(f"[{time.perf_counter() - start:6.2f}s] {msg}", file=sys.stderr, flush=True)

    return log


def _run_transfer(
    source: str | os.PathLike[str],
    target: str | os.PathLike[str],
    features: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    max_influences: MaxInfluences,
    clips: list[str] | None,
    report: str | os.PathLike[str] | None,
    quiet: bool,
    preview: bool,
    complete: bool = True,
    envelope: EnvelopeMode = "auto",
    parts: PartsMode = "auto",
    proxy_above: int | None = PROXY_ABOVE,
    proxy_vertices: int = PROXY_VERTICES,
    rest: RestMode = "target",
    normalize_pose: bool = False,
    rest_correction: bool = True,
    refine_pose: RefineMode = "never",
) -> int:
    from .transfer import report_json, transfer

    log = _progress(quiet)
    if preview:
        _check_png(Path(out).with_suffix(".png"))
    src: Any = source
    tgt: Any = target
    pairs: Any = features
    if str(features) == SUGGEST and not Path(features).exists():
        from .rig import load_mesh, load_rig
        from .suggest import suggest_features

        src, tgt = load_rig(source), load_mesh(target)
        pairs = suggest_features(src, tgt)
        log(f"suggested the feature pairs: {pairs.notes[0]}")
        for w in pairs.warnings:
            print(f"warning: {w}", file=sys.stderr)
    tr = transfer(
        src,
        tgt,
        pairs,
        max_influences=max_influences,
        clips=clips,
        progress=log,
        complete=complete,
        envelope=envelope,
        parts=parts,
        proxy_above=proxy_above,
        proxy_vertices=proxy_vertices,
        rest=rest,
        normalize_pose=normalize_pose,
        rest_correction=rest_correction,
        refine_pose=refine_pose,
    )
    # transfer() itself logs each rest-pose note ("note: ...").
    log(rest_pose_line(tr.report["rest_pose"]))
    path = tr.save(out)
    log(f"wrote {path} ({path.stat().st_size} bytes)")
    if report:
        from .atomic import write_atomic

        write_atomic(report, report_json(tr).encode())
        log(f"wrote report {report}")
    if preview:
        from .preview import render_preview

        png = path.with_suffix(".png")
        pv = render_preview(path, source=tr.source, frames=4 if tr.clips else 0)
        pv.save(png)
        log(f"wrote preview {png} ({pv.image.shape[1]}x{pv.image.shape[0]})")
    outside = tr.report["joints_outside_target"]
    if outside:
        log(f"note: {len(outside)} joint(s) landed outside the target: {', '.join(outside)}")
    for flip in tr.report["patch_normal_mismatch"][:3]:
        log(
            f"note: base triangle ({', '.join(flip['features'])}) faces opposite ways on the two meshes "
            f"({flip['angle']:.0f} degrees apart): check those pairs (mirrored or misplaced)"
        )
    loose = tr.report["patch_area_mismatch"]
    for m in loose[:3]:
        log(
            f"note: base triangle ({', '.join(m['features'])}) covers {100 * m['source_share']:.1f} % of the "
            f"source and {100 * m['target_share']:.1f} % of the target: the correspondence is loose there; "
            "a feature pair inside it would pin it"
        )
    if len(loose) > 3:
        log(f"note: {len(loose) - 3} more such base triangle(s) in the report (patch_area_mismatch)")
    return 0


def rest_pose_line(rp: RestPoseSummary) -> str:
    """The one line the CLI prints about the rest pose: which bones were corrected most, and what
    the file shows when no clip plays."""
    from .rest_pose import LARGE_CORRECTION_DEGREES as LARGE

    if not rp["corrected"]:
        line = "rest pose: not corrected (--no-rest-correction: the source's bind orientations)"
    else:
        big = [c for c in rp["corrections"] if c["degrees"] > LARGE]
        if big:
            named = ", ".join(f"{c['joint']} {c['degrees']:.1f}" for c in big[:REST_LINE_BONES])
            more = f", {len(big) - REST_LINE_BONES} more" if len(big) > REST_LINE_BONES else ""
            bones = f"{len(big)} bone{'s' if len(big) != 1 else ''}"
            line = f"rest pose: {bones} corrected by more than {LARGE:g} deg: {named}{more}"
        elif rp["corrections"]:
            top = rp["corrections"][0]
            line = (
                f"rest pose: no bone corrected by more than {LARGE:g} deg "
                f"(largest {top['joint']} {top['degrees']:.1f})"
            )
        else:
            line = "rest pose: no bones"
    if rp["normalized"]:
        line += "; bind mesh re-posed into the source's rest pose"
    elif rp["rest"] == "source":
        line += "; default pose: the source's rest pose"
    return line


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
        preview=args.preview,
        complete=not args.no_complete,
        envelope=args.envelope,
        parts=args.parts,
        proxy_above=None if args.full_resolution else args.proxy_above,
        proxy_vertices=args.proxy_vertices,
        rest=args.rest,
        normalize_pose=args.normalize_pose,
        rest_correction=not args.no_rest_correction,
        refine_pose=args.refine_pose,
    )


def _features_inputs(args: argparse.Namespace, what: str) -> tuple[Path, Callable[[str], None], Any, Any]:
    """The output path (checked: .json, and the --preview .png), the progress log, and the two
    characters loaded, pieced ones as their envelope stand-ins (as transfer maps them)."""
    from .envelope import with_envelopes
    from .errors import FileFormatError
    from .rig import Mesh, Rig, load_any

    out = Path(args.output)
    if out.suffix.lower() != ".json":
        raise FileFormatError(f"{out}: the {what} feature file must be a .json file")
    if args.preview:
        _check_png(Path(args.preview))
    log = _progress(args.quiet)
    src = load_any(args.source, prefer_rig=True)
    tgt = load_any(args.target, prefer_rig=False)
    log(f"loaded {os.path.basename(src.path)} and {os.path.basename(tgt.path)}")
    if isinstance(src, Rig) and isinstance(tgt, Mesh):
        src, tgt, _ = with_envelopes(src, tgt, "auto", log)
    return out, log, src, tgt


def _features_outputs(
    args: argparse.Namespace, fp: Any, src: Any, tgt: Any, out: Path, log: Callable[[str], None]
) -> int:
    from .complete import save_features

    path = save_features(fp, src, tgt, out)
    log(f"wrote {path} ({len(fp)} pairs)")
    if args.preview:
        from .preview import render_pairs

        render_pairs(src, tgt, fp).save(args.preview)
        log(f"wrote preview {args.preview}")
    return 0


def _cmd_features_suggest(args: argparse.Namespace) -> int:
    from .suggest import suggest_features

    out, log, src, tgt = _features_inputs(args, "suggested")
    fp = suggest_features(src, tgt, kind=args.kind, features=args.features)
    for note in fp.notes:
        log(note)
    for name, c, why in zip(fp.names, fp.confidence, fp.reasons):
        log(f"  {name}: confidence {c:.2f}: {why}")
    for w in fp.warnings:
        print(f"warning: {w}", file=sys.stderr)
    return _features_outputs(args, fp, src, tgt, out, log)


def _cmd_features_complete(args: argparse.Namespace) -> int:
    from .complete import complete_features

    out, log, src, tgt = _features_inputs(args, "completed")
    fp = complete_features(src, tgt, args.features, spacing=args.spacing)
    given = sum(1 for a in fp.added if not a)
    log(f"registered and completed: {len(fp) - given} pairs added to the {given} given")
    for name, why in zip(fp.names, fp.added):
        if why:
            log(f"  + {name}: {why}")
    if args.verbose:
        for sk in fp.skipped:
            log(f"  - {sk['name']} skipped: {sk['reason']}")
    return _features_outputs(args, fp, src, tgt, out, log)


def _check_png(path: Path) -> None:
    from .errors import FileFormatError

    if path.suffix.lower() != ".png":
        raise FileFormatError(f"{path}: the preview must be a .png file")
    if not path.parent.exists():
        raise FileFormatError(f"{path}: cannot write: directory {path.parent} does not exist")


def _cmd_preview(args: argparse.Namespace) -> int:
    from .preview import render_preview

    out = Path(args.output)
    _check_png(out)
    log = _progress(args.quiet)
    pv = render_preview(
        args.rig,
        source=args.source,
        joint=args.joint,
        frames=args.frames,
        clip=args.clip,
        panel_width=args.panel_width,
        up=args.up,
        facing=args.facing,
    )
    pv.save(out)
    log(f"wrote preview {out} ({pv.image.shape[1]}x{pv.image.shape[0]}, {len(pv.panels)} panels)")
    return 0


def _cmd_batch(args: argparse.Namespace) -> int:
    from .batch import batch

    log = _progress(args.quiet)
    res = batch(
        args.source,
        args.targets,
        args.output,
        jobs=args.jobs,
        engine=args.engine,
        scheduler=args.scheduler,
        resume=args.resume,
        preview=args.preview,
        progress=log,
        progress_bar=not args.quiet,
    )
    counts = {s: sum(r["status"] == s for r in res.items) for s in ("ok", "resumed", "failed")}
    rate = len(res.items) / res.time_s * 60 if res.time_s > 0 else 0.0
    log(
        f"done: {counts['ok']} ok, {counts['resumed']} up to date, {counts['failed']} failed "
        f"of {len(res.items)} in {res.time_s:.1f} s ({rate:.1f} targets/min)"
    )
    for r in res.failed:
        print(f"failed: {r['name']}: {r['error']}", file=sys.stderr)
    log(f"wrote {res.summary_json} and {res.summary_csv}")
    return 1 if res.failed else 0


def _cmd_crowd(args: argparse.Namespace) -> int:
    from .crowd import crowd

    log = _progress(args.quiet)
    if args.preview:
        _check_png(Path(args.output).with_suffix(".png"))
    res = crowd(
        args.rigs,
        args.output,
        layout=args.layout,
        spacing=args.spacing,
        clip=args.clip,
        time_offset=args.time_offset,
        seed=args.seed,
        progress=log,
    )
    log(
        f"wrote {res.path} ({res.path.stat().st_size} bytes): {len(res.clones)} clones, "
        f"animations {', '.join(res.animations) or 'none'}"
    )
    if args.preview:
        from .crowd import render_crowd

        png = Path(args.output).with_suffix(".png")
        pv = render_crowd(res, time=args.preview_time, clip=args.clip)
        pv.save(png)
        log(f"wrote preview {png} ({pv.image.shape[1]}x{pv.image.shape[0]})")
    return 0


#: What the demo writes into its folder (``cvp-rs demo -o DIR``).
DEMO_NAME = "knight_on_smpl"
DEMO_FILES = tuple(DEMO_NAME + ext for ext in (".glb", ".png", ".report.json"))


def _cmd_demo(args: argparse.Namespace) -> int:
    from .errors import FileFormatError
    from .examples import example_path

    folder = Path(args.output)
    if folder.suffix.lower() == ".glb":
        raise FileFormatError(
            f"{folder}: -o names the demo's folder (it writes {', '.join(DEMO_FILES)} into it), not a .glb"
        )
    if folder.exists() and not folder.is_dir():
        raise FileFormatError(f"{folder}: cannot write the demo there: it is a file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise FileFormatError(f"{folder}: cannot create the demo folder: {e.strerror}") from None
    out = folder / DEMO_FILES[0]
    report = folder / DEMO_FILES[2]
    code = _run_transfer(
        example_path("source"),
        example_path("target"),
        example_path("features"),
        out,
        max_influences=4,
        clips=None,
        report=report,
        quiet=args.quiet,
        preview=True,
    )
    print(f"demo: wrote {folder}{os.sep}")
    print(f"  {out}  the SMPL body rigged and animated with the knight's skeleton and 12 clips")
    print(f"  {out.with_suffix('.png')}  preview: weights, bones, 4 walk frames, the knight below")
    print(f"  {report}  timings, joints outside the target, stage statistics")
    print(f"  models and licences: {example_path('attribution')}")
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
    p.add_argument(
        "--features",
        required=True,
        help=f"cvp-features/1 JSON with the corresponding points, or '{SUGGEST}' to find them first "
        "(as `features suggest` does, for standing bipeds and quadrupeds)",
    )
    p.add_argument("-o", "--output", required=True, help="output .glb")
    p.add_argument(
        "--max-influences", type=int, choices=(4, 8), default=4, help="joints per vertex (8 uses JOINTS_1)"
    )
    p.add_argument("--clips", help="comma-separated clip names to keep (default: all)")
    p.add_argument("--report", help="write a JSON report (timings, joints outside the target, stage stats)")
    p.add_argument(
        "--preview", action="store_true", help="also write OUT.png: weights, bones and 4 posed frames"
    )
    p.add_argument(
        "--no-complete",
        action="store_true",
        help="use the given feature pairs exactly (default: complete them first, see `features complete`)",
    )
    p.add_argument(
        "--envelope",
        choices=ENVELOPE_MODES,
        default="auto",
        help="map characters made of pieces through one envelope around them: auto (when no part "
        "covers the character), always, never",
    )
    p.add_argument(
        "--parts",
        choices=PARTS_RULES,
        default="auto",
        help="weights of target parts off the mapped surface: nearest (closest surface point), rigid "
        "(one joint per part), auto (rigid for small or enclosed parts)",
    )
    p.add_argument(
        "--proxy-above",
        type=_positive_int,
        default=PROXY_ABOVE,
        metavar="N",
        help=f"map a character with more than N main-surface vertices through a decimated proxy "
        f"(default {PROXY_ABOVE}); weights, UVs and joints are still computed on the full mesh",
    )
    p.add_argument(
        "--proxy-vertices",
        type=_positive_int,
        default=PROXY_VERTICES,
        metavar="N",
        help=f"vertices of such a proxy (default {PROXY_VERTICES}; at least 100)",
    )
    p.add_argument(
        "--full-resolution", action="store_true", help="never use a proxy (slow above ~50k vertices)"
    )
    p.add_argument(
        "--rest",
        choices=REST_MODES,
        default="target",
        help="the pose a viewer shows when no clip plays: target (the target as modelled, the "
        "default) or source (the target re-posed into the source's T-/A-pose); clips play the same",
    )
    p.add_argument(
        "--normalize-pose",
        action="store_true",
        help="re-pose the target's vertices into the source's rest pose and write that as the mesh "
        "(bind and default pose; same weights, faces and UVs)",
    )
    p.add_argument(
        "--no-rest-correction",
        action="store_true",
        help="keep the source's bind orientations (no per-bone rest-pose correction): right only for "
        "a target modelled in the source's rest pose; a target in another pose adds the difference "
        "to every frame",
    )
    p.add_argument(
        "--refine-pose",
        choices=REFINE_MODES,
        default="never",
        help="map a target in another pose a second time, against itself re-posed into the source's "
        "rest pose (about twice the time; closer on strongly posed targets): always, auto (when the "
        "mean correction exceeds 15 deg) or never (the default)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(run=_cmd_transfer)
    p = sub.add_parser("features", help="work on feature-pair files")
    fsub = p.add_subparsers(dest="features_command", required=True)
    p = fsub.add_parser(
        "complete",
        help="add pairs where the base domain needs them (limb tips, junctions, both sides of bends)",
    )
    p.add_argument("source", help="rigged glTF (.glb/.gltf)")
    p.add_argument("target", help="static mesh (OBJ, PLY, STL, OFF, glTF)")
    p.add_argument("--features", required=True, help="cvp-features/1 JSON with the given pairs (at least 4)")
    p.add_argument("-o", "--output", required=True, help="output .json: the given pairs, then the added ones")
    p.add_argument("--preview", help="also write this .png: both meshes with the pairs numbered")
    p.add_argument(
        "--spacing", type=float, default=0.05, help="smallest distance between two pairs, x the bbox diagonal"
    )
    p.add_argument("--verbose", action="store_true", help="also list the proposals skipped, and why")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(run=_cmd_features_complete)
    p = fsub.add_parser(
        "suggest",
        help="find feature pairs automatically on a standing biped or quadruped pair (head, hands, "
        "feet; nose, tail, paws, ears)",
    )
    p.add_argument("source", help="rigged glTF (.glb/.gltf)")
    p.add_argument("target", help="static mesh (OBJ, PLY, STL, OFF, glTF), in any axes, scale and facing")
    p.add_argument("-o", "--output", required=True, help="output .json: the pairs with confidence and reason")
    p.add_argument("--preview", help="also write this .png: both meshes with the pairs numbered")
    p.add_argument(
        "--kind", choices=SUGGEST_KINDS, default="auto", help="biped, quadruped, or auto (from the shapes)"
    )
    p.add_argument("--features", help="a few given pairs (kept as given; they decide the target's frame)")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(run=_cmd_features_suggest)
    p = sub.add_parser(
        "preview", help="draw a rigged glTF: shaded mesh, bones, weights as colours, posed frames"
    )
    p.add_argument("rig", help="rigged glTF (.glb/.gltf), e.g. the output of `cvp-rs transfer`")
    p.add_argument("-o", "--output", required=True, help="output .png")
    p.add_argument("--source", help="the source rig: its posed frames are drawn below the rig's")
    p.add_argument(
        "--joint", help="draw this joint's weights as a heat map (default: dominant joint colours)"
    )
    p.add_argument("--frames", type=int, default=0, help="add a strip of N posed frames (0-24, default 0)")
    p.add_argument("--clip", help="clip to pose (default: a walk, else a run, else the first clip)")
    p.add_argument("--panel-width", type=int, default=360, help="pixels per frame panel (120-1200)")
    p.add_argument(
        "--up",
        help="the rig's up axis in its file: x, y, z, -x, -y or -z (default: the axis its feet are "
        "lowest along)",
    )
    p.add_argument(
        "--facing",
        help="the axis the rig faces: x, y, z, -x, -y or -z, perpendicular to up (default: from its "
        "joints named left and right)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(run=_cmd_preview)
    p = sub.add_parser(
        "batch", help="transfer SOURCE onto every target of a manifest, locally or on a Dask cluster"
    )
    p.add_argument("source", help="rigged, animated glTF (.glb/.gltf)")
    p.add_argument(
        "--targets",
        required=True,
        metavar="MANIFEST",
        help='CSV or JSON list of targets with their feature file (or "suggest") and options, or a '
        "folder of meshes with NAME.json beside each",
    )
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="folder for NAME.glb per target")
    p.add_argument("--jobs", type=int, help="worker processes (default: the core count)")
    p.add_argument("--engine", choices=("local", "dask"), default="local", help="process pool or Dask")
    p.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler (default: a LocalCluster)")
    p.add_argument("--resume", action="store_true", help="skip targets whose output is up to date")
    p.add_argument("--preview", action="store_true", help="also write OUTDIR/contact_sheet.png")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(run=_cmd_batch)
    p = sub.add_parser(
        "crowd", help="put cloned rigs into one glTF scene in formation, each with its own time offset"
    )
    p.add_argument("rigs", nargs="+", help="rigged glTF files (e.g. the outputs of `cvp-rs batch`)")
    p.add_argument("-o", "--output", required=True, help="output .glb")
    p.add_argument("--layout", choices=("grid", "circle", "random"), default="grid", help="formation")
    p.add_argument("--spacing", type=float, help="distance between neighbours (default: 1.5x the widest)")
    p.add_argument("--clip", help="the clip every clone plays (default: every clip they all have)")
    p.add_argument(
        "--time-offset",
        choices=("random", "stagger", "none"),
        default="random",
        help="each clone's clip start: random, stagger (evenly spread), none",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the random layout and offsets")
    p.add_argument("--preview", action="store_true", help="also write OUT.png: one frame of the crowd")
    p.add_argument("--preview-time", type=float, default=0.0, help="the frame's time in seconds")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(run=_cmd_crowd)
    p = sub.add_parser("demo", help="transfer the bundled knight onto the bundled SMPL body")
    p.add_argument(
        "-o",
        "--output",
        default="cvp-demo",
        metavar="DIR",
        help=f"folder to write {', '.join(DEMO_FILES)} into, created if missing (default: cvp-demo)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(run=_cmd_demo)
    return ap


def _join_negative_axes(argv: list[str]) -> list[str]:
    """`--up -z` → `--up=-z`: argparse takes a lone `-z` for an option and refuses the value."""
    out: list[str] = []
    for a in argv:
        if out and out[-1] in ("--up", "--facing") and a.lower() in ("-x", "-y", "-z"):
            out[-1] = f"{out[-1]}={a}"
        else:
            out.append(a)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(_join_negative_axes(list(sys.argv[1:] if argv is None else argv)))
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
