"""Automatic feature pairs (issue 16): frames, landmarks, invariance, bad input, the CLI.

Known frames: SMPL stands +Y up facing +Z (its left at +X); the two static dogs are their rigs'
bind-pose surfaces, so their frames are their rigs' (:func:`cvp_rs.suggest.source_frame`).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cvp_rs
import numpy as np
import pytest
from cvp_rs import _core
from cvp_rs import suggest as S
from data_paths import FEATURES, SOURCES, TARGETS
from test_all_pairs import PAIRS

pytestmark = pytest.mark.needs_data
SMPL = TARGETS / "SMPL_human_man.obj"
KNOWN = {
    "SMPL_human_man.obj": None,
    "Quaternius_Husky_static.obj": "Quaternius_Husky.glb",
    "Quaternius_ShibaInu_static.obj": "Quaternius_ShibaInu.glb",
}
#: Frames read off the files (looked at): (up, forward) in file coordinates. The cow stands on
#: its hooves +Z up (its floor leans 27° towards +Y), its head towards -Y; the koala +Y up, +Z
#: forward. The cat is in a play bow (not a standing pose) and has none.
LOOKED_AT = {
    "spot_low_resolution.obj": (np.array([0.0, 0.0, 1.0]), np.array([0.0, -1.0, 0.0])),
    "koala_low_resolution.obj": (np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])),
}


def _truth(target: str) -> tuple[np.ndarray, np.ndarray]:
    """(up, forward) of a target with a known frame, in its file's coordinates."""
    if target in LOOKED_AT:
        return LOOKED_AT[target]
    if KNOWN[target] is None:
        return np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
    rig = cvp_rs.load_rig(SOURCES / KNOWN[target])
    v, f, _ = S._surface(rig)
    fr = S.source_frame(rig, v, f)
    return fr.up, fr.forward


def _rotation(axis: int, degrees: float) -> np.ndarray:
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[i, i] = r[j, j] = c
    r[i, j], r[j, i] = -s, s
    return r


def _moved(mesh: cvp_rs.Mesh, rot: np.ndarray, reverse: bool) -> tuple[cvp_rs.Mesh, np.ndarray]:
    """`mesh` turned by `rot` (and its vertex order reversed): the copy and, per original vertex,
    its index in the copy."""
    n = len(mesh.positions)
    order = np.arange(n)[::-1] if reverse else np.arange(n)
    new_of_old = np.empty(n, np.int64)
    new_of_old[order] = np.arange(n)
    moved = cvp_rs.Mesh(
        mesh.path, mesh.positions[order] @ rot.T, new_of_old[mesh.faces], np.zeros(n, np.int64), ["moved"]
    )
    return moved, new_of_old


@pytest.mark.parametrize("source,target", PAIRS, ids=[f"{s[:-4]}->{t[:-4]}" for s, t in PAIRS])
def test_suggested_pairs_sit_on_the_right_side(source, target):
    fp = cvp_rs.suggest_features(SOURCES / source, TARGETS / target)
    assert len(fp) >= 8 and len(fp.confidence) == len(fp) == len(fp.reasons)
    assert all(0.0 <= c <= 1.0 for c in fp.confidence) and all(fp.reasons)
    tgt = cvp_rs.load_mesh(TARGETS / target)
    t_pts = {n: tgt.positions[v] for n, v in zip(fp.names, fp.target_vertex)}
    lefts = [n for n in fp.names if n.startswith("l_") and "r_" + n[2:] in t_pts]
    assert lefts
    if any("not clear" in w for w in fp.warnings):
        return  # reported (the Fox against the cow and the koala, the bowing cat): not silent
    assert target != "cat-low-resolution.obj", "the bowing cat has no standing frame: must be reported"
    if target in KNOWN or target in LOOKED_AT:
        up, fwd = _truth(target)
        left = np.cross(up, fwd)
        for n in lefts:
            assert (t_pts[n] - t_pts["r_" + n[2:]]) @ left > 0, n
        top = "head_top"
        assert (t_pts[top] - np.mean(list(t_pts.values()), axis=0)) @ up > 0
        front = "face_front" if "face_front" in t_pts else "nose"
        assert (t_pts[front] - np.mean(list(t_pts.values()), axis=0)) @ fwd > 0, front


@pytest.mark.parametrize(
    "source,target",
    [("CesiumMan.glb", "SMPL_human_man.obj"), ("Quaternius_Husky.glb", "Quaternius_ShibaInu_static.obj")],
)
def test_turned_and_reordered_targets_give_the_same_pairs(source, target):
    mesh = cvp_rs.load_mesh(TARGETS / target)
    rig = cvp_rs.load_rig(SOURCES / source)
    base = cvp_rs.suggest_features(rig, mesh)
    diag = float(np.linalg.norm(np.ptp(mesh.positions, axis=0)))
    for rot, reverse in [
        (_rotation(0, 90), False),
        (_rotation(1, 90), False),
        (_rotation(2, 90), True),
        (_rotation(1, 137) @ _rotation(0, 33), True),
    ]:
        moved, new_of_old = _moved(mesh, rot, reverse)
        fp = cvp_rs.suggest_features(rig, moved)
        assert fp.names == base.names
        assert np.array_equal(fp.source_vertex, base.source_vertex)
        # Up to the snap: the same vertex, or one within 2 % of the diagonal (ties at a flat
        # sole or a fingertip).
        got = moved.positions[fp.target_vertex] @ rot  # back in the original's coordinates
        want = mesh.positions[base.target_vertex]
        gap = np.linalg.norm(got - want, axis=1) / diag
        same = np.mean(fp.target_vertex == new_of_old[base.target_vertex])
        assert gap.max() < 0.02 and same >= 0.5, (gap.max(), same)


def test_given_pairs_are_kept_and_decide_the_frame(tmp_path):
    doc = json.loads((FEATURES / "CesiumMan__SMPL_human_man.json").read_text())
    keep = {"l_knee", "r_knee", "l_elbow", "r_elbow"}
    doc["pairs"] = [p for p in doc["pairs"] if p["name"] in keep]
    path = tmp_path / "four.json"
    path.write_text(json.dumps(doc))
    fp = cvp_rs.suggest_features(SOURCES / "CesiumMan.glb", SMPL, features=path)
    assert fp.names[:4] == [p["name"] for p in doc["pairs"]] and fp.reasons[:4] == ("given",) * 4
    assert "head_top" in fp.names and "l_hand" in fp.names
    assert "from the 4 given pairs" in fp.notes[2]


def test_not_a_character_is_refused(tmp_path):
    import trimesh

    sphere = trimesh.creation.icosphere(3)
    path = tmp_path / "sphere.obj"
    sphere.export(path)
    with pytest.raises(cvp_rs.MeshError, match="sphere.obj: no clear extremities"):
        cvp_rs.suggest_features(SOURCES / "CesiumMan.glb", path)
    box = trimesh.creation.box(extents=(1.0, 3.0, 0.3)).subdivide().subdivide()
    path = tmp_path / "box.obj"
    box.export(path)
    with pytest.raises(cvp_rs.MeshError, match="box.obj: |not a character"):
        cvp_rs.suggest_features(SOURCES / "CesiumMan.glb", path)
    with pytest.raises(cvp_rs.ArgumentError, match="source is a biped .* target looks like a quadruped"):
        cvp_rs.suggest_features(SOURCES / "CesiumMan.glb", TARGETS / "Quaternius_Husky_static.obj")
    with pytest.raises(cvp_rs.ArgumentError, match="kind: must be one of auto, biped, quadruped"):
        cvp_rs.suggest_features(SOURCES / "CesiumMan.glb", SMPL, kind="robot")  # type: ignore[arg-type]


def test_cli_features_suggest_then_transfer(tmp_path):
    from cvp_rs import cli

    assert cli.SUGGEST_KINDS == S.KINDS
    out = tmp_path / "pairs.json"
    run = subprocess.run(
        [sys.executable, "-m", "cvp_rs", "features", "suggest", str(SOURCES / "CesiumMan.glb"), str(SMPL)]
        + ["-o", str(out), "--preview", str(tmp_path / "p.png")],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stderr
    assert "biped: 9 landmarks suggested" in run.stderr and "target frame (confidence" in run.stderr
    doc = json.loads(out.read_text())
    assert all("confidence" in p and p["reason"] for p in doc["pairs"]) and doc["notes"]
    assert (tmp_path / "p.png").stat().st_size > 10_000
    tr = cvp_rs.transfer(SOURCES / "CesiumMan.glb", SMPL, out)
    assert tr.report["warnings"] == [] and tr.joint_inside.all()
    bad = subprocess.run(
        [sys.executable, "-m", "cvp_rs", "features", "suggest", str(SOURCES / "CesiumMan.glb")]
        + [str(TARGETS / "Quaternius_Husky_static.obj"), "-o", str(tmp_path / "x.json")],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and "looks like a quadruped" in bad.stderr and "Traceback" not in bad.stderr
    assert not (tmp_path / "x.json").exists()


def test_cli_transfer_with_suggested_pairs(tmp_path):
    # `transfer --features suggest` finds the pairs first: the same rig as the suggested file
    # gives, byte for byte; a biped onto a quadruped is refused (exit 2, no output).
    from cvp_rs import cli

    glb = tmp_path / "out.glb"
    run = subprocess.run(
        [sys.executable, "-m", "cvp_rs", "transfer", str(SOURCES / "Quaternius_Husky.glb")]
        + [str(TARGETS / "koala_low_resolution.obj"), "--features", cli.SUGGEST, "-o", str(glb)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    assert "suggested the feature pairs: quadruped: 9 landmarks" in run.stderr
    fp = cvp_rs.suggest_features(SOURCES / "Quaternius_Husky.glb", TARGETS / "koala_low_resolution.obj")
    same = cvp_rs.transfer(SOURCES / "Quaternius_Husky.glb", TARGETS / "koala_low_resolution.obj", fp)
    assert glb.read_bytes() == same.save(tmp_path / "api.glb").read_bytes()
    bad = subprocess.run(
        [sys.executable, "-m", "cvp_rs", "transfer", str(SOURCES / "CesiumMan.glb")]
        + [str(TARGETS / "Quaternius_Husky_static.obj"), "--features", "suggest"]
        + ["-o", str(tmp_path / "b.glb")],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert bad.returncode == 2 and "looks like a quadruped" in bad.stderr and "Traceback" not in bad.stderr
    assert not (tmp_path / "b.glb").exists()


def _quality_case(source: str, warp: str, strength: str):
    """The quality benchmark's target for (source, warp, strength): (rig, target Mesh, the source
    main vertices' true images on it, the true left direction, the target's diagonal)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benches"))
    import quality as Q

    case = next(c for c in Q.all_cases([source]) if c.warp == warp and c.strength == strength)
    rig = cvp_rs.load_rig(SOURCES / source)
    surf = rig.surface()
    sw = rig.to_world(surf.main_positions)
    fr = Q.Frame(sw)
    builder, levels = Q.WARPS[warp]
    phi = builder(fr, levels[strength])
    sim = Q.random_similarity(np.random.default_rng(case.seed), fr.h)
    rv, rf = Q.remesh(sw, surf.main_faces)
    tp = Q.apply(sim, phi(rv))
    target = cvp_rs.Mesh(f"{source}:{warp}:{strength}.obj", tp, rf, np.zeros(len(rv), np.int64), ["t"])
    v, f, _ = S._surface(rig)
    left = sim[:3, :3] @ rig.skin_to_world[:3, :3] @ S.source_frame(rig, v, f).left
    diag = float(np.linalg.norm(np.ptp(tp, axis=0)))
    return rig, target, Q.apply(sim, phi(sw)), left / np.linalg.norm(left), diag


@pytest.mark.parametrize(
    "source", ["CesiumMan.glb", "Fox.glb", "Quaternius_KnightCharacter.glb", "Quaternius_Husky.glb"]
)
def test_landmarks_land_on_their_images_on_a_remeshed_copy(source):
    # A remesh of the source moved by a random similarity: each suggested target vertex must sit
    # where the source vertex's image is, up to the two meshes' vertex spacing. An extreme vertex
    # of a flat top (the rule before the band) missed by up to 9.6 % of the diagonal here.
    rig, target, images, _, diag = _quality_case(source, "identity", "-")
    fp = cvp_rs.suggest_features(rig, target)
    err = np.linalg.norm(target.positions[fp.target_vertex] - images[fp.source_main], axis=1) / diag
    assert len(fp) == 9
    assert err.max() <= 0.025, dict(zip(fp.names, err.round(4)))
    assert np.median(err) <= 0.01, dict(zip(fp.names, err.round(4)))


def test_wrong_quadruped_frames_are_reported():
    # The fox is a poor likeness of a cow: its best-matching axis had the cow standing on its rump
    # at confidence 0.69, a wrong file without a word. Stood on its soles first another axis
    # matches better, and the disagreement is reported; the husky finds the cow's frame clearly.
    fox = cvp_rs.suggest_features(SOURCES / "Fox.glb", TARGETS / "spot_low_resolution.obj")
    assert any("up is not clear" in w for w in fox.warnings), fox.warnings
    husky = cvp_rs.suggest_features(SOURCES / "Quaternius_Husky.glb", TARGETS / "spot_low_resolution.obj")
    assert not husky.warnings and min(husky.confidence) > 0.5


@pytest.mark.parametrize(
    "source,warp",
    [
        ("Fox.glb", "bend"),
        ("Fox.glb", "mix"),
        ("Quaternius_Husky.glb", "bend"),
        ("Quaternius_Husky.glb", "mix"),
    ]
    + [("CesiumMan.glb", "mix")],
)
def test_folded_targets_keep_left_and_right(source, warp):
    # The strong bend folds the body about the hips (the head end goes down): once the facing
    # vote was taken before the body was leaned onto the source's shape, and the head-height cue
    # turned around, so these five came out with left and right swapped.
    rig, target, images, left, diag = _quality_case(source, warp, "strong")
    fp = cvp_rs.suggest_features(rig, target)
    centre = target.positions.mean(axis=0)
    for name, t in zip(fp.names, fp.target_vertex):
        if name.startswith(("l_", "r_")):
            side = float((target.positions[t] - centre) @ left)
            assert side * (1.0 if name.startswith("l_") else -1.0) > 0, (name, side)


def test_crotch_is_where_the_legs_part():
    # SMPL stands +Y up, left at +X: the crotch is on the mid-plane, between the knees and the
    # navel, and the source's on CesiumMan's mid-plane likewise.
    fp = cvp_rs.suggest_features(SOURCES / "CesiumMan.glb", SMPL)
    k = fp.names.index("crotch")
    smpl = cvp_rs.load_mesh(SMPL)
    p = smpl.positions[fp.target_vertex[k]]
    lo, hi = smpl.positions.min(0), smpl.positions.max(0)
    assert abs(p[0] - (lo[0] + hi[0]) / 2) < 0.01 * (hi[0] - lo[0])
    assert 0.40 < (p[1] - lo[1]) / (hi[1] - lo[1]) < 0.55
    rig = cvp_rs.load_rig(SOURCES / "CesiumMan.glb")
    v, f, _ = S._surface(rig)
    c = S.source_frame(rig, v, f).coords(rig.positions[fp.source_vertex[k]])
    lo_s = S.source_frame(rig, v, f).coords(v).min(0)
    hi_s = S.source_frame(rig, v, f).coords(v).max(0)
    assert abs(c[0] - (lo_s[0] + hi_s[0]) / 2) < 0.01 * (hi_s[0] - lo_s[0])


def test_lowest_pass_binding():
    # On SMPL (+Y up) the lowest pass between the two feet is the crotch: on the mid-plane, about
    # half-way up; an isolated vertex is never reached; bad input is a named error.
    smpl = cvp_rs.load_mesh(SMPL)
    s = smpl.surface()
    v = np.ascontiguousarray(s.main_positions, dtype=np.float64)
    f = np.ascontiguousarray(s.main_faces, dtype=np.int64)
    a, b = int(np.argmin(v[:, 1] - 0.1 * v[:, 0])), int(np.argmin(v[:, 1] + 0.1 * v[:, 0]))
    assert v[a, 0] > 0 > v[b, 0]
    y = v[:, 1]
    p = _core.lowest_pass(y[::-1][::-1], f, a, b, "smpl")  # a strided view is read as is
    lo, hi = v.min(0), v.max(0)
    assert abs(v[p, 0] - (lo[0] + hi[0]) / 2) < 0.02 * (hi[0] - lo[0])
    assert 0.40 < (v[p, 1] - lo[1]) / (hi[1] - lo[1]) < 0.55
    alone = np.concatenate([y, [0.0]])
    assert _core.lowest_pass(alone, f, a, len(y), "smpl") == -1
    with pytest.raises(cvp_rs.ArgumentError, match="lowest_pass smpl: vertex b = 99999999: out of range"):
        _core.lowest_pass(y, f, a, 99_999_999, "smpl")
    with pytest.raises(cvp_rs.MeshError, match="smpl: vertex 0: height is not finite"):
        _core.lowest_pass(np.where(np.arange(len(y)) == 0, np.nan, y), f, a, b, "smpl")
