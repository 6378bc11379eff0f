"""The TypedDicts of cvp_rs.results name exactly the keys the code produces, recursively.

Each check fails when either side drifts: a key the code adds that the class lacks, a key the
class promises that the code does not produce, or a value of another type.
"""

from __future__ import annotations

import typing
from typing import Any, Literal, Union

import cvp_rs
import pytest
from cvp_rs import results
from cvp_rs.info import describe
from data_paths import pair_files

PAIR = "Fox__Quaternius_Husky_static.json"


def _is_typeddict(tp: object) -> bool:
    # typing.is_typeddict is 3.10+.
    return isinstance(tp, type) and issubclass(tp, dict) and hasattr(tp, "__required_keys__")


def check_shape(value: object, tp: Any, where: str = "", *, complete: bool = True) -> None:
    """Asserts that `value` has the shape of the type `tp`; for TypedDicts the keys are all of the
    class's keys (`complete`) or its required keys plus some of the optional ones."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if _is_typeddict(tp):
        assert isinstance(value, dict), f"{where}: expected a dict for {tp.__name__}, got {type(value)}"
        hints = typing.get_type_hints(tp)
        keys, known = set(value), set(hints)
        assert keys <= known, f"{where}: keys not in {tp.__name__}: {sorted(keys - known)}"
        want = known if complete else set(tp.__required_keys__)
        assert want <= keys, f"{where}: {tp.__name__} keys the code did not produce: {sorted(want - keys)}"
        for k in sorted(keys):
            check_shape(value[k], hints[k], f"{where}.{k}", complete=complete)
    elif origin is Union:
        assert any(_fits(value, a) for a in args), f"{where}: {value!r} is none of {args}"
        for a in args:
            if _fits(value, a):
                check_shape(value, a, where, complete=complete)
                break
    elif origin is Literal:
        assert value in args, f"{where}: {value!r} not in {args}"
    elif origin in (list, tuple):
        assert isinstance(value, origin), f"{where}: expected {origin.__name__}, got {type(value)}"
        item = args[0]
        for i, v in enumerate(value):
            check_shape(v, item, f"{where}[{i}]", complete=complete)
    else:
        assert _fits(value, tp), f"{where}: {value!r} ({type(value).__name__}) is not {tp}"


def _fits(value: object, tp: Any) -> bool:
    if tp is type(None):
        return value is None
    if tp is float:  # an int is a float to a type checker
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if tp is bool:
        return isinstance(value, bool)
    if tp is str:
        return isinstance(value, str)
    if _is_typeddict(tp):
        return isinstance(value, dict)
    origin = typing.get_origin(tp)
    return isinstance(value, origin or tp) if isinstance(origin or tp, type) else True


class _Inner(typing.TypedDict):
    a: int


class _Outer(typing.TypedDict):
    inner: _Inner
    rows: list[_Inner]


def test_the_check_fails_when_either_side_drifts():
    check_shape({"inner": {"a": 1}, "rows": [{"a": 2}]}, _Outer)
    for drifted in (
        {"inner": {"a": 1}, "rows": [], "new": 0},  # the code adds a key
        {"inner": {"a": 1}},  # the class promises a key
        {"inner": {"a": 1, "b": 2}, "rows": []},  # a nested key
        {"inner": {"a": 1}, "rows": [{}]},  # a key in a list entry
        {"inner": {"a": 1.5}, "rows": []},  # a value's type
    ):
        with pytest.raises(AssertionError):
            check_shape(drifted, _Outer)


@pytest.fixture(scope="module")
def transferred():
    s, t, f = pair_files(PAIR)
    return cvp_rs.transfer(s, t, f)


@pytest.mark.needs_data
def test_cross_stats(transferred):
    check_shape(transferred.cross_map.stats, results.CrossStats, "stats")


@pytest.mark.needs_data
def test_cross_stats_without_reprojection():
    s, t, f = pair_files(PAIR)
    stats = cvp_rs.cross_parameterize(s, t, f, reproject_rounds=0).stats
    check_shape(stats, results.CrossStats, "stats", complete=False)
    # Off, the reprojection reports only its required keys and has no time.
    rep = stats["reprojection"]
    assert set(rep["target_to_source"]) == results.TargetToSourceReprojection.__required_keys__
    assert set(rep["source_to_target"]) == results.SourceToTargetReprojection.__required_keys__
    assert set(stats["times"]) == results.CrossTimes.__required_keys__


@pytest.mark.needs_data
def test_transfer_report(transferred, tmp_path):
    report = transferred.report
    # Before saving: the keys transfer() writes, exactly; save() adds the optional two.
    assert set(report) == results.TransferReport.__required_keys__
    check_shape(report, results.TransferReport, "report", complete=False)
    transferred.save(tmp_path / "out.glb")
    check_shape(report, results.TransferReport, "report")


@pytest.mark.needs_data
def test_patch_area_mismatch(transferred):
    # Every base triangle, so that the list is not empty.
    entries = transferred.cross_map.patch_area_mismatch(min_ratio=1.0, min_share=0.0)
    assert entries
    check_shape(entries, list[results.PatchMismatch], "patch_area_mismatch")
    assert all(len(e["features"]) == 3 for e in entries)


@pytest.mark.needs_data
def test_surface_summary_and_describe(transferred):
    s, t, _ = pair_files(PAIR)
    check_shape(transferred.target.surface().summary(), results.SurfaceSummary, "summary")
    rig, mesh = describe(s), describe(t)
    assert rig["kind"] == "rig" and mesh["kind"] == "mesh"
    check_shape(rig, results.RigInfo, "describe(rig)")
    check_shape(mesh, results.MeshInfo, "describe(mesh)")


@pytest.mark.needs_data
def test_registration_stats(transferred):
    reg = cvp_rs.register(transferred.source, transferred.target, transferred.pairs)
    check_shape(reg.stats, results.RegistrationStats, "Registration.stats")
