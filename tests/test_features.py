"""Feature-point files: the four test-data pairs, and every error a user can make."""

from __future__ import annotations

import json

import cvp_rs
import numpy as np
import pytest
from data_paths import FEATURE_TABLE, FEATURES, PAIRS, SOURCES, TARGETS, pair_files

# Every test here reads the real models (data_checks.py fails them with one message without).
pytestmark = pytest.mark.needs_data


@pytest.mark.parametrize("name", PAIRS)
def test_test_data_pairs_snap_onto_vertices(name):
    s, t, f = pair_files(name)
    src, tgt = cvp_rs.load_rig(s), cvp_rs.load_mesh(t)
    pairs = cvp_rs.load_features(f, src, tgt)
    data = json.loads(f.read_text())
    assert len(pairs) == len(data["pairs"]) == FEATURE_TABLE[name]
    assert pairs.names == [p["name"] for p in data["pairs"]]
    # Endpoints lie on vertices (tests/data/README.md): snapping moves them by float noise only.
    assert pairs.source_snap_distance.max() <= 1e-6 * src.surface().bbox_diagonal
    assert pairs.target_snap_distance.max() <= 1e-6 * tgt.surface().bbox_diagonal
    # Raw and main indices agree and point at the given positions.
    for side, obj, key in (("source", src, "source"), ("target", tgt, "target")):
        raw = getattr(pairs, f"{side}_vertex")
        main = getattr(pairs, f"{side}_main")
        np.testing.assert_array_equal(obj.surface().main_vertex_of_raw[raw], main)
        given = np.array([p[key] for p in data["pairs"]], dtype=np.float64)
        if isinstance(obj, cvp_rs.Rig):  # feature files give source positions in POSITION space
            given = given @ obj.mesh_to_skin[:3, :3].T + obj.mesh_to_skin[:3, 3]
        np.testing.assert_allclose(obj.positions[raw], given, atol=1e-6 * obj.surface().bbox_diagonal)
    assert len(set(pairs.source_main.tolist())) == len(pairs)


def test_feature_folder_holds_exactly_the_table():
    # The tests parametrize over the table, not the folder: a file added to or missing from the
    # folder shows up here.
    assert sorted(p.name for p in FEATURES.iterdir()) == PAIRS


@pytest.fixture(scope="module")
def fox_pair():
    s, t, f = pair_files("Fox__Quaternius_Husky_static.json")
    return cvp_rs.load_rig(s), cvp_rs.load_mesh(t), json.loads(f.read_text())


def _write(tmp_path, data) -> str:
    p = tmp_path / "pairs.json"
    p.write_text(json.dumps(data) if not isinstance(data, str) else data)
    return str(p)


def test_index_endpoints(tmp_path, fox_pair):
    src, tgt, data = fox_pair
    ref = cvp_rs.load_features(_write(tmp_path, data), src, tgt)
    data2 = json.loads(json.dumps(data))
    for k, p in enumerate(data2["pairs"]):
        p["source"] = int(ref.source_vertex[k])
        p["target"] = int(ref.target_vertex[k])
    got = cvp_rs.load_features(_write(tmp_path, data2), src, tgt)
    np.testing.assert_array_equal(got.source_main, ref.source_main)
    np.testing.assert_array_equal(got.target_main, ref.target_main)
    assert got.source_snap_distance.max() == 0


def test_paths_are_accepted(fox_pair):
    _, t, f = pair_files("Fox__Quaternius_Husky_static.json")
    pairs = cvp_rs.load_features(f, SOURCES / "Fox.glb", t)
    assert len(pairs) == 14


def _mutated(data, fn):
    d = json.loads(json.dumps(data))
    fn(d)
    return d


BAD = {
    "too_few": (lambda d: d.update(pairs=d["pairs"][:3]), r"3 pairs; at least 4"),
    "unknown_format": (lambda d: d.update(format="cvp-features/9"), r"unknown format 'cvp-features/9'"),
    "vertex_twice": (
        lambda d: d["pairs"][1].update(source=d["pairs"][0]["source"]),
        r"pairs '.+' and '.+': both use source vertex",
    ),
    "index_out_of_range": (
        lambda d: d["pairs"][2].update(target=10**6),
        r"target: vertex index 1000000 is out of range",
    ),
    "negative_index": (lambda d: d["pairs"][2].update(source=-1), r"source: vertex index -1 is out of range"),
    "far_point": (
        lambda d: d["pairs"][0].update(target=[1e3, 0, 0]),
        r"target: position .* from the nearest vertex",
    ),
    "bad_endpoint": (
        lambda d: d["pairs"][0].update(source="nose"),
        r"expected a vertex index or \[x, y, z\]",
    ),
    "short_endpoint": (
        lambda d: d["pairs"][0].update(source=[1, 2]),
        r"expected a vertex index or \[x, y, z\]",
    ),
    "missing_target": (
        lambda d: d["pairs"][0].pop("target"),
        r"pair 0: expected an object with 'source' and 'target'",
    ),
    "duplicate_name": (lambda d: d["pairs"][1].update(name=d["pairs"][0]["name"]), r"is used twice"),
    "pairs_not_list": (lambda d: d.update(pairs={}), r"'pairs' must be a list"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_feature_files(tmp_path, fox_pair, case):
    src, tgt, data = fox_pair
    fn, pattern = BAD[case]
    path = _write(tmp_path, _mutated(data, fn))
    with pytest.raises(cvp_rs.FeatureError, match=pattern) as ei:
        cvp_rs.load_features(path, src, tgt)
    assert "pairs.json" in str(ei.value)


def test_not_json_and_missing_file(tmp_path, fox_pair):
    src, tgt, _ = fox_pair
    with pytest.raises(cvp_rs.FeatureError, match=r"pairs\.json: not valid JSON"):
        cvp_rs.load_features(_write(tmp_path, "{ nope"), src, tgt)
    with pytest.raises(cvp_rs.FileFormatError, match=r"missing\.json: cannot read"):
        cvp_rs.load_features(tmp_path / "missing.json", src, tgt)


# Fuzz regressions (tests/fuzz/regressions/features/): each escaped the reader as a bare Python
# exception (UnicodeEncodeError from the core call, RecursionError, ValueError from json.loads).
FUZZED = {
    "lone_surrogate_name": (
        lambda d: d["pairs"][0].update(name="p\ud800"),
        r"pair 0: 'name' \"p\\ud800\" has a lone surrogate",
    ),
    "lone_surrogate_reason": (
        lambda d: d["pairs"][0].update(added="\udfff"),
        r"'added' must be a string",
    ),
}


@pytest.mark.parametrize("case", sorted(FUZZED))
def test_fuzzed_feature_files(tmp_path, fox_pair, case):
    src, tgt, data = fox_pair
    fn, pattern = FUZZED[case]
    path = tmp_path / "pairs.json"
    path.write_text(json.dumps(_mutated(data, fn)))  # ensure_ascii: the surrogate as an escape
    with pytest.raises(cvp_rs.FeatureError, match=pattern):
        cvp_rs.load_features(path, src, tgt)


@pytest.mark.parametrize(
    "text", ["[" * 100_000 + "]" * 100_000, "[" + "9" * 5000 + "]"], ids=["deep", "long_int"]
)
def test_json_the_parser_refuses_is_not_valid_json(tmp_path, fox_pair, text):
    src, tgt, _ = fox_pair
    with pytest.raises(cvp_rs.FeatureError, match=r"pairs\.json: not valid JSON"):
        cvp_rs.load_features(_write(tmp_path, text), src, tgt)


def test_feature_off_the_main_surface(tmp_path):
    """An index on a secondary component (the mannequin has 59) is refused, naming the vertex."""
    rig = cvp_rs.load_rig(SOURCES / "GDQuest_mannequiny-0.3.0.glb")
    tgt = cvp_rs.load_mesh(TARGETS / "SMPL_human_man.obj")
    off_main = int(np.flatnonzero(rig.surface().main_vertex_of_raw < 0)[0])
    on_main = np.flatnonzero(rig.surface().main_vertex_of_raw >= 0)
    pairs = [{"name": f"p{i}", "source": int(on_main[i * 7]), "target": i * 11} for i in range(5)]
    pairs[3]["source"] = off_main
    path = _write(tmp_path, {"format": "cvp-features/1", "pairs": pairs})
    with pytest.raises(
        cvp_rs.FeatureError, match=rf"pair 'p3' source: vertex {off_main} is not on the main surface"
    ):
        cvp_rs.load_features(path, rig, tgt)


@pytest.mark.needs_data
def test_rig_target_positions_are_in_its_position_space(tmp_path):
    """A rig given as the target takes position endpoints in its file's POSITION space, like a
    source (the ShibaInu's POSITION → skin transform is not the identity)."""
    src = cvp_rs.load_rig(SOURCES / "Quaternius_Husky.glb")
    tgt = cvp_rs.load_rig(SOURCES / "Quaternius_ShibaInu.glb")
    assert np.abs(tgt.mesh_to_skin - np.eye(4)).max() > 1e-4
    s_main, t_main = src.surface(), tgt.surface()
    picks = [0, 100, 200, 300, 400, 500]
    skin = t_main.main_positions[picks]
    position_space = (np.linalg.inv(tgt.mesh_to_skin) @ np.c_[skin, np.ones(len(skin))].T).T[:, :3]
    pairs = [
        {
            "name": f"p{i}",
            "source": int(s_main.raw_of_main_vertex[m + 7]),
            "target": position_space[i].tolist(),
        }
        for i, m in enumerate(picks)
    ]
    path = _write(tmp_path, {"format": "cvp-features/1", "pairs": pairs})
    fp = cvp_rs.load_features(path, src, tgt)
    assert fp.target_main.tolist() == picks
    assert fp.target_snap_distance.max() < 1e-9 * t_main.bbox_diagonal
