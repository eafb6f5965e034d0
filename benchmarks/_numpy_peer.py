"""Vectorised NumPy implementation of the wrapjax model, a benchmark peer.

The same formulas as `wrapjax.rollout` (model.md sections 2-4), vectorised over poses with
NumPy: the geometry and the kinematics act on whole (B, T, m) arrays at once, and the
per-sample wrap-state recurrence is a Python loop over T whose body acts on (B, m) arrays.
float64 only (NumPy's default); no substeps, no finite link.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["rollout"]

TWO_PI = 2.0 * math.pi


def rollout(a, P, rA, h, R, lam0, w0, max_step_rad: float = 0.5 * math.pi) -> dict:
    """Rollout of B trajectories of T samples.

    Args:
        a: cylinder radius; P: (m, 3) base points; rA, h: (m,).
        R: (B, T, 3, 3) link-to-world rotations.
        lam0, w0: (m,) initial wrap directions and wrap angles (the same for every trajectory).
        max_step_rad: largest accepted wrap-angle change per sample.

    Returns:
        dict with length, wrap_angle, lam, n, pitch, valid (B, T, m) and leave_point,
        direction, jacobian (B, T, m, 3), as `wrapjax.RolloutOutput`.
    """
    a = float(a)
    P = np.asarray(P, dtype=np.float64)
    R = np.asarray(R, dtype=np.float64)
    Bn, T = R.shape[:2]
    m = P.shape[0]
    c, s = np.cos(rA), np.sin(rA)
    # Geometry: P_i in {O_i} for every pose.
    p_link = np.einsum("btkj,mk->btjm", R, P)  # R^T P, (B, T, 3, m)
    x = c * p_link[:, :, 0] + s * p_link[:, :, 1]
    y = -s * p_link[:, :, 0] + c * p_link[:, :, 1]
    z = p_link[:, :, 2] - h
    rho2 = x * x + y * y
    outside = rho2 > a * a
    rho2_s = np.where(outside, rho2, 4.0 * a * a)
    x_s = np.where(outside, x, 2.0 * a)
    y_s = np.where(outside, y, 0.0)
    rho = np.sqrt(rho2_s)
    t = np.sqrt(rho2_s - a * a)
    phi = np.arctan2(y_s, x_s)
    beta = np.arctan2(t, a)

    # Discrete recurrence: loop over samples, vectorised over trajectories and cables.
    lam_s = np.broadcast_to(np.asarray(lam0, dtype=np.int32), (Bn, m)).copy()
    w_s = np.broadcast_to(np.asarray(w0, dtype=np.float64), (Bn, m)).copy()
    n_s = np.floor(w_s / TWO_PI).astype(np.int32)
    ok_s = np.ones((Bn, m), dtype=bool)
    lam_all = np.empty((Bn, T, m), dtype=np.int32)
    w_all = np.empty((Bn, T, m))
    n_all = np.empty((Bn, T, m), dtype=np.int32)
    ok_all = np.empty((Bn, T, m), dtype=bool)
    for k in range(T):
        ph, be, out = phi[:, k], beta[:, k], outside[:, k]
        raw = lam_s * ph - be
        w_cont = raw + TWO_PI * np.round((w_s - raw) / TWO_PI)
        wrapped_prev = lam_s != 0
        stays = wrapped_prev & (w_cont >= 0)
        jump_amb = wrapped_prev & (np.abs(w_cont - w_s) > max_step_rad)
        enter_pos = ph > be
        enter_neg = ph < -be
        lam_free = np.where(enter_pos, 1, np.where(enter_neg, -1, 0))
        w_free = np.where(enter_pos, ph - be, np.where(enter_neg, -ph - be, 0.0))
        entry_amb = (~stays) & (lam_free != 0) & (w_free > max_step_rad)
        lam_new = np.where(stays, lam_s, lam_free)
        w_new = np.where(stays, w_cont, w_free)
        lam_s = np.where(out, lam_new, lam_s).astype(np.int32)
        w_s = np.where(out, w_new, w_s)
        n_s = np.where(out, np.floor(w_new / TWO_PI).astype(np.int32), n_s)
        ok_s = ok_s & out & ~(jump_amb | entry_amb)
        lam_all[:, k], w_all[:, k], n_all[:, k], ok_all[:, k] = lam_s, w_s, n_s, ok_s

    # Kinematics at every sample, from the states.
    wrapped = lam_all != 0
    raw = lam_all * phi - beta
    w = np.where(wrapped, raw + TWO_PI * np.round((w_all - raw) / TWO_PI), 0.0)
    length = np.where(wrapped, np.hypot(a * w + t, z), np.sqrt((x - a) ** 2 + y * y + z * z))
    denom = w + t / a
    b = np.where(wrapped & (denom > 0), z / np.where(denom > 0, denom, 1.0), 0.0)
    inv_rho2 = 1.0 / (rho * rho)
    cos_ang = np.where(wrapped, (x_s * a + lam_all * y_s * t) * inv_rho2, 1.0)
    sin_ang = np.where(wrapped, (y_s * a - lam_all * x_s * t) * inv_rho2, 0.0)
    Bi = np.stack([a * cos_ang, a * sin_ang, b * w], axis=-1)
    d = np.stack([x, y, z], axis=-1) - Bi
    dn = np.linalg.norm(d, axis=-1, keepdims=True)
    ui = d / np.where(dn > 0, dn, 1.0)

    def to_world(v, point):
        vl = np.stack(
            [
                c * v[..., 0] - s * v[..., 1],
                s * v[..., 0] + c * v[..., 1],
                v[..., 2] + (h if point else 0.0),
            ],
            axis=-1,
        )
        return np.einsum("btjk,btmk->btmj", R, vl)

    Bw = to_world(Bi, True)
    uw = to_world(ui, False)
    return {
        "length": length,
        "wrap_angle": w,
        "lam": lam_all,
        "n": n_all,
        "leave_point": Bw,
        "direction": uw,
        "pitch": b,
        "jacobian": -np.cross(Bw, uw),
        "valid": ok_all & outside,
    }
