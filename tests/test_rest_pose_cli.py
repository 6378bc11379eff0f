"""`cvp-rs transfer --rest / --normalize-pose / --no-rest-correction` and the batch options
`rest`, `normalize_pose`, `rest_correction` (issue 25): each reaches the transfer and its report,
the CLI prints the largest corrections and the notes, bad values exit 2 with one line."""

from __future__ import annotations

import contextlib
import io
import json

import cvp_rs
import numpy as np
import pytest
from cvp_rs import cli, rest_pose
from cvp_rs.batch import _check_options, input_hash, read_manifest
from cvp_rs.cli import main
from cvp_rs.pose import posed_positions
from data_paths import FEATURES, SOURCES, TARGETS

pytestmark = pytest.mark.needs_data

SOURCE = SOURCES / "Fox.glb"
#: The static Husky sits up with its hind legs off the ground: far from the Fox's rest pose.
TARGET = TARGETS / "Quaternius_Husky_static.obj"
FEATS = FEATURES / "Fox__Quaternius_Husky_static.json"
_ARGV = ["transfer", str(SOURCE), str(TARGET), "--features", str(FEATS)]


def test_the_cli_knows_the_rest_modes_of_the_library():
    assert cli.REST_MODES == rest_pose.REST_MODES
    assert cli.REFINE_MODES == rest_pose.REFINE_MODES


def test_refine_pose_maps_twice_and_reports_it(tmp_path, capsys):
    """--refine-pose always: a second pass is reported (passes, its time, the first pass's largest
    correction) and its mapping line logged; a bad mode exits 2."""
    _, rep, err = _transfer(tmp_path, capsys, "--refine-pose", "always")
    rp = rep["rest_pose"]
    assert rp["passes"] == 2 and rp["first_pass_largest_degrees"] > 0
    assert rep["times"]["refine_pose"] > 0
    assert "mapping again against the target re-posed" in err
    one = _transfer(tmp_path, capsys, name="one")[1]
    assert one["rest_pose"]["passes"] == 1 and one["times"]["refine_pose"] == 0
    with pytest.raises(SystemExit) as e:
        main([*_ARGV, "-o", "x.glb", "--refine-pose", "x"])
    assert e.value.code == 2


def _transfer(tmp_path, capsys, *flags: str, name: str = "out"):
    out, report = tmp_path / f"{name}.glb", tmp_path / f"{name}.json"
    argv = [*_ARGV, "-o", str(out)]
    code = main([*argv, "--report", str(report), *flags])
    err = capsys.readouterr().err
    assert code == 0, err
    return cvp_rs.load_rig(out), json.loads(report.read_text()), err


def _default_pose(rig) -> np.ndarray:
    return rig.pose_from_local(rig.rest_translation, rig.rest_rotation, rig.rest_scale)


def _rel(a, b, rig) -> float:
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b), axis=1).max()) / float(
        np.linalg.norm(np.ptp(rig.positions, axis=0))
    )


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    """The default transfer through the CLI: (output rig, report, stderr)."""
    tmp = tmp_path_factory.mktemp("rest-cli")
    buf = io.StringIO()  # capsys is function-scoped: stderr by hand
    with contextlib.redirect_stderr(buf):
        out, report = tmp / "out.glb", tmp / "out.json"
        code = main([*_ARGV, "-o", str(out), "--report", str(report)])
    assert code == 0, buf.getvalue()
    return cvp_rs.load_rig(out), json.loads(report.read_text()), buf.getvalue()


def test_the_default_is_the_target_as_modelled_corrected(default_run):
    rig, report, err = default_run
    rp = report["rest_pose"]
    assert (rp["rest"], rp["normalized"], rp["corrected"]) == ("target", False, True)
    # The file shows its bind mesh (the target as modelled) when no clip plays.
    husky = cvp_rs.load_mesh(TARGET).positions
    assert _rel(rig.to_world(rig.positions[: len(husky)]), husky, rig) < 1e-6
    assert _rel(_default_pose(rig), rig.positions, rig) < 1e-6
    # A sitting target under a standing source: some bones turn by far more than 20 degrees.
    big = [c for c in rp["corrections"] if c["degrees"] > rest_pose.LARGE_CORRECTION_DEGREES]
    assert big and big == rp["corrections"][: len(big)], "largest first"
    lines = [ln for ln in err.splitlines() if "] rest pose: " in ln and "corrected by more than" in ln]
    assert len(lines) == 1, err
    named = ", ".join(f"{c['joint']} {c['degrees']:.1f}" for c in big[: cli.REST_LINE_BONES])
    assert lines[0].endswith(
        f"rest pose: {len(big)} bone{'s' if len(big) != 1 else ''} corrected by more than 20 deg: {named}"
        + (f", {len(big) - cli.REST_LINE_BONES} more" if len(big) > cli.REST_LINE_BONES else "")
    ), lines[0]


def test_rest_source_changes_only_the_default_pose(default_run, tmp_path, capsys):
    base, _, _ = default_run
    rig, report, err = _transfer(tmp_path, capsys, "--rest", "source")
    rp = report["rest_pose"]
    assert (rp["rest"], rp["normalized"], rp["corrected"]) == ("source", False, True)
    assert "; default pose: the source's rest pose" in err
    # The same bind mesh; with no clip the Husky stands like the Fox (far from how it sits) ...
    np.testing.assert_allclose(rig.positions, base.positions, atol=1e-9)
    assert _rel(_default_pose(rig), rig.positions, rig) > 0.05
    # ... and every clip poses it as the default run does.
    for c0, c in zip(base.clips, rig.clips):
        for t in np.linspace(0, c.duration, 4):
            a = base.to_world(posed_positions(base, c0, t))
            b = rig.to_world(posed_positions(rig, c, t))
            assert _rel(a, b, rig) < 1e-4, (c.name, t)


def test_normalize_pose_writes_the_re_posed_mesh(default_run, tmp_path, capsys):
    base, _, _ = default_run
    rig, report, err = _transfer(tmp_path, capsys, "--normalize-pose")
    rp = report["rest_pose"]
    assert (rp["rest"], rp["normalized"], rp["corrected"]) == ("target", True, True)
    assert "; bind mesh re-posed into the source's rest pose" in err
    # The bind mesh is the Husky re-posed: what --rest source shows with no clip.
    assert _rel(rig.positions, base.positions, rig) > 0.05
    src, _, _ = _transfer(tmp_path, capsys, "--rest", "source", name="src")
    assert _rel(rig.to_world(rig.positions), src.to_world(_default_pose(src)), rig) < 1e-4
    np.testing.assert_array_equal(rig.faces, base.faces)


def test_no_rest_correction_is_the_old_transfer(default_run, tmp_path, capsys):
    base, base_report, _ = default_run
    rig, report, err = _transfer(tmp_path, capsys, "--no-rest-correction")
    rp = report["rest_pose"]
    assert (rp["rest"], rp["normalized"], rp["corrected"]) == ("target", False, False)
    assert all(c["degrees"] < 1e-6 for c in rp["corrections"]) and rp["corrections"]
    assert max(c["degrees"] for c in base_report["rest_pose"]["corrections"]) > 20
    assert "rest pose: not corrected (--no-rest-correction" in err
    # Uncorrected bind frames: the bones' bind orientations are the source's, the clips differ.
    assert not np.allclose(rig.inverse_bind_matrices, base.inverse_bind_matrices, atol=1e-6)


def test_quiet_prints_no_rest_pose_line(tmp_path, capsys):
    _, report, err = _transfer(tmp_path, capsys, "--quiet", "--rest", "source")
    assert report["rest_pose"]["rest"] == "source"
    assert err == ""


def test_each_note_is_printed_once(tmp_path, capsys, monkeypatch):
    """The report's rest-pose notes reach the user as `note:` lines (transfer logs them)."""
    import importlib

    tmod = importlib.import_module("cvp_rs.transfer")  # the module (cvp_rs.transfer is the function)
    real = tmod.correction_report

    def with_note(*a, **kw):
        entries, notes = real(*a, **kw)
        return entries, [*notes, "b_Tail02_013: corrected by 57.5 deg without a usable ring (test)"]

    monkeypatch.setattr(tmod, "correction_report", with_note)
    _, report, err = _transfer(tmp_path, capsys)
    assert report["rest_pose"]["notes"][-1].endswith("(test)")
    for note in report["rest_pose"]["notes"]:
        assert err.count(f"note: {note}\n") == 1, err


@pytest.mark.parametrize("value", ["tpose", "Source", ""])
def test_a_bad_rest_exits_2_with_one_line(tmp_path, capsys, value):
    out = tmp_path / "out.glb"
    argv = [*_ARGV, "-o", str(out), "--rest", value]
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    errors = [ln for ln in err.splitlines() if "error:" in ln]
    assert len(errors) == 1 and "--rest" in errors[0] and "target" in errors[0] and "source" in errors[0]
    assert not out.exists()


def test_the_help_says_what_a_user_sees(capsys):
    with pytest.raises(SystemExit):
        main(["transfer", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--rest {target,source}" in text and "when no clip plays" in text
    assert "--normalize-pose" in text and "--no-rest-correction" in text


# --- batch ----------------------------------------------------------------------------------------


def test_batch_options_default_and_parse():
    opts = _check_options("m.csv: line 2", {})
    assert (opts["rest"], opts["normalize_pose"], opts["rest_correction"]) == ("target", False, True)
    opts = _check_options(
        "m.csv: line 2", {"rest": "source", "normalize_pose": "yes", "rest_correction": "0"}
    )
    assert (opts["rest"], opts["normalize_pose"], opts["rest_correction"]) == ("source", True, False)


@pytest.mark.parametrize(
    ("option", "value", "words"),
    [
        ("rest", "tpose", ["rest must be one of target, source", "'tpose'"]),
        ("rest", 1, ["rest must be one of"]),
        ("normalize_pose", "maybe", ["normalize_pose must be true or false", "'maybe'"]),
        ("rest_correction", 0, ["rest_correction must be true or false"]),
        ("rest_pose", "source", ["unknown option(s) rest_pose"]),
    ],
)
def test_a_bad_batch_option_exits_2_naming_it(tmp_path, capsys, option, value, words):
    m = tmp_path / "m.json"
    m.write_text(json.dumps([{"target": str(TARGET), "features": str(FEATS), option: value}]))
    assert main(["batch", str(SOURCE), "--targets", str(m), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith("cvp-rs: error: ") and f"{m}: target 0" in err, err
    assert all(w in err for w in words), err
    assert not (tmp_path / "out" / "Quaternius_Husky_static.glb").exists()


def test_the_options_are_in_the_resume_hash():
    base = _check_options("x", {})
    keys = {input_hash(str(SOURCE), str(TARGET), str(FEATS), base)}
    for option, value in (("rest", "source"), ("normalize_pose", True), ("rest_correction", False)):
        keys.add(input_hash(str(SOURCE), str(TARGET), str(FEATS), _check_options("x", {option: value})))
    assert len(keys) == 4


def test_batch_gives_the_bytes_of_the_transfer_with_those_options(tmp_path):
    """A CSV manifest with the three options per target: each output is that single transfer."""
    m = tmp_path / "m.csv"
    m.write_text(
        "name,target,features,rest,normalize_pose,rest_correction\n"
        f"src,{TARGET},{FEATS},source,,\n"
        f"norm,{TARGET},{FEATS},,true,\n"
        f"old,{TARGET},{FEATS},,,false\n"
    )
    entries = read_manifest(m)
    assert [(e[3]["rest"], e[3]["normalize_pose"], e[3]["rest_correction"]) for e in entries] == [
        ("source", False, True),
        ("target", True, True),
        ("target", False, False),
    ]
    res = cvp_rs.batch(SOURCE, m, tmp_path / "out", jobs=1)
    assert res.ok, [r["error"] for r in res.failed]
    for name, kw in (
        ("src", {"rest": "source"}),
        ("norm", {"normalize_pose": True}),
        ("old", {"rest_correction": False}),
    ):
        want = cvp_rs.transfer(SOURCE, TARGET, FEATS, **kw).save(tmp_path / f"{name}_single.glb")
        assert (tmp_path / "out" / f"{name}.glb").read_bytes() == want.read_bytes(), name
        side = json.loads((tmp_path / "out" / f"{name}.batch.json").read_text())
        rp = side["report"]["rest_pose"]
        assert (rp["rest"], rp["normalized"], rp["corrected"]) == (
            kw.get("rest", "target"),
            kw.get("normalize_pose", False),
            kw.get("rest_correction", True),
        )
