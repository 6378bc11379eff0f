"""Evaluating clips: local joint transforms at a time, forward kinematics, skinning."""

from __future__ import annotations

import numpy as np

from .geometry import forward_kinematics, linear_blend_skinning, trs_to_matrix
from .rig import Channel, Clip, Rig


def _slerp(a: np.ndarray, b: np.ndarray, u: float) -> np.ndarray:
    if np.dot(a, b) < 0:
        b = -b
    d = float(np.clip(np.dot(a, b), -1.0, 1.0))
    if d > 0.9995:
        q = a + u * (b - a)
    else:
        th = np.arccos(d)
        q = (np.sin((1 - u) * th) * a + np.sin(u * th) * b) / np.sin(th)
    return q / np.linalg.norm(q)


def sample_channel(ch: Channel, t: float) -> np.ndarray:
    """Value of a channel at time `t` (clamped to its key range), per glTF §3.11."""
    times = ch.times.astype(np.float64)
    cubic = ch.interpolation == "CUBICSPLINE"
    vals = ch.values.astype(np.float64)
    key = vals[1::3] if cubic else vals
    if t <= times[0] or len(times) == 1:
        return key[0]
    if t >= times[-1]:
        return key[-1]
    i = int(np.searchsorted(times, t, side="right") - 1)
    dt = times[i + 1] - times[i]
    u = (t - times[i]) / dt if dt > 0 else 0.0
    if ch.interpolation == "STEP":
        return key[i]
    if cubic:
        p0, m0 = vals[3 * i + 1], vals[3 * i + 2] * dt
        p1, m1 = vals[3 * (i + 1) + 1], vals[3 * (i + 1)] * dt
        u2, u3 = u * u, u * u * u
        v = (2 * u3 - 3 * u2 + 1) * p0 + (u3 - 2 * u2 + u) * m0 + (-2 * u3 + 3 * u2) * p1 + (u3 - u2) * m1
        return v / np.linalg.norm(v) if ch.path == "rotation" else v
    if ch.path == "rotation":
        return _slerp(key[i], key[i + 1], u)
    return key[i] + u * (key[i + 1] - key[i])


def local_pose(rig: Rig, clip: Clip, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local TRS of every joint at time `t`: the node's rest TRS, overridden by the clip."""
    tr, rot, sc = rig.rest_translation.copy(), rig.rest_rotation.copy(), rig.rest_scale.copy()
    for ch in clip.channels:
        if ch.joint < 0 or ch.path == "weights":
            continue
        v = sample_channel(ch, t)
        {"translation": tr, "rotation": rot, "scale": sc}[ch.path][ch.joint] = v
    return tr, rot, sc


def posed_positions(rig: Rig, clip: Clip, t: float) -> np.ndarray:
    """Skinned vertex positions at time `t`, in the rig's skin space.

    FK starts at the root joints' parent frame, which the loader takes as skin space
    (`Rig.skin_to_world` is that parent's world transform)."""
    glob = forward_kinematics(trs_to_matrix(*local_pose(rig, clip, t)), rig.joint_parents)
    return linear_blend_skinning(rig.positions, rig.joints, rig.weights, glob, rig.inverse_bind_matrices)
