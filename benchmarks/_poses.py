"""Random smooth trajectories of the paper robot's link, shared by every benchmark case.

Each trajectory starts at the identity (where `wrapjax.paper_initial_state()` holds) and moves
by small random rotation increments: a random-walk spin about the world z-axis (which winds
and unwinds the cables, with wrap / unwrap transitions and several revolutions over long
trajectories) and a smooth tilt of the link axis of at most 0.5 rad (which keeps every base
point far outside the cylinder). Increments stay well under the branch-choice limit.
"""

from __future__ import annotations

import numpy as np

__all__ = ["random_rotations", "rotations_to_quat"]


def random_rotations(B: int, T: int, seed: int = 0) -> np.ndarray:
    """(B, T, 3, 3) float64 rotations R = Rz(theta) Ry(tilt) Rz(-psi) Ry(-tilt) Rz(psi).

    theta: random-walk spin (|increment| <= min(0.03, 40 / T) rad per sample); the tilt (<= 0.5 rad)
    and its azimuth psi vary smoothly and start at 0, so that R[:, 0] = I.
    """
    rng = np.random.default_rng(seed)
    s = np.arange(T, dtype=np.float64) / max(T - 1, 1)
    vmax = min(0.03, 40.0 / max(T, 1))  # at most ~6 revolutions over the trajectory
    v0 = rng.uniform(-vmax, vmax, (B, 1))
    dv = 0.5 * vmax * np.cumsum(rng.normal(size=(B, T)), axis=1) / np.sqrt(max(T, 1))
    vel = np.clip(v0 + dv, -vmax, vmax)
    theta = np.cumsum(vel, axis=1) - vel[:, :1]
    amp = rng.uniform(0.1, 0.5, (B, 1))
    cycles = rng.uniform(0.5, 3.0, (B, 1))
    tilt = amp * np.sin(np.pi * cycles * s[None]) ** 2
    psi = rng.uniform(0, 2 * np.pi, (B, 1)) + 2 * np.pi * rng.uniform(-1, 1, (B, 1)) * s[None]
    # Tilt of angle `tilt` about the horizontal axis at azimuth psi, then the spin.
    ax = np.stack([-np.sin(psi), np.cos(psi), np.zeros_like(psi)], axis=-1)
    ax = np.broadcast_to(ax, (B, T, 3))
    K = np.zeros((B, T, 3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -ax[..., 2], ax[..., 1], -ax[..., 0]
    K = K - np.swapaxes(K, -1, -2)
    st, ct = np.sin(tilt)[..., None, None], np.cos(tilt)[..., None, None]
    Rt = np.eye(3) + st * K + (1 - ct) * (K @ K)
    c, s_ = np.cos(theta), np.sin(theta)
    Rz = np.zeros((B, T, 3, 3))
    Rz[..., 0, 0], Rz[..., 0, 1], Rz[..., 1, 0], Rz[..., 1, 1] = c, -s_, s_, c
    Rz[..., 2, 2] = 1.0
    return Rz @ Rt


def rotations_to_quat(R: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions (w, x, y, z) of rotation matrices (..., 3, 3), w >= 0."""
    R = np.asarray(R, dtype=np.float64)
    tr = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    # Robust branch choice (Shepperd): largest of w, x, y, z.
    d = np.stack([tr, R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]], axis=-1)
    k = np.argmax(d, axis=-1)
    w = np.sqrt(np.maximum(1 + tr, 0)) / 2
    x = np.sqrt(np.maximum(1 + R[..., 0, 0] - R[..., 1, 1] - R[..., 2, 2], 0)) / 2
    y = np.sqrt(np.maximum(1 - R[..., 0, 0] + R[..., 1, 1] - R[..., 2, 2], 0)) / 2
    z = np.sqrt(np.maximum(1 - R[..., 0, 0] - R[..., 1, 1] + R[..., 2, 2], 0)) / 2
    r21, r12 = R[..., 2, 1], R[..., 1, 2]
    r02, r20 = R[..., 0, 2], R[..., 2, 0]
    r10, r01 = R[..., 1, 0], R[..., 0, 1]
    q_w = np.stack([w, (r21 - r12), (r02 - r20), (r10 - r01)], -1)
    q_w[..., 1:] /= 4 * np.where(w > 0, w, 1)[..., None]
    q_x = np.stack([(r21 - r12), x, (r01 + r10), (r02 + r20)], -1)
    q_x[..., [0, 2, 3]] /= 4 * np.where(x > 0, x, 1)[..., None]
    q_y = np.stack([(r02 - r20), (r01 + r10), y, (r12 + r21)], -1)
    q_y[..., [0, 1, 3]] /= 4 * np.where(y > 0, y, 1)[..., None]
    q_z = np.stack([(r10 - r01), (r02 + r20), (r12 + r21), z], -1)
    q_z[..., [0, 1, 2]] /= 4 * np.where(z > 0, z, 1)[..., None]
    q = np.choose(k[..., None], [q_w, q_x, q_y, q_z])
    q = q * np.where(q[..., :1] < 0, -1.0, 1.0)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)
