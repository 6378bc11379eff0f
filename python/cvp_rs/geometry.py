"""Small numpy helpers shared by the façade: transforms and linear blend skinning."""

from __future__ import annotations

import numpy as np


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(…, 4) unit quaternions, glTF order (x, y, z, w) → (…, 3, 3) rotation matrices."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    m = np.empty(q.shape[:-1] + (3, 3))
    m[..., 0, 0] = 1 - 2 * (y * y + z * z)
    m[..., 0, 1] = 2 * (x * y - z * w)
    m[..., 0, 2] = 2 * (x * z + y * w)
    m[..., 1, 0] = 2 * (x * y + z * w)
    m[..., 1, 1] = 1 - 2 * (x * x + z * z)
    m[..., 1, 2] = 2 * (y * z - x * w)
    m[..., 2, 0] = 2 * (x * z - y * w)
    m[..., 2, 1] = 2 * (y * z + x * w)
    m[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return m


def trs_to_matrix(t: np.ndarray, r: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(…, 3) translations, (…, 4) quaternions, (…, 3) scales → (…, 4, 4) matrices T·R·S."""
    t, s = np.asarray(t, dtype=np.float64), np.asarray(s, dtype=np.float64)
    m = np.zeros(t.shape[:-1] + (4, 4))
    m[..., :3, :3] = quat_to_matrix(r) * s[..., None, :]
    m[..., :3, 3] = t
    m[..., 3, 3] = 1.0
    return m


def matrix_to_trs(m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(…, 4, 4) affine matrices without shear → translations, unit quaternions (x, y, z, w), scales.

    A negative determinant is carried by a negative x scale, as glTF importers expect.
    """
    m = np.asarray(m, dtype=np.float64)
    t = m[..., :3, 3].copy()
    a = m[..., :3, :3]
    s = np.linalg.norm(a, axis=-2)
    neg = np.linalg.det(a) < 0
    s[..., 0] = np.where(neg, -s[..., 0], s[..., 0])
    rot = a / s[..., None, :]
    return t, matrix_to_quat(rot), s


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """(…, 3, 3) rotation matrices → (…, 4) unit quaternions (x, y, z, w) with w ≥ 0."""
    r = np.asarray(r, dtype=np.float64)
    flat = r.reshape(-1, 3, 3)
    out = np.empty((len(flat), 4))
    for i, m in enumerate(flat):
        tr = m[0, 0] + m[1, 1] + m[2, 2]
        if tr > 0:
            k = 2.0 * np.sqrt(tr + 1.0)
            q = [(m[2, 1] - m[1, 2]) / k, (m[0, 2] - m[2, 0]) / k, (m[1, 0] - m[0, 1]) / k, k / 4]
        elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
            k = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
            q = [k / 4, (m[0, 1] + m[1, 0]) / k, (m[0, 2] + m[2, 0]) / k, (m[2, 1] - m[1, 2]) / k]
        elif m[1, 1] > m[2, 2]:
            k = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
            q = [(m[0, 1] + m[1, 0]) / k, k / 4, (m[1, 2] + m[2, 1]) / k, (m[0, 2] - m[2, 0]) / k]
        else:
            k = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
            q = [(m[0, 2] + m[2, 0]) / k, (m[1, 2] + m[2, 1]) / k, k / 4, (m[1, 0] - m[0, 1]) / k]
        qa = np.array(q)
        qa /= np.linalg.norm(qa)
        out[i] = -qa if qa[3] < 0 else qa
    return out.reshape(r.shape[:-2] + (4,))


def forward_kinematics(local: np.ndarray, parents: np.ndarray, root: np.ndarray | None = None) -> np.ndarray:
    """Global matrices from (J, 4, 4) local matrices; ``parents[j] < 0`` for roots.

    ``root`` (4, 4), if given, is applied above every root joint. Joints may come in any order.
    """
    n = len(local)
    glob = np.empty_like(local)
    done = np.zeros(n, dtype=bool)
    base = np.eye(4) if root is None else np.asarray(root, dtype=np.float64)

    def solve(j: int) -> None:
        chain = []
        while j >= 0 and not done[j]:
            chain.append(j)
            j = int(parents[j])
        for k in reversed(chain):
            p = int(parents[k])
            glob[k] = (base if p < 0 else glob[p]) @ local[k]
            done[k] = True

    for j in range(n):
        solve(j)
    return glob


def linear_blend_skinning(
    positions: np.ndarray,
    joints: np.ndarray,
    weights: np.ndarray,
    joint_matrices: np.ndarray,
    inverse_bind: np.ndarray,
) -> np.ndarray:
    """v' = Σ_k w_k · G_{j_k} · IBM_{j_k} · v (glTF skinning), weights renormalized per vertex."""
    skin = np.einsum("jab,jbc->jac", joint_matrices, inverse_bind)
    w = np.asarray(weights, dtype=np.float64)
    w = w / w.sum(axis=1, keepdims=True)
    hom = np.concatenate([positions, np.ones((len(positions), 1))], axis=1)
    out = np.zeros((len(positions), 3))
    for k in range(joints.shape[1]):
        m = skin[joints[:, k]]
        out += w[:, k : k + 1] * np.einsum("nab,nb->na", m[:, :3, :], hom)
    return out


def local_bind_trs(bind: np.ndarray, parents: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local TRS of each joint from bind matrices (parents' frames; roots relative to identity)."""
    local = np.empty_like(bind)
    for j, p in enumerate(parents):
        local[j] = bind[j] if p < 0 else np.linalg.inv(bind[p]) @ bind[j]
    return matrix_to_trs(local)
