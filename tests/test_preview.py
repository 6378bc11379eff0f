"""Preview pictures, checked by reading the PNG back: size, silhouette where the projection says,
bones drawn, heat maps, posed strips, the CLI and its errors."""

from __future__ import annotations

import cvp_rs
import numpy as np
import pytest
from cvp_rs.cli import main
from cvp_rs.preview import BACKGROUND, render_preview
from data_paths import PAIRS, SOURCES, pair_files
from PIL import Image

# Every test here reads the real models (data_checks.py fails them with one message without).
pytestmark = pytest.mark.needs_data

PAIR = "CesiumMan__SMPL_human_man.json"


@pytest.fixture(scope="module")
def transferred(tmp_path_factory):
    s, t, f = pair_files(PAIR)
    out = tmp_path_factory.mktemp("preview") / "out.glb"
    cvp_rs.transfer(s, t, f).save(out)
    return out


@pytest.fixture(scope="module")
def strip(transferred):
    return render_preview(transferred, source=SOURCES / "CesiumMan.glb", frames=3)


def _is_background(rgb: np.ndarray) -> np.ndarray:
    bg = np.round(np.array(BACKGROUND) * 255)
    return (np.abs(rgb.astype(int) - bg) <= 2).all(axis=-1)


def _expected_mask(panel, shape, step=3) -> tuple[np.ndarray, np.ndarray]:
    """Pixel centres on a grid of `step` inside any projected triangle (independent rasterization)."""
    h, w = shape
    pix = panel.pixels(panel.vertices)
    cols, rows = np.arange(0, w, step) + 0.5, np.arange(0, h, step) + 0.5
    mask = np.zeros((len(rows), len(cols)), dtype=bool)
    for tri in pix[panel.faces]:
        lo, hi = tri.min(0), tri.max(0)
        ci = np.flatnonzero((cols >= lo[0]) & (cols <= hi[0]))
        ri = np.flatnonzero((rows >= lo[1]) & (rows <= hi[1]))
        if not len(ci) or not len(ri):
            continue
        x, y = np.meshgrid(cols[ci], rows[ri])
        (ax, ay), (bx, by), (cx, cy) = tri
        d = (bx - ax) * (cy - ay) - (cx - ax) * (by - ay)
        if abs(d) < 1e-12:
            continue
        u = ((bx - x) * (cy - y) - (cx - x) * (by - y)) / d
        v = ((cx - x) * (ay - y) - (ax - x) * (cy - y)) / d
        inside = (u >= 0) & (v >= 0) & (u + v <= 1)
        mask[np.ix_(ri, ci)] |= inside
    return mask, (rows.astype(int), cols.astype(int))


def _near_segments(panel, rows, cols, radius: float) -> np.ndarray:
    """Pixel centres (rows × cols) within `radius` pixels of a drawn bone or joint dot."""
    pj = panel.pixels(panel.joints)
    segs = [(pj[a], pj[b]) for a, b in panel.bones] + [(q, q) for q in pj]
    x, y = np.meshgrid(cols + 0.5, rows + 0.5)
    pts = np.stack([x, y], -1)
    near = np.zeros(x.shape, dtype=bool)
    for a, b in segs:
        ab = b - a
        t = np.clip(((pts - a) @ ab) / max(ab @ ab, 1e-12), 0, 1)
        d = np.linalg.norm(pts - (a + t[..., None] * ab), axis=-1)
        near |= d <= radius
    return near


def test_png_reads_back_with_its_size_and_pixels(strip, tmp_path):
    path = strip.save(tmp_path / "p.png")
    with Image.open(path) as im:
        assert im.format == "PNG"
        back = np.asarray(im.convert("RGB"))
    assert back.shape == strip.image.shape
    assert np.array_equal(back, strip.image)
    # Bind row (target and source rest, front, then side), three target frames, three source frames.
    assert [p.view for p in strip.panels] == ["front", "front", "side", "side"] + ["front"] * 6
    assert [p.time for p in strip.panels[4:7]] == [p.time for p in strip.panels[7:]]


@pytest.mark.parametrize("index", [0, 1, 2, 3, 4, 8])
def test_silhouette_is_where_the_projected_mesh_is(strip, index):
    panel = strip.panels[index]
    c0, r0, c1, r1 = panel.rect
    img = strip.image
    expected, (rows, cols) = _expected_mask(panel, img.shape[:2])
    drawn = ~_is_background(img[np.ix_(rows, cols)])
    in_panel = (cols[None, :] >= c0) & (cols[None, :] < c1) & (rows[:, None] >= r0) & (rows[:, None] < r1)
    # Joint dots may stick out of the silhouette by their radius; nothing else is painted.
    pix = np.concatenate([panel.pixels(panel.vertices), panel.pixels(panel.joints)])
    lo, hi = pix.min(0) - 6, pix.max(0) + 6
    in_box = (
        (cols[None, :] >= lo[0])
        & (cols[None, :] <= hi[0])
        & (rows[:, None] >= lo[1])
        & (rows[:, None] <= hi[1])
    )
    # The bind row's four panels are small: a T-posed body from its side covers ~4 % of one.
    assert expected.sum() > 400 and expected[in_panel].mean() > 0.02, (
        "the mesh covers a real part of the panel"
    )
    assert not (drawn & in_panel & ~in_box).any(), "paint outside the projected mesh"
    assert not (expected & ~in_panel).any(), "the projection stays inside its panel"
    # Bones and joint dots are drawn on top, outlined in white (the background colour): leave their
    # strokes out. Disagreement is then only the rim (face-coloured edge strokes): paint off the
    # projection lies next to it, within one grid step (3 px), and is a small share.
    near_bone = _near_segments(panel, rows, cols, radius=6.0)
    away = in_panel & ~near_bone
    grown = np.pad(expected, 1)
    grown = np.logical_or.reduce(
        [
            grown[1 + dr : grown.shape[0] - 1 + dr, 1 + dc : grown.shape[1] - 1 + dc]
            for dr in (-1, 0, 1)
            for dc in (-1, 0, 1)
        ]
    )
    assert not (drawn & ~grown & away).any(), "paint away from the projected mesh"
    agree = (expected == drawn)[away].mean()
    assert agree >= 0.985, f"silhouette agreement {agree:.4f}"
    assert drawn[expected & ~near_bone].mean() >= 0.999, "every covered pixel centre is painted"


def test_bones_are_drawn_on_top(strip):
    for panel in strip.panels[:5]:
        pix = panel.pixels(panel.joints)
        checked = 0
        for p, c in panel.bones:
            if np.linalg.norm(pix[c] - pix[p]) < 14:
                continue
            col, row = np.round((pix[p] + pix[c]) / 2).astype(int)
            patch = strip.image[row - 1 : row + 2, col - 1 : col + 2].astype(int)
            assert patch.max(axis=-1).min() <= 40, f"bone {p}-{c} of {panel.title} not drawn at {col},{row}"
            checked += 1
        assert checked >= 8


def test_posed_frames_move_and_match_the_source_timing(strip):
    bind, frames = strip.panels[0], strip.panels[4:7]
    for f in frames:
        assert np.isfinite(f.vertices).all()
        assert np.abs(f.vertices - bind.vertices).max() > 1e-3 * np.ptp(bind.vertices, axis=0).max()
    assert frames[0].time < frames[1].time < frames[2].time


def _arm_drop(panel, names) -> float:
    """Degrees below the screen's horizontal of CesiumMan's shoulder → wrist, mean of both arms."""
    s = panel.screen(panel.joints)
    arms = [
        ("Skeleton_arm_joint_L__4_", "Skeleton_arm_joint_L__2_"),
        ("Skeleton_arm_joint_R", "Skeleton_arm_joint_R__3_"),
    ]
    d = [s[names.index(b)] - s[names.index(a)] for a, b in arms]
    return float(np.mean([np.degrees(np.arctan2(-v[1], abs(v[0]))) for v in d]))


def test_source_rest_pose_beside_the_bind_pose(transferred):
    """With a source, the top row is target bind / source rest, front then side, one row of four
    equal panels; the source panels show its IBMs' bind pose placed by the output's armature, so
    CesiumMan's lowered arms stand beside the T-posed SMPL (the pose difference the rest-pose
    correction removes), at the same size."""
    src = cvp_rs.load_rig(SOURCES / "CesiumMan.glb")
    out = cvp_rs.load_rig(transferred)
    pv = render_preview(out, source=src)
    assert [(p.view, p.rig_path) for p in pv.panels] == [
        ("front", out.path),
        ("front", src.path),
        ("side", out.path),
        ("side", src.path),
    ]
    assert pv.image.shape[1] == 4 * 360
    rects = [p.rect for p in pv.panels]
    assert len({(r[1], r[3]) for r in rects}) == 1, rects  # one row
    assert [r[0] for r in rects] == sorted(r[0] for r in rects)
    assert len({r[2] - r[0] for r in rects}) == 1, rects  # equal widths
    front = pv.panels[1]
    m = out.skin_to_world
    np.testing.assert_allclose(front.vertices, src.positions @ m[:3, :3].T + m[:3, 3], atol=1e-9)
    np.testing.assert_allclose(front.joints, src.bind_positions @ m[:3, :3].T + m[:3, 3], atol=1e-9)
    np.testing.assert_allclose(front.up, pv.panels[0].up)
    np.testing.assert_allclose(front.facing, pv.panels[0].facing)
    # Same size and place: the source's height on screen is the output's within 15 %.
    h = [np.ptp(p.screen(p.vertices)[:, 1]) for p in pv.panels[:2]]
    assert abs(h[1] / h[0] - 1) < 0.15, h
    # The poses differ as modelled: SMPL's arms are level (measured 2°), CesiumMan's 27–31° down.
    assert _arm_drop(pv.panels[0], out.joint_names) < 8
    assert _arm_drop(front, src.joint_names) > 20
    # And the panel is painted: a real share of its pixels is not background.
    c0, r0, c1, r1 = front.rect
    assert (~_is_background(pv.image[r0:r1, c0:c1])).mean() > 0.05


def test_unrelated_source_rest_pose_is_turned_and_scaled(transferred):
    """A rig with other joints (no armature between them) is drawn upright in the output's frame,
    scaled to its height and centred on it."""
    pv = render_preview(transferred, source=SOURCES / "Fox.glb")
    target, fox = pv.panels[0], pv.panels[1]
    assert fox.rig_path.endswith("Fox.glb") and fox.view == "front"
    t, f = target.screen(target.vertices), fox.screen(fox.vertices)
    assert np.ptp(f[:, 1]) == pytest.approx(np.ptp(t[:, 1]), rel=1e-6)
    np.testing.assert_allclose((f.min(0) + f.max(0)) / 2, (t.min(0) + t.max(0)) / 2, atol=1e-6 * np.ptp(t))
    # Upright: the fox is longer than tall seen from its side, taller than wide from its front.
    side = pv.panels[3].screen(pv.panels[3].vertices)
    assert np.ptp(side[:, 0]) > np.ptp(side[:, 1]) > np.ptp(f[:, 0])


def test_heat_map_of_one_joint(transferred):
    rig = cvp_rs.load_rig(transferred)
    strong = rig.joints[:, 0][rig.weights[:, 0] > 0.95]
    name = rig.joint_names[int(np.bincount(strong, minlength=rig.joint_count).argmax())]
    pv = render_preview(rig, joint=name)
    j = rig.joint_names.index(name)
    heat = np.where(rig.joints == j, rig.weights, 0).sum(1)
    panel = pv.panels[0]
    tri = panel.vertices[panel.faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    # Faces turned to the viewer: in the T-posed front view almost all of them are visible.
    facing = n[:, 2] > 0.5 * np.linalg.norm(n, axis=1)
    pix = np.round(panel.pixels(tri.mean(axis=1))).astype(int)
    fheat = heat[panel.faces]
    hot_f, cold_f = facing & (fheat > 0.95).all(1), facing & (fheat < 0.01).all(1)
    hot = pv.image[pix[hot_f, 1], pix[hot_f, 0]].astype(float)
    cold = pv.image[pix[cold_f, 1], pix[cold_f, 0]].astype(float)
    assert len(hot) > 10 and len(cold) > 10
    # inferno: weight 1 is bright yellow, weight 0 nearly black.
    assert np.median(hot.sum(1)) > np.median(cold.sum(1)) + 150


def test_same_input_same_png(transferred):
    assert render_preview(transferred).png == render_preview(transferred).png


def test_cli_preview_and_transfer_preview(transferred, tmp_path, capsys):
    out = tmp_path / "cli.png"
    assert main(["preview", str(transferred), "-o", str(out), "--frames", "2", "--quiet"]) == 0
    with Image.open(out) as im:
        assert im.size[0] == 720
    s, t, f = pair_files(PAIR)
    glb = tmp_path / "t.glb"
    assert (
        main(["transfer", str(s), str(t), "--features", str(f), "-o", str(glb), "--preview", "--quiet"]) == 0
    )
    with Image.open(glb.with_suffix(".png")) as im:
        assert im.size[0] == 4 * 360  # four posed frames
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cli.png", "t.glb", "t.png"]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--joint", "NoSuchJoint"], "joint 'NoSuchJoint' not found"),
        (["--frames", "2", "--clip", "Dance"], "clip 'Dance' not found"),
        (["--frames", "99"], "frames: must be an integer from 0 to 24"),
        (["--panel-width", "5"], "panel_width: must be from 120 to 1200"),
        (["--up", "w"], "up: must be one of x, y, z, -x, -y, -z, not 'w'"),
        (["--up", "y", "--facing", "-y"], "facing: must be perpendicular to up"),
    ],
)
def test_cli_preview_bad_options(transferred, tmp_path, capsys, args, message):
    out = tmp_path / "bad.png"
    assert main(["preview", str(transferred), "-o", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cvp-rs: error: ") and message in err and "Traceback" not in err
    assert not out.exists() and not list(tmp_path.iterdir())


def test_cli_preview_bad_files(transferred, tmp_path, capsys):
    _, t, _ = pair_files(PAIR)
    cases = [
        ([str(tmp_path / "missing.glb"), "-o", str(tmp_path / "a.png")], "missing.glb"),
        ([str(transferred), "-o", str(tmp_path / "a.jpg")], "a.jpg: the preview must be a .png file"),
        ([str(transferred), "-o", str(tmp_path / "no" / "a.png")], "does not exist"),
        ([str(t), "-o", str(tmp_path / "a.png")], "SMPL_human_man.obj"),
        (
            [
                str(transferred),
                "-o",
                str(tmp_path / "a.png"),
                "--source",
                str(SOURCES / "Fox.glb"),
                "--frames",
                "1",
            ],
            "not the source of this rig",
        ),
    ]
    for argv, message in cases:
        assert main(["preview", *argv]) == 2, argv
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err, err
    assert not list(tmp_path.iterdir())


def test_network_picture_shows_both_meshes_and_their_paths(tmp_path):
    from cvp_rs.preview import render_network

    s, t, f = pair_files("Fox__Quaternius_Husky_static.json")
    cm = cvp_rs.cross_parameterize(s, t, f)
    pv = render_network(cm)
    path = pv.save(tmp_path / "net.png")
    with Image.open(path) as im:
        img = np.asarray(im.convert("RGB"))
    assert [p.view for p in pv.panels] == ["front", "back", "front", "back"]
    for panel in pv.panels:
        c0, r0, c1, r1 = panel.rect
        box = img[r0:r1, c0:c1]
        painted = ~_is_background(box)
        assert painted.mean() > 0.05
        # Every traced path is drawn: black pixels (paths, feature dots) cover a real length.
        assert (box.max(axis=-1) <= 40).sum() > 200
        # Patch colours: the panel uses many distinct hues (one per visible patch).
        assert len(np.unique(box[painted][:, :3] // 32, axis=0)) > 10


@pytest.mark.parametrize("inward", [False, True])
def test_culling_draws_the_same_picture(transferred, monkeypatch, inward):
    """Large meshes skip faces turned away from the viewer. Forced on for the (closed) SMPL body,
    the picture is the one drawn without culling, whichever way the faces are wound: culling the
    wrong side would show the inside."""
    import dataclasses

    import cvp_rs.preview as preview

    rig = cvp_rs.load_rig(transferred)
    if inward:
        rig = dataclasses.replace(rig, faces=rig.faces[:, ::-1].copy())
    full = render_preview(rig).image
    monkeypatch.setattr(preview, "CULL_ABOVE_FACES", 0)
    culled = render_preview(rig).image
    same = (np.abs(full.astype(int) - culled.astype(int)).max(axis=-1) <= 8).mean()
    assert same >= 0.995, same


# --- Upright: every character stands with its up axis up and faces the viewer ---------------------


def _angle(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))))


def _anatomy(names, positions) -> tuple[np.ndarray, np.ndarray]:
    """(up, forward) from a feature file's named points, independent of the skeleton the preview
    reads: head top minus heels and face minus back of the head (humans), back minus belly and
    nose minus rump (quadrupeds)."""
    p = dict(zip(names, positions))
    mean = lambda *keys: np.mean([p[k] for k in keys], axis=0)  # noqa: E731
    if "face_front" in p:
        up, ahead = p["head_top"] - mean("l_heel", "r_heel"), p["face_front"] - p["head_back"]
    else:
        up, ahead = p["back_mid"] - p["belly_mid"], p["nose"] - p["rump"]
    up = up / np.linalg.norm(up)
    return up, ahead - (ahead @ up) * up


@pytest.fixture(scope="module")
def pair_outputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("pairs")
    out = {}
    for name in PAIRS:
        tr = cvp_rs.transfer(*pair_files(name))
        out[name] = (tr, tr.save(d / (name[: -len(".json")] + ".glb")))
    return out


def test_views_are_right_handed_rotations():
    from cvp_rs.preview import VIEWS, view_basis

    for up, facing in [("y", "z"), ("z", "-y"), ("-x", "y")]:
        u, f = cvp_rs.preview.parse_axis(up, "up"), cvp_rs.preview.parse_axis(facing, "facing")
        for view in VIEWS:
            b = view_basis(view, u, f)
            np.testing.assert_allclose(b @ b.T, np.eye(3), atol=1e-12)
            assert np.linalg.det(b) == pytest.approx(1.0)  # no mirror image
            np.testing.assert_allclose(b[1], u)
        np.testing.assert_allclose(view_basis("front", u, f)[2], f)  # the front view sees the face


@pytest.mark.parametrize("pair", PAIRS)
def test_both_strips_stand_upright_and_face_the_viewer(pair_outputs, pair):
    """For the four shared pairs, Y-up and Z-up targets alike, the drawn up and facing agree with
    the feature points' anatomy (not used by the preview) on the target and on the source strip.
    Before the fix the Z-up Husky was drawn 90° off (seen from above)."""
    tr, glb = pair_outputs[pair]
    pv = render_preview(glb, source=tr.source, frames=1)
    target_panel, source_panel = pv.panels[4], pv.panels[5]
    p = tr.pairs
    up, ahead = _anatomy(p.names, tr.target.positions[p.target_vertex])
    # Measured 1.2–3.3°: the anatomy is not quite axis-aligned; a wrong axis is 90° or 180° off.
    assert _angle(target_panel.up, up) < 6
    assert _angle(target_panel.facing, ahead) < 6
    s_up, s_ahead = _anatomy(p.names, tr.source.to_world(tr.source.positions[p.source_vertex]))
    assert _angle(source_panel.up, s_up) < 15  # measured 3.3–8.7°
    if not pair.startswith("Quaternius_KnightCharacter"):
        # The knight's shared points put face_front, toes and kneecaps on its back (z < 0), while
        # its rig faces +Z (pole targets before the knees, knees flexing to +Z in the walk).
        assert _angle(source_panel.facing, s_ahead) < 15  # measured 3.3–10.9°
    # And the picture agrees: the head (or back) is drawn above the feet (or belly).
    top, bottom = (
        ("head_top", "l_heel") if "head_top" in p.names and "l_heel" in p.names else ("back_mid", "belly_mid")
    )
    rows = target_panel.pixels(
        tr.target.positions[p.target_vertex[[p.names.index(top), p.names.index(bottom)]]]
    )[:, 1]
    assert rows[0] < rows[1]


def test_z_up_husky_is_drawn_standing(pair_outputs):
    """The Husky OBJ is Z-up and faces −Y; the fox above it keeps glTF's Y-up, +Z."""
    tr, glb = pair_outputs["Fox__Quaternius_Husky_static.json"]
    pv = render_preview(glb, source=tr.source, frames=1)
    np.testing.assert_allclose(pv.panels[0].up, [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(pv.panels[0].facing, [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(pv.panels[5].up, [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(pv.panels[5].facing, [0, 0, 1], atol=1e-12)
    # The source's rest pose beside the bind pose is drawn in the target's world and frame.
    np.testing.assert_allclose(pv.panels[1].up, [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(pv.panels[1].facing, [0, -1, 0], atol=1e-12)
    # Without the source, the target's own skeleton gives the same frame.
    alone = render_preview(glb).panels[0]
    np.testing.assert_allclose(alone.up, [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(alone.facing, [0, -1, 0], atol=1e-12)


@pytest.fixture(scope="module")
def z_up_human(tmp_path_factory):
    """CesiumMan on SMPL turned Z-up (a real Z-up file: the transfer is redone on the turned mesh)."""
    import dataclasses

    s, t, f = pair_files(PAIR)
    src, tgt = cvp_rs.load_rig(s), cvp_rs.load_mesh(t)
    pairs = cvp_rs.load_features(f, src, tgt)
    x, y, z = tgt.positions.T
    turned = dataclasses.replace(tgt, positions=np.stack([x, -z, y], axis=1))  # +Y → +Z, +Z → −Y
    out = tmp_path_factory.mktemp("zup") / "zup.glb"
    tr = cvp_rs.transfer(src, turned, pairs)
    tr.save(out)
    return tr, out


@pytest.mark.parametrize("axis", ["y", "z"])
def test_view_up_is_head_minus_feet_in_y_up_and_z_up_files(transferred, z_up_human, axis):
    tr, glb = z_up_human
    if axis == "y":
        s, t, f = pair_files(PAIR)
        tgt = cvp_rs.load_mesh(t)
        pairs, glb = cvp_rs.load_features(f, cvp_rs.load_rig(s), tgt), transferred
    else:
        tgt, pairs = tr.target, tr.pairs
    panel = render_preview(glb).panels[0]
    up, ahead = _anatomy(pairs.names, tgt.positions[pairs.target_vertex])
    assert _angle(panel.up, up) < 5  # measured 3.0°
    assert _angle(panel.facing, ahead) < 5
    np.testing.assert_allclose(panel.up, np.eye(3)["xyz".index(axis)], atol=1e-12)


def _turn(rig, rot):
    import dataclasses

    m = np.eye(4)
    m[:3, :3] = rot
    return dataclasses.replace(rig, skin_to_world=m @ rig.skin_to_world)


def _rotation(axis, degrees):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    t = np.radians(degrees)
    return np.eye(3) + np.sin(t) * k + (1 - np.cos(t)) * k @ k


@pytest.mark.parametrize(
    "which, axis, degrees",
    [
        ("transferred", [1, 0, 0], 90),  # a Z-up export
        ("transferred", [0, 0, 1], 90),  # lying on its side
        ("transferred", [0, 1, 0], 180),  # facing away
        ("CesiumMan.glb", [1, 2, 3], 37),  # no world axis near: its skin frame's axes are used
        ("Fox.glb", [1, 0, 0], 90),  # a Z-up quadruped source
    ],
)
def test_a_turned_rig_previews_the_same_way_up(transferred, which, axis, degrees):
    """Turning the whole character in its world turns its frame with it: the same picture. (An
    odd angle is tested on sources, whose skin frames are axis-aligned with the character; a
    transfer's skin frame is its armature fit, a degree or two off the target's axes.)"""
    rig = cvp_rs.load_rig(transferred if which == "transferred" else SOURCES / which)
    rot = _rotation(axis, degrees)
    plain, turned = render_preview(rig, frames=0), render_preview(_turn(rig, rot), frames=0)
    for a, b in zip(plain.panels, turned.panels):
        np.testing.assert_allclose(b.up, rot @ a.up, atol=1e-6)
        np.testing.assert_allclose(b.facing, rot @ a.facing, atol=1e-6)
        np.testing.assert_allclose(b.screen(b.vertices), a.screen(a.vertices), atol=1e-6 * np.ptp(a.vertices))
    same = (np.abs(plain.image.astype(int) - turned.image.astype(int)).max(axis=-1) <= 8).mean()
    assert same >= 0.999, same


def test_up_and_facing_override(transferred, tmp_path):
    rig = cvp_rs.load_rig(transferred)
    panel = render_preview(rig, up="x", facing="-z").panels[0]
    np.testing.assert_allclose(panel.up, [1, 0, 0])
    np.testing.assert_allclose(panel.facing, [0, 0, -1])
    # Only `up` given: facing still comes from the skeleton, as left × up, so an upside-down
    # character keeps its left side on the left of the picture (no mirror image): it faces −Z.
    panel = render_preview(rig, up="-y").panels[0]
    np.testing.assert_allclose(panel.facing, [0, 0, -1], atol=1e-12)
    # The CLI takes the same words; giving the found frame changes nothing.
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    assert main(["preview", str(transferred), "-o", str(a), "--quiet"]) == 0
    assert main(["preview", str(transferred), "-o", str(b), "--quiet", "--up", "+y", "--facing", "z"]) == 0
    assert a.read_bytes() == b.read_bytes()
