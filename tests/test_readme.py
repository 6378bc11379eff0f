"""The README's feature file is real: it loads against the bundled example and is not mirrored."""

from __future__ import annotations

import cvp_rs
from cvp_rs.examples import example_path
from data_paths import ROOT


def test_readme_feature_file_transfers_without_warnings(tmp_path):
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = text.split("## A feature file", 1)[1].split("```json", 1)[1].split("```", 1)[0]
    path = tmp_path / "readme.json"
    path.write_text(block)
    tr = cvp_rs.transfer(example_path("source"), example_path("target"), path)
    assert tr.report["feature_pairs_given"] == 8 and tr.pairs.names[:8] == [
        p["name"] for p in __import__("json").loads(block)["pairs"]
    ]
    assert tr.report["warnings"] == []
    assert max(tr.pairs.source_snap_distance.max(), tr.pairs.target_snap_distance.max()) < 1e-3
