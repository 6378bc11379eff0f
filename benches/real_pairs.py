"""Real-pairs and answer-key benchmark (issue 15): today's pipeline on the feature pairs people mark.

Cases (each run through ``cvp_rs.transfer`` and through the baseline of ``benches/quality.py``,
in the same run):

- every test-data pair (``tests/data/features``) with its file as given (*full*) and with a
  *sparse* subset: bipeds head_top, l_hand, r_hand, l_elbow, r_elbow, l_knee, r_knee and crotch
  (belly where the file has no crotch); quadrupeds nose, tail_tip and the four paws;
- the demo file (Knight → SMPL, the test-data file corrected front/back and at the legs by
  ``tools/correct_knight_features.py``, ``python/cvp_rs/examples``) as an extra row, and the
  test-data file with only its front/back corrected (:func:`knight_front_back_corrected`);
- the answer key: Husky → ``Quaternius_ShibaInu_static.obj`` and ShibaInu →
  ``Quaternius_Husky_static.obj`` with the features of ``benches/place_features.py`` (full, 14
  pairs, and the sparse six), compared with the target's own artist rig;
- reference rows: each artist rig on its own surface (the same metrics, no transfer).

The baseline (``quality.py``): the least-squares affine map of the feature pairs; joints through
it; each target vertex takes the weights of its closest point on the aligned source surface.

Metrics (distances over the target's bbox diagonal unless said otherwise):

``inside``
    Of the source joints that lie inside their own surface (bind positions against the source's
    closed main surface, generalized winding number > 1/2), the share whose transferred position
    lies inside the target (the same test against the target's closed main surface). Goal: all.
``bleed``
    Share of target vertices whose dominant joint's bone is more than twice as far as the nearest
    deforming bone *and* more than 5 % of the diagonal away (:func:`weight_bleed`). Goal ≤ 2 %.
    *Deforming* joint: one with weight > 0 on some source vertex. *Bone of joint j*: the segments
    from j to its parent and to each of its children, counting only links whose both ends
    deform (an IK root or a scene root at the floor is not part of the body; the brief's
    joint-to-parent segment, plus the bone that starts at j, since a glTF joint's weights drive
    the segment from its head towards its children), and, for a joint without deforming
    children, the segment from j onwards along parent → j with its parent bone's length (a
    shin's weights reach the ankle beyond the knee joint; without a deforming parent, the point
    j). A parent/child mix-up at an elbow is therefore never bleed, only a weight on another
    limb or the torso is.
``knee / hip / elbow / shoulder``
    Bipeds only: |(joint − landmark) · up| / height, the mean over left and right, where the
    landmark is the target side of the full feature file's named point (l_knee, r_knee, ...),
    the joint is picked by the per-source table :data:`ANATOMY_JOINTS`, up is the unit vector
    from the heels' midpoint to head_top and the height its length. Goal ≤ 3 %. The artist row
    shows the same difference on the source itself: the landmark is on the skin, the joint
    inside, so a few % is the floor of this metric, not an error of the transfer.
``mirror``
    For every left/right joint pair (:func:`mirror_pairs`): the distance from one joint to the
    mirror image of the other across the target's symmetry plane (fitted to the l_/r_ feature
    points of the full file: :func:`symmetry_plane`); median and max over the pairs.
``answer key``
    Joints by name (the names both rigs share, deforming in both): distance to the artist's
    joint, median and max; weights by name, after merging every joint one of the two artists
    gives no region of its own (dominant on no vertex of its own rig) into its nearest ancestor
    that both do (:func:`merge_labels`): L1 per vertex (mean) and the share of vertices whose
    dominant merged joint agrees. The static targets are the rigs' bind-pose main surfaces;
    vertices are matched 1:1 by position (checked: ≤ 1e-6 of the diagonal, a bijection).
    Goal: joint median ≤ 1 %, dominant agreement ≥ 90 %.

Run: ``python benches/real_pairs.py [--out benches/results/real_pairs.md] [--pictures DIR]``
(about a minute on 2 cores). Writes the markdown table (also to stdout), ``.json`` beside it,
a preview per case into ``--pictures`` (default: a temporary folder, printed) and a small
contact sheet ``real_pairs_sheet.png`` beside ``--out``.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import re
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import cvp_rs
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests"))
from data_paths import FEATURES, SOURCES, TARGETS, require_data  # noqa: E402
from place_features import ANSWER_KEY_PAIRS, SPARSE_QUADRUPED, feature_path  # noqa: E402
from quality import _source_dense, apply, closest_points, remesh  # noqa: E402

SPARSE_BIPED = ["head_top", "l_hand", "r_hand", "l_elbow", "r_elbow", "l_knee", "r_knee", "crotch"]
DEMO = HERE.parent / "python" / "cvp_rs" / "examples" / "Quaternius_KnightCharacter__SMPL_human_man.json"
GOALS = {"inside": 1.0, "bleed": 0.02, "height": 0.03, "ak_joint_median": 0.01, "ak_dominant": 0.90}
BLEED_RATIO, BLEED_MIN = 2.0, 0.05

#: Landmark → joint, per source, checked against the joint names (``cvp-rs info``) and the bind
#: positions: each joint is the one nearest its landmark on the source, except where the source's
#: own landmark file is off (the Knight's l_knee lies at its hip socket's height: its LowerLeg
#: joint, at 14 % of the height, is the knee). CesiumMan's names carry no anatomy: its arm
#: chains are torso_joint_3 → arm_joint_L__4_ (shoulder) → L__3_ (elbow) → L__2_ (wrist) and
#: → arm_joint_R → R__2_ → R__3_; its legs leg_joint_X_1 (hip) → _2 (knee) → _3 (ankle) → _5.
ANATOMY_JOINTS = {
    "CesiumMan": {
        "knee": ("leg_joint_L_2", "leg_joint_R_2"),
        "hip": ("leg_joint_L_1", "leg_joint_R_1"),
        "elbow": ("Skeleton_arm_joint_L__3_", "Skeleton_arm_joint_R__2_"),
        "shoulder": ("Skeleton_arm_joint_L__4_", "Skeleton_arm_joint_R"),
    },
    "Quaternius_KnightCharacter": {
        "knee": ("LowerLeg.L", "LowerLeg.R"),
        "hip": ("UpperLeg.L", "UpperLeg.R"),
        "elbow": ("LowerArm.L", "LowerArm.R"),
        "shoulder": ("UpperArm.L", "UpperArm.R"),
    },
}
ANATOMY = ("knee", "hip", "elbow", "shoulder")


# --- metric functions (tests/test_real_pairs_metrics.py) ----------------------------------------


def dense_weights(joints: np.ndarray, weights: np.ndarray, count: int) -> np.ndarray:
    """(N, count) weights from (N, k) joint indices and weights."""
    d = np.zeros((len(joints), count))
    rows = np.repeat(np.arange(len(joints)), joints.shape[1])
    np.add.at(d, (rows, joints.ravel().astype(np.int64)), weights.ravel().astype(np.float64))
    return d


def segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, S) distance from each point p to each segment a[s]–b[s] (a point when a == b)."""
    d = b - a
    dd = np.einsum("ij,ij->i", d, d)
    t = np.einsum("nsj,sj->ns", p[:, None] - a[None], d) / np.where(dd > 0, dd, 1.0)
    t = np.clip(np.where(dd > 0, t, 0.0), 0, 1)
    closest = a[None] + t[..., None] * d[None]
    return np.linalg.norm(p[:, None] - closest, axis=2)


def bone_segments(joints: np.ndarray, parents: np.ndarray, deforming: np.ndarray):
    """(owner, a, b): every segment of every deforming joint's bone (see the module docs)."""
    owner, seg_a, seg_b = [], [], []
    kids: list[list[int]] = [[] for _ in range(len(joints))]
    for j, p in enumerate(parents):
        if p >= 0:
            kids[p].append(j)
    for j in np.flatnonzero(deforming):
        p = int(parents[j])
        links = [c for c in kids[j] if deforming[c]] + ([p] if p >= 0 and deforming[p] else [])
        for k in links:
            owner.append(j)
            seg_a.append(joints[j])
            seg_b.append(joints[k])
        if not any(deforming[c] for c in kids[j]) and p >= 0 and deforming[p]:
            owner.append(j)
            seg_a.append(joints[j])
            seg_b.append(2 * joints[j] - joints[p])
        if not links:
            owner.append(j)
            seg_a.append(joints[j])
            seg_b.append(joints[j])
    return np.array(owner, dtype=np.int64), np.array(seg_a), np.array(seg_b)


def bone_distances(points: np.ndarray, joints: np.ndarray, parents: np.ndarray, deforming: np.ndarray):
    """(N, J) distance from each point to each joint's bone (inf for joints that do not deform)."""
    owner, a, b = bone_segments(joints, parents, deforming)
    seg = segment_distance(points, a, b)
    out = np.full((len(points), len(joints)), np.inf)
    for j in np.unique(owner):
        out[:, j] = seg[:, owner == j].min(1)
    return out


def weight_bleed(
    points: np.ndarray,
    dominant: np.ndarray,
    joints: np.ndarray,
    parents: np.ndarray,
    deforming: np.ndarray,
    diagonal: float,
) -> np.ndarray:
    """(N,) bool: the vertex's dominant joint's bone is > BLEED_RATIO × the nearest deforming
    bone's distance and > BLEED_MIN × `diagonal` away."""
    d = bone_distances(points, joints, parents, deforming)
    own = d[np.arange(len(points)), dominant]
    return (own > BLEED_RATIO * d.min(1)) & (own > BLEED_MIN * diagonal)


def symmetry_plane(left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, float]:
    """(unit normal towards the left, offset): the plane n·x = offset that best mirrors the
    (K, 3) left points onto the right ones: n is the principal direction of the differences,
    the plane passes through the midpoints' mean."""
    diff = left - right
    _, _, vt = np.linalg.svd(diff, full_matrices=False)
    n = vt[0] * np.sign(vt[0] @ diff.sum(0))
    return n, float(n @ ((left + right) / 2).mean(0))


def reflect(points: np.ndarray, plane: tuple[np.ndarray, float]) -> np.ndarray:
    n, off = plane
    return points - 2 * ((points @ n) - off)[:, None] * n[None]


def side_of(name: str) -> int:
    """+1 for a name marked left (token l / left), −1 right, 0 neither: `Thumb.R`, `b_LeftLeg01_015`,
    `leg_joint_L_1`, `Skeleton_arm_joint_R__2_`."""
    tokens = {
        t.lower()
        for part in re.split(r"[^A-Za-z0-9]+", name)
        for t in re.findall(r"[A-Z]?[a-z]+|[A-Z]+", part)
    }
    return int(bool(tokens & {"l", "left"})) - int(bool(tokens & {"r", "right"}))


def mirror_pairs(
    names: list[str], joints: np.ndarray, candidates: np.ndarray, plane
) -> list[tuple[int, int]]:
    """Left/right joint pairs: joints marked left and right by name (:func:`side_of`), among
    `candidates`, paired as mutual nearest neighbours of each other's mirror image across
    `plane` on the rig they come from. By position, not by name: CesiumMan's arm joints are
    numbered differently on each side (L__4_ ↔ R) and the Knight's thumbs carry the other
    side's letter."""
    left = [j for j in np.flatnonzero(candidates) if side_of(names[j]) > 0]
    right = [j for j in np.flatnonzero(candidates) if side_of(names[j]) < 0]
    if not left or not right:
        return []
    d = np.linalg.norm(reflect(joints[left], plane)[:, None] - joints[right][None], axis=2)
    pairs = []
    for a in range(len(left)):
        b = int(np.argmin(d[a]))
        if int(np.argmin(d[:, b])) == a:
            pairs.append((int(left[a]), int(right[b])))
    return pairs


def mirror_asymmetry(joints: np.ndarray, pairs: list[tuple[int, int]], plane, diagonal: float) -> np.ndarray:
    """(P,) |joint_l − mirror(joint_r)| / diagonal for each pair."""
    if not pairs:
        return np.zeros(0)
    a = joints[[p for p, _ in pairs]]
    b = reflect(joints[[q for _, q in pairs]], plane)
    return np.linalg.norm(a - b, axis=1) / diagonal


def merge_labels(parents: np.ndarray, names: list[str], keep: set[str]) -> list[str | None]:
    """Per joint, the name it is compared under: its own if in `keep`, else its nearest ancestor's
    in `keep` (None if no ancestor is)."""
    out: list[str | None] = []
    for j in range(len(names)):
        k = j
        while k >= 0 and names[k] not in keep:
            k = int(parents[k])
        out.append(names[k] if k >= 0 else None)
    return out


def merged_dense(dense: np.ndarray, labels: list[str | None], order: list[str]) -> np.ndarray:
    """(N, len(order)) weights summed per label (joints labelled None dropped)."""
    out = np.zeros((len(dense), len(order)))
    col = {n: i for i, n in enumerate(order)}
    for j, lb in enumerate(labels):
        if lb is not None:
            out[:, col[lb]] += dense[:, j]
    return out


def winding_inside(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(P,) generalized winding number > 1/2 against a closed surface (the core's volume-map test,
    through an identity cage)."""
    return cvp_rs.volume_map(vertices, faces, vertices, points, vertices, faces).inside


def height_frame(named: dict[str, np.ndarray]) -> tuple[np.ndarray, float]:
    """(unit up, height) from the heels' midpoint to head_top."""
    v = named["head_top"] - (named["l_heel"] + named["r_heel"]) / 2
    h = float(np.linalg.norm(v))
    return v / h, h


# --- cases ----------------------------------------------------------------------------------------


@dataclass
class Case:
    label: str
    source: Path
    target: Path
    features: Path
    subset: list[str] | None  # None: the file as given
    answer_key: Path | None = None  # the target's own rig
    #: Pairs from cvp_rs.suggest_features instead of the file (which still gives the landmarks).
    suggest: bool = False


def biped(name: str) -> bool:
    return "SMPL" in name


#: Keyword arguments every ``cvp_rs.transfer`` of the run gets (``--option KEY=VALUE``).
TRANSFER_OPTIONS: dict[str, object] = {}
#: With ``--remesh F``: every target remeshed as the quality benchmark does (subdivided ×2, then
#: decimated to F × its face count), a perturbed copy of the same shape; None: as loaded.
REMESH: list[float | None] = [None]
#: The test-data Knight file with the knight's side mirrored front/back (see benches/README.md,
#: "The Knight file is a mirror image"): written by ``knight_front_back_corrected``.
KNIGHT_CORRECTED = HERE / "features" / "Quaternius_KnightCharacter__SMPL_human_man.front_back_corrected.json"


def knight_front_back_corrected(out: Path = KNIGHT_CORRECTED) -> Path:
    """The test-data Knight → SMPL file with only its front/back mirror corrected (rule 1 of
    ``tools/correct_knight_features.py``; the demo's file applies rule 2 too, re-placing the leg
    points). Target points and names are kept. A stated rule, so the benchmark can show what the
    pairs would give if they were not a mirror image."""
    sys.path.insert(0, str(HERE.parent / "tools"))
    from correct_knight_features import reflect_front_back

    src = FEATURES / "Quaternius_KnightCharacter__SMPL_human_man.json"
    rig = cvp_rs.load_rig(SOURCES / "Quaternius_KnightCharacter.glb")
    data = reflect_front_back(json.loads(src.read_text()), rig)
    data["note"] = f"written by benches/real_pairs.py knight_front_back_corrected() from {src.name}"
    out.write_text(json.dumps(data, indent=1) + "\n")
    return out


def all_cases(suggest: bool = False) -> list[Case]:
    """Every case; with `suggest`, each pair (not the extra demo rows) once more with suggested
    pairs."""
    out = []
    for fp in sorted(FEATURES.glob("*.json")):
        s, t = fp.stem.split("__")
        src, tgt = SOURCES / f"{s}.glb", next(TARGETS.glob(t + ".*"))
        names = [p["name"] for p in json.loads(fp.read_text())["pairs"]]
        if biped(t):
            sparse = [n if n != "crotch" or "crotch" in names else "belly" for n in SPARSE_BIPED]
        else:
            sparse = SPARSE_QUADRUPED
        out.append(Case(f"{s} → {t}", src, tgt, fp, None))
        out.append(Case(f"{s} → {t}", src, tgt, fp, sparse))
        if fp.name == DEMO.name:
            out.append(Case(f"{s} → {t} (demo file)", src, tgt, DEMO, None))
            fixed = knight_front_back_corrected()
            out.append(Case(f"{s} → {t} (front/back corrected)", src, tgt, fixed, None))
            out.append(Case(f"{s} → {t} (front/back corrected)", src, tgt, fixed, sparse))
    for s, t in ANSWER_KEY_PAIRS:
        src, tgt = SOURCES / s, TARGETS / t
        key = SOURCES / (Path(t).stem.removesuffix("_static") + ".glb")
        for subset in (None, SPARSE_QUADRUPED):
            out.append(Case(f"{src.stem} → {tgt.stem} (key)", src, tgt, feature_path(s, t), subset, key))
    if suggest:
        extra = []
        seen = set()
        for c in out:
            plain = "(" not in c.label.replace("(key)", "")
            if c.subset is None and (c.source, c.target) not in seen and plain:
                seen.add((c.source, c.target))
                extra.append(Case(c.label, c.source, c.target, c.features, None, c.answer_key, suggest=True))
        out += extra
    return out


def _features(case: Case) -> dict:
    data = json.loads(case.features.read_text())
    if case.subset is not None:
        by = {p["name"]: p for p in data["pairs"]}
        data = {"format": data["format"], "pairs": [by[n] for n in case.subset]}
    return data


def _named_target_points(case: Case) -> dict[str, np.ndarray]:
    """The target side of the FULL feature file, by name."""
    return {p["name"]: np.asarray(p["target"], float) for p in json.loads(case.features.read_text())["pairs"]}


def _named_source_points(rig: cvp_rs.Rig, path: Path) -> dict[str, np.ndarray]:
    m = rig.mesh_to_skin
    return {
        p["name"]: np.asarray(p["source"], float) @ m[:3, :3].T + m[:3, 3]
        for p in json.loads(path.read_text())["pairs"]
    }


def _plane(named: dict[str, np.ndarray]):
    ks = sorted(k[2:] for k in named if k.startswith("l_") and "r_" + k[2:] in named)
    return symmetry_plane(np.array([named["l_" + k] for k in ks]), np.array([named["r_" + k] for k in ks]))


def _closed(surface: cvp_rs.Surface) -> tuple[np.ndarray, np.ndarray]:
    if surface.closed_positions is not None:
        return surface.closed_positions, surface.closed_faces
    return surface.main_positions, surface.main_faces


def rig_metrics(
    names: list[str],
    parents: np.ndarray,
    deforming: np.ndarray,
    joints: np.ndarray,
    points: np.ndarray,
    dense: np.ndarray,
    diagonal: float,
    named: dict[str, np.ndarray],
    anatomy: dict | None,
    pairs: list[tuple[int, int]],
) -> dict:
    """Bleed, heights and mirror asymmetry of one rig (joints, per-vertex dense weights) on
    `points`, with the landmarks `named` in the same space."""
    dominant = np.argmax(dense, axis=1)
    bleed = weight_bleed(points, dominant, joints, parents, deforming, diagonal)
    out = {"bleed": float(bleed.mean())}
    if anatomy is not None:
        up, h = height_frame(named)
        for part in ANATOMY:
            errs = [
                abs(float((joints[names.index(jn)] - named[f"{side}_{part}"]) @ up)) / h
                for side, jn in zip("lr", anatomy[part])
            ]
            out[part] = float(np.mean(errs))
    asym = mirror_asymmetry(joints, pairs, _plane(named), diagonal)
    out["mirror_median"] = float(np.median(asym)) if len(asym) else float("nan")
    out["mirror_max"] = float(asym.max()) if len(asym) else float("nan")
    out["mirror_pairs"] = len(pairs)
    return out


def _remeshed(mesh: cvp_rs.Mesh, factor: float) -> cvp_rs.Mesh:
    """`mesh`'s main surface remeshed (benches/quality.py's ``remesh``): the feature files'
    target points, being positions, snap onto it like onto the original."""
    s = mesh.surface()
    v, f = remesh(np.asarray(s.main_positions, np.float64), np.asarray(s.main_faces, np.int64), factor)
    return cvp_rs.Mesh(mesh.path, v, f, np.zeros(len(v), np.int64), ["remeshed"])


def run_case(case: Case, pictures: Path | None) -> dict:
    rig = cvp_rs.load_rig(case.source)
    tgt = cvp_rs.load_mesh(case.target)
    if REMESH[0] is not None:
        tgt = _remeshed(tgt, REMESH[0])
    if case.suggest:
        pairs = cvp_rs.suggest_features(rig, tgt)
    else:
        data = _features(case)
        if REMESH[0] is not None:
            # The file's target points are the original's vertices: each goes to the remeshed
            # copy's nearest vertex.
            for p in data["pairs"]:
                if isinstance(p["target"], list):
                    d = ((tgt.positions - np.asarray(p["target"], float)) ** 2).sum(1)
                    p["target"] = int(np.argmin(d))
        pairs = cvp_rs.parse_features(data, rig, tgt, path=str(case.features))
    ssurf, tsurf = rig.surface(), tgt.surface()
    tp = tgt.positions
    diag = tsurf.bbox_diagonal
    src_dense = _source_dense(rig)
    deforming = src_dense.sum(0) > 0
    src_inside = winding_inside(rig.bind_positions, *_closed(ssurf))
    named_t = _named_target_points(case)
    src_named = _named_source_points(rig, case.features)
    src_plane = _plane(src_named)
    lr = mirror_pairs(rig.joint_names, rig.bind_positions, deforming, src_plane)
    anatomy = ANATOMY_JOINTS.get(rig_name(case.source)) if biped(case.target.stem) else None

    t = time.perf_counter()
    tr = cvp_rs.transfer(rig, tgt, pairs, **TRANSFER_OPTIONS)  # type: ignore[arg-type]
    t_cvp = time.perf_counter() - t
    n = len(tp)
    cvp_dense = dense_weights(tr.weight_joints[:n], tr.weights[:n], rig.joint_count)

    # The baseline of benches/quality.py, in the target's own coordinates.
    fs, ft = rig.positions[pairs.source_vertex], tp[pairs.target_vertex]
    sol, *_ = np.linalg.lstsq(np.hstack([fs, np.ones((len(fs), 1))]), ft, rcond=None)
    aff = np.eye(4)
    aff[:3, :] = sol.T
    b_joints = apply(aff, rig.bind_positions)
    b_face, b_bary, _ = closest_points(tp, apply(aff, rig.positions), rig.faces)
    b_dense = np.einsum("nk,nkj->nj", b_bary, src_dense[rig.faces[b_face]])
    t_inside = _closed(tsurf)

    row = {
        "case": case.label,
        "features": "suggested" if case.suggest else "full" if case.subset is None else "sparse",
        "feature_file": case.features.name,
        "pairs": len(pairs),
        "pairs_used": tr.report["feature_pairs"],
        "time_cvp_s": t_cvp,
        "joints_outside_target": tr.report["joints_outside_target"],
    }
    for key, joints, dense, inside in (
        ("cvp", tr.joints, cvp_dense, tr.joint_inside),
        ("base", b_joints, b_dense, winding_inside(b_joints, *t_inside)),
    ):
        m = rig_metrics(
            rig.joint_names, rig.joint_parents, deforming, joints, tp, dense, diag, named_t, anatomy, lr
        )
        m["inside"] = float((inside & src_inside).sum() / max(src_inside.sum(), 1))
        if case.answer_key is not None:
            m.update(answer_key(rig, case.answer_key, tgt, joints, dense, diag))
        row.update({f"{key}_{k}": v for k, v in m.items()})
    if pictures is not None:
        glb = pictures / f"{_slug(case)}.glb"
        tr.save(glb)
        from cvp_rs.preview import render_preview

        png = pictures / f"{_slug(case)}.png"
        render_preview(glb, panel_width=300).save(png)
        glb.unlink()
        row["picture"] = png.name  # relative to --pictures: the committed JSON names no temp folder
    return row


def rig_name(path: Path) -> str:
    return path.stem


def _slug(case: Case) -> str:
    kind = "suggested" if case.suggest else "full" if case.subset is None else "sparse"
    base = f"{case.source.stem}__{case.target.stem}__{kind}"
    if case.features == DEMO:
        return base + "__demo"
    return base + ("__corrected" if case.features == KNIGHT_CORRECTED else "")


def _key_vertex_map(key: cvp_rs.Rig, tgt: cvp_rs.Mesh) -> np.ndarray:
    """Per target vertex, the key rig's raw vertex at the same position (skin space = the OBJ's
    POSITION space moved by mesh_to_skin); a bijection onto the key's main surface, checked."""
    s = key.surface()
    m = key.mesh_to_skin
    p = tgt.positions @ m[:3, :3].T + m[:3, 3]
    d2 = ((p[:, None] - s.main_positions[None]) ** 2).sum(2)
    near = d2.argmin(1)
    gap = float(np.sqrt(d2.min(1)).max()) / s.bbox_diagonal
    if gap > 1e-6 or len(np.unique(near)) != len(p):
        raise RuntimeError(f"{tgt.path}: not the bind-pose main surface of {key.path} (gap {gap:.2e})")
    return s.raw_of_main_vertex[near]


def answer_key(
    rig: cvp_rs.Rig, key_path: Path, tgt: cvp_rs.Mesh, joints: np.ndarray, dense: np.ndarray, diag: float
) -> dict:
    key = cvp_rs.load_rig(key_path)
    raw = _key_vertex_map(key, tgt)
    key_dense = _source_dense(key)[raw]
    # The key's joints in the target's (OBJ) coordinates.
    inv = np.linalg.inv(key.mesh_to_skin)
    key_joints = apply(inv, key.bind_positions)
    s_def = _source_dense(rig).sum(0) > 0
    k_def = key_dense.sum(0) > 0
    shared = [n for n in rig.joint_names if n in key.joint_names]
    both = [n for n in shared if s_def[rig.joint_names.index(n)] and k_def[key.joint_names.index(n)]]
    err = np.array(
        [
            np.linalg.norm(joints[rig.joint_names.index(n)] - key_joints[key.joint_names.index(n)])
            for n in both
        ]
    )
    err_all = np.array(
        [
            np.linalg.norm(joints[rig.joint_names.index(n)] - key_joints[key.joint_names.index(n)])
            for n in shared
        ]
    )
    # Regions of their own, each artist on its own mesh.
    s_own = {
        rig.joint_names[j]
        for j in np.unique(np.argmax(_source_dense(rig)[rig.surface().raw_of_main_vertex], 1))
    }
    k_own = {key.joint_names[j] for j in np.unique(np.argmax(key_dense, 1))}
    keep = s_own & k_own
    order = sorted(keep)
    a = merged_dense(dense, merge_labels(rig.joint_parents, rig.joint_names, keep), order)
    b = merged_dense(key_dense, merge_labels(key.joint_parents, key.joint_names, keep), order)
    return {
        "ak_joint_median": float(np.median(err) / diag),
        "ak_joint_max": float(err.max() / diag),
        "ak_joint_median_all_shared": float(np.median(err_all) / diag),
        "ak_joints_compared": len(both),
        "ak_weight_l1": float(np.abs(a - b).sum(1).mean()),
        "ak_dominant": float((np.argmax(a, 1) == np.argmax(b, 1)).mean()),
        "ak_labels": len(order),
    }


def reference_row(source: Path, features: Path) -> dict:
    """An artist rig on its own surface: its own joints and weights, landmarks from the source
    side of `features`."""
    rig = cvp_rs.load_rig(source)
    s = rig.surface()
    pts = s.main_positions
    dense = _source_dense(rig)[s.raw_of_main_vertex]
    deforming = _source_dense(rig).sum(0) > 0
    named = _named_source_points(rig, features)
    lr = mirror_pairs(rig.joint_names, rig.bind_positions, deforming, _plane(named))
    anatomy = ANATOMY_JOINTS.get(rig_name(source)) if "l_heel" in named else None
    m = rig_metrics(
        rig.joint_names,
        rig.joint_parents,
        deforming,
        rig.bind_positions,
        pts,
        dense,
        s.bbox_diagonal,
        named,
        anatomy,
        lr,
    )
    inside = winding_inside(rig.bind_positions, *_closed(s))
    m["joints_inside_own_surface"] = f"{int(inside.sum())}/{rig.joint_count}"
    return {"case": f"{source.stem} (artist rig on its own surface)", "features": "—", "pairs": 0, **m}


# --- report ---------------------------------------------------------------------------------------


def _pct(x) -> str:
    return "—" if x is None or (isinstance(x, float) and np.isnan(x)) else f"{100 * x:.1f}%"


def _pairs(r: dict) -> str:
    """Given pairs, and the pairs used when the completion added some."""
    used = r.get("pairs_used", r["pairs"])
    return str(r["pairs"]) if used == r["pairs"] else f"{r['pairs']} → {used}"


def markdown(rows: list[dict], refs: list[dict]) -> str:
    out = io.StringIO()
    out.write(
        "| case | features | pairs | inside cvp / base | bleed cvp / base | knee | hip | elbow | shoulder "
        "| mirror median (max) cvp / base |\n|---|---|---|---|---|---|---|---|---|---|\n"
    )
    for r in rows:
        if "error" in r:
            out.write(f"| {r['case']} | {r['features']} | {r['pairs']} | error: {r['error']} |||||||\n")
            continue
        cells = [
            f"{_pct(r['cvp_inside'])} / {_pct(r['base_inside'])}",
            f"{_pct(r['cvp_bleed'])} / {_pct(r['base_bleed'])}",
        ]
        cells += [f"{_pct(r.get('cvp_' + p))} / {_pct(r.get('base_' + p))}" for p in ANATOMY]
        cells.append(
            f"{_pct(r['cvp_mirror_median'])} ({_pct(r['cvp_mirror_max'])}) / "
            f"{_pct(r['base_mirror_median'])} ({_pct(r['base_mirror_max'])})"
        )
        out.write(f"| {r['case']} | {r['features']} | {_pairs(r)} | " + " | ".join(cells) + " |\n")
    out.write(
        "\nReference: each artist rig on its own surface (landmarks: the source side of its feature file)\n\n"
    )
    out.write(
        "| rig | joints inside own surface | bleed | knee | hip | elbow | shoulder | mirror median (max) |\n"
    )
    out.write("|---|---|---|---|---|---|---|---|\n")
    for r in refs:
        out.write(
            f"| {r['case'].split(' ')[0]} | {r['joints_inside_own_surface']} | {_pct(r['bleed'])} | "
            + " | ".join(_pct(r.get(p)) for p in ANATOMY)
            + f" | {_pct(r['mirror_median'])} ({_pct(r['mirror_max'])}) |\n"
        )
    keys = [r for r in rows if "cvp_ak_dominant" in r]
    if keys:
        out.write("\nAnswer key: the transfer against the target's own artist rig\n\n")
        out.write(
            "| case | features | pairs | joint median cvp / base | joint max cvp / base "
            "| weight L1 cvp / base | dominant joint agrees cvp / base |\n|---|---|---|---|---|---|---|\n"
        )
        for r in keys:
            cells = [
                f"{_pct(r['cvp_ak_joint_median'])} / {_pct(r['base_ak_joint_median'])}",
                f"{_pct(r['cvp_ak_joint_max'])} / {_pct(r['base_ak_joint_max'])}",
                f"{r['cvp_ak_weight_l1']:.3f} / {r['base_ak_weight_l1']:.3f}",
                f"{_pct(r['cvp_ak_dominant'])} / {_pct(r['base_ak_dominant'])}",
            ]
            out.write(f"| {r['case']} | {r['features']} | {_pairs(r)} | " + " | ".join(cells) + " |\n")
    return out.getvalue()


def contact_sheet(pngs: list[Path], out: Path, thumb: int = 240) -> None:
    """The pictures side by side, each cut to its first row (bind pose, front and side) and
    shrunk to `thumb` pixels high, as one small PNG (palette-quantized to stay under ~300 kB)."""
    from PIL import Image, ImageDraw

    tiles = []
    for p in pngs:
        im = Image.open(p).convert("RGB")
        im = im.resize((max(1, round(im.width * thumb / im.height)), thumb))
        tiles.append((p.stem, im))
    cols = 4
    w = max(t.width for _, t in tiles)
    rows = (len(tiles) + cols - 1) // cols
    sheet = Image.new("RGB", (cols * w, rows * (thumb + 14)), "white")
    draw = ImageDraw.Draw(sheet)
    for i, (name, t) in enumerate(tiles):
        x, y = (i % cols) * w, (i // cols) * (thumb + 14)
        sheet.paste(t, (x, y + 14))
        draw.text((x + 2, y), name.replace("Quaternius_", "").replace("_human_man", ""), fill="black")
    sheet.quantize(colors=128).save(out, optimize=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(HERE / "results" / "real_pairs.md"))
    ap.add_argument("--pictures", default=None, help="folder for the previews (default: a temporary one)")
    ap.add_argument("--no-pictures", action="store_true")
    ap.add_argument(
        "--suggest", action="store_true", help="add a row per pair with cvp_rs.suggest_features' pairs"
    )
    ap.add_argument(
        "--remesh",
        type=float,
        default=None,
        metavar="F",
        help="remesh every target first (subdivide x2, decimate to F x its faces): a perturbed copy; "
        "answer-key cases are left out (they compare vertex by vertex)",
    )
    ap.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a keyword for every cvp_rs.transfer (JSON value, e.g. complete=false)",
    )
    args = ap.parse_args(argv)
    for kv in args.option:
        k, _, v = kv.partition("=")
        TRANSFER_OPTIONS[k] = json.loads(v)
    require_data()
    pictures = None if args.no_pictures else Path(args.pictures or tempfile.mkdtemp(prefix="real_pairs_"))
    if pictures is not None:
        pictures.mkdir(parents=True, exist_ok=True)
    rows = []
    REMESH[0] = args.remesh
    for c in all_cases(args.suggest):
        if args.remesh is not None and c.answer_key is not None:
            continue
        t = time.perf_counter()
        try:
            r = run_case(c, pictures)
        except cvp_rs.CvpError as e:
            r = {
                "case": c.label,
                "features": "full" if c.subset is None else "sparse",
                "pairs": 0,
                "error": str(e),
            }
        rows.append(r)
        print(f"{c.label} [{r['features']}]: {time.perf_counter() - t:.1f} s", flush=True)
    refs = []
    for fp in sorted(FEATURES.glob("*.json")):
        refs.append(reference_row(SOURCES / (fp.stem.split("__")[0] + ".glb"), fp))
    refs.append(reference_row(SOURCES / "Quaternius_ShibaInu.glb", feature_path(*ANSWER_KEY_PAIRS[1])))
    text = markdown(rows, refs)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        "# Real pairs and the answer key "
        f"(generated by benches/real_pairs.py, {time.strftime('%Y-%m-%d')})\n\n"
        f"cvp-rs {cvp_rs.__version__}; goals: inside 100 %, bleed ≤ 2 %, heights ≤ 3 % of the height, "
        "answer key joint median ≤ 1 % of the diagonal and dominant agreement ≥ 90 %. "
        "cvp = cvp_rs.transfer, base = affine + closest point (benches/quality.py), same run.\n\n" + text
    )
    out.with_suffix(".json").write_text(
        json.dumps({"cases": rows, "reference": refs}, indent=1, default=float) + "\n"
    )
    if pictures is not None:
        pngs = [pictures / r["picture"] for r in rows if "picture" in r]
        contact_sheet(pngs, out.parent / "real_pairs_sheet.png")
        print(f"pictures: {pictures}")
    print(text)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("RAYON_NUM_THREADS", "2")
    sys.exit(main())
