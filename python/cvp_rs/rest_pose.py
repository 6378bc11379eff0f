"""Which rest pose the output shows, and pose normalization (docs/method.md §6.1).

The core turns every joint's bind frame by its rest-pose correction (``C_j · B_j``), so the
source's rotation keys, copied unchanged, give every bone the source's world orientation at every
key. What is left is what the file shows when no clip plays, the one place these rules live:

- ``rest="target"`` (the default): the nodes' default pose is the bind pose, i.e. the target as it
  was modelled.
- ``rest="source"``: the nodes' default pose is the source's rest pose, so a viewer shows the
  target re-posed into the source's T-/A-pose.
- ``normalize_pose=True``: the target's vertices are re-posed into the source's rest pose and
  written as the bind mesh (same weights, topology and UVs); bind pose and default pose are then
  both the source's rest pose.

The source's **rest pose** is its bind pose (the pose its mesh was modelled and bound in, given by
its inverse bind matrices), not the pose its nodes store: the knight's nodes hold its arms down
while it is bound in a T-pose.

Joints a clip does not animate take, in the source, the source's stored node pose; so that the
output moves like the source in every clip, each clip gets a one-key channel for every such joint
whose mapped stored pose differs from the output's default (:func:`fill_channels`).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Literal

import numpy as np

from .errors import ArgumentError
from .geometry import forward_kinematics, linear_blend_skinning, local_bind_trs, trs_to_matrix
from .results import RestCorrectionEntry

if TYPE_CHECKING:
    from .rig import Clip
    from .transfer import Transfer

RestMode = Literal["target", "source"]
REST_MODES: tuple[RestMode, ...] = ("target", "source")
#: ``refine_pose``: map a second time against the target re-posed into the source's rest pose.
RefineMode = Literal["auto", "always", "never"]
REFINE_MODES: tuple[RefineMode, ...] = ("auto", "always", "never")

#: A correction above this many degrees whose joint's ring was degenerate is named in the report.
LARGE_CORRECTION_DEGREES = 20.0

#: ``refine_pose="auto"`` maps a second time, against the target re-posed into the source's rest
#: pose, when the source's vertices are corrected by more than this many degrees on average (each
#: by its dominant joint's correction): a pose difference of the body, not of a tail or an ear.
REFINE_ABOVE_DEGREES = 15.0

#: A default-pose value closer than this to a clip's value needs no fill channel (radians for
#: rotations, relative to the skeleton's size for translations, absolute for scales).
FILL_TOLERANCE = 1e-6


def check_rest_mode(rest: str, refine_pose: str = "never") -> None:
    if rest not in REST_MODES:
        raise ArgumentError(f"rest: must be one of {', '.join(REST_MODES)}, not {rest!r}")
    if refine_pose not in REFINE_MODES:
        raise ArgumentError(f"refine_pose: must be one of {', '.join(REFINE_MODES)}, not {refine_pose!r}")


def node_pose(tr: Transfer) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The output nodes' default local TRS (translations, xyzw quaternions, scales) per joint."""
    t, q, s = local_bind_trs(tr.bind, tr.source.joint_parents)
    if tr.rest == "source" and not tr.normalized:
        _, q, s = tr.source.bind_local_trs()
    return t, q, s


def root_translation_scale(tr: Transfer) -> float:
    """How much larger the output skeleton is than the source's, in the armature frame (root
    translation keys scale by it): the ratio of the bones' total lengths, over the bones whose
    child's subtree drives vertices. Bone lengths do not change with the pose, so a target in
    another pose gets its root motion at its size (a bounding box of the joints shrinks with the
    arms down: the knight's was 0.65-0.77 of the true scale); without such bones, the joints'
    bounding boxes."""
    src = tr.source
    parents = src.joint_parents
    drives = np.zeros(src.joint_count, dtype=bool)
    drives[np.unique(src.joints[src.weights > 0])] = True
    deforms = drives.copy()
    for _ in range(src.joint_count):  # a subtree deforms when any joint in it drives a vertex
        up = deforms & (parents >= 0)
        deforms[parents[up]] = True
    bones = np.flatnonzero((parents >= 0) & deforms)
    ours = np.linalg.norm(tr.bind[bones, :3, 3] - tr.bind[parents[bones], :3, 3], axis=1).sum()
    theirs = np.linalg.norm(src.bind_positions[bones] - src.bind_positions[parents[bones]], axis=1).sum()
    if len(bones) and ours > 0 and theirs > 0:
        return float(ours / theirs)

    def ext(b: np.ndarray) -> float:
        return float(np.linalg.norm(b.max(0) - b.min(0))) or 1.0

    return ext(tr.bind[:, :3, 3]) / ext(src.bind_positions)


def map_values(
    tr: Transfer,
    joint: int,
    path: str,
    v: np.ndarray,
    cubic: bool,
    local_t: np.ndarray,
    src_t: np.ndarray,
    rho: float,
) -> np.ndarray:
    """Source local values of one joint (keys, or the stored pose as a single key) for the output.

    Rotations and scales copy: every joint's bind frame carries its rest-pose correction, so an
    unchanged local rotation gives the source's world orientation. Translations are the output's
    bind offset plus the source's move from its bind offset (`src_t`, the source's bind-local
    translations) scaled by `rho` (:func:`root_translation_scale`; the armature node above the
    roots applies the aligning similarity): root motion, and joints placed by their own keys (IK
    targets, an IK bake's feet), move at the target's size. CUBICSPLINE tangents scale alike.
    """
    v = v.astype(np.float64)
    if path != "translation":
        return v
    factor = rho
    out = v * factor if cubic else np.empty_like(v)
    vals = slice(1, None, 3) if cubic else slice(None)
    out[vals] = local_t[joint] + (v[vals] - src_t[joint]) * factor
    return out


def fill_channels(tr: Transfer, clip: Clip, rho: float) -> list[tuple[int, str, np.ndarray]]:
    """(joint, path, value) of the one-key channels `clip` needs so that the joints it does not
    animate stand as the source's stored pose puts them (see the module docs)."""
    src = tr.source
    t_node, q_node, s_node = node_pose(tr)
    animated = {(ch.joint, ch.path) for ch in clip.channels if ch.joint >= 0}
    src_t = src.bind_local_trs()[0]
    size = float(np.linalg.norm(tr.bind[:, :3, 3].max(0) - tr.bind[:, :3, 3].min(0))) or 1.0
    out: list[tuple[int, str, np.ndarray]] = []
    for j in range(src.joint_count):
        if (j, "translation") not in animated:
            v = map_values(tr, j, "translation", src.rest_translation[j][None], False, t_node, src_t, rho)[0]
            if np.linalg.norm(v - t_node[j]) > FILL_TOLERANCE * size:
                out.append((j, "translation", v))
        if (j, "rotation") not in animated:
            q = src.rest_rotation[j] / np.linalg.norm(src.rest_rotation[j])
            if 2 * np.arcsin(min(1.0, float(np.linalg.norm(_rel(q, q_node[j]))))) > FILL_TOLERANCE:
                out.append((j, "rotation", q))
        if (j, "scale") not in animated and np.abs(src.rest_scale[j] - s_node[j]).max() > FILL_TOLERANCE:
            out.append((j, "scale", src.rest_scale[j].astype(np.float64)))
    return out


def _rel(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The vector part of conj(a)·b (xyzw): the sine of half the angle between a and b."""
    ax, ay, az, aw = -a[0], -a[1], -a[2], a[3]
    bx, by, bz, bw = b
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def normalized(tr: Transfer) -> Transfer:
    """`tr` with its target re-posed into the source's rest pose as the bind mesh (module docs).

    Every joint takes the source's bind orientation (the correction undone) and keeps its bone
    offsets; the vertices follow by the transferred skin (linear blend skinning, the output's own
    weights), so weights, faces and UVs are unchanged.
    """
    src = tr.source
    t_node, _, _ = local_bind_trs(tr.bind, src.joint_parents)
    _, q_src, s_src = src.bind_local_trs()
    posed = forward_kinematics(trs_to_matrix(t_node, q_src, s_src), src.joint_parents)
    a = tr.armature
    n = len(tr.target.positions)
    skin = a[None] @ posed @ np.linalg.inv(a[None] @ tr.bind)
    positions = linear_blend_skinning(
        np.asarray(tr.target.positions, dtype=np.float64),
        tr.weight_joints[:n].astype(np.int64),
        tr.weights[:n],
        skin,
        np.broadcast_to(np.eye(4), skin.shape),
    )
    target = dataclasses.replace(tr.target, positions=positions)
    joints = (a[None] @ posed)[:, :3, 3]
    return dataclasses.replace(tr, target=target, bind=posed, joints=joints, normalized=True)


def mean_correction_degrees(tr: Transfer) -> float:
    """The source's vertices' mean correction: each vertex's dominant joint's angle, in degrees."""
    src = tr.source
    vec = np.linalg.norm(np.asarray(tr.rest_correction, dtype=np.float64)[:, :3], axis=1)
    degrees = np.degrees(2 * np.arcsin(np.clip(vec, 0.0, 1.0)))
    dominant = src.joints[np.arange(len(src.joints)), np.argmax(src.weights, axis=1)]
    return float(degrees[dominant].mean()) if len(dominant) else 0.0


def needs_refinement(tr: Transfer) -> bool:
    """Whether `tr`'s target stands in another pose than the source's rest pose: a mean
    correction (:func:`mean_correction_degrees`) above :data:`REFINE_ABOVE_DEGREES`."""
    return mean_correction_degrees(tr) > REFINE_ABOVE_DEGREES


def to_posed(normalized_tr: Transfer, first: Transfer, refined: Transfer) -> Transfer:
    """The second pass's rig (`refined`, mapped onto `normalized_tr`'s target: `first`'s target
    re-posed into the source's rest pose) carried back onto `first`'s target as modelled.

    Per joint, the first pass's re-posing is a rigid motion M_j (its bone's skinning transform,
    target space): the refined bind frame is taken back by M_j⁻¹. Weights, UVs and faces carry
    over unchanged (the re-posed target has the same vertices and faces)."""
    a1, a2 = first.armature, refined.armature
    back = np.linalg.inv(a1[None] @ normalized_tr.bind @ np.linalg.inv(a1[None] @ first.bind))
    world = back @ (a2[None] @ refined.bind)
    bind = np.linalg.inv(a2)[None] @ world
    src_linear = first.source.bind_matrices[:, :3, :3]
    c = bind[:, :3, :3] @ np.linalg.inv(src_linear)
    c /= np.cbrt(np.linalg.det(c))[:, None, None]
    from .geometry import matrix_to_quat

    return dataclasses.replace(
        refined,
        target=first.target,
        bind=bind,
        joints=world[:, :3, 3],
        rest_correction=matrix_to_quat(c),
    )


def correction_report(
    names: list[str], rotation: np.ndarray, kind: list[str], ring: np.ndarray
) -> tuple[list[RestCorrectionEntry], list[str]]:
    """(per-joint entries, largest correction first; notes) for the report's ``rest_pose``: one
    note names the joints that drive vertices but whose large correction was not read off their
    own ring (a degenerate ring: the twist, or all of it, taken from the parent)."""
    vec = np.linalg.norm(np.asarray(rotation, dtype=np.float64)[:, :3], axis=1)
    degrees = np.degrees(2 * np.arcsin(np.clip(vec, 0.0, 1.0)))
    order = np.argsort(-degrees, kind="stable")
    entries = [
        RestCorrectionEntry(
            joint=names[j], degrees=float(degrees[j]), kind=kind[j], ring_vertices=int(ring[j])
        )
        for j in order
    ]
    # Kinds whose correction (all of it, or its twist) was not read off the joint's own ring.
    how = {"parent": "all from its parent", "bone_no_ring": "twist from its parent"}
    unread = [j for j in order if degrees[j] > LARGE_CORRECTION_DEGREES and kind[j] in how and ring[j] > 0]
    notes = (
        [
            f"{len(unread)} bone(s) corrected by more than {LARGE_CORRECTION_DEGREES:g} deg without a "
            "usable ring of vertices: "
            + ", ".join(f"{names[j]} {degrees[j]:.1f} ({how[kind[j]]})" for j in unread)
            + "; check their twist in the preview"
        ]
        if unread
        else []
    )
    return entries, notes
