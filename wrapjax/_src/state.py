"""The wrap state of a robot's cables and its construction at an initial pose."""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from wrapjax._src.kernels.link_geometry import CableGeometry, cable_geometry, cable_points
from wrapjax._src.numerics import TWO_PI
from wrapjax._src.robot import Robot
from wrapjax._src.rotations import validate_rotations

__all__ = ["WrapState", "initial_state", "cable_geometries"]


class WrapState(NamedTuple):
    """History of every cable's wrap, carried from sample to sample (all shapes (m,)).

    Attributes:
        lam: int32 wrap direction: +1 about +z_i (counter-clockwise from A_i), -1 about
            -z_i, 0 free (straight cable).
        n: int32 completed revolutions, floor(w / 2 pi) >= 0.
        w: wrap angle >= 0, rad (the paper's r_AiBi).
        ok: False once the cable's history is lost: a step was too coarse to choose the branch
            unambiguously, the base point entered the cylinder, or the cable slid off an end
            of a finite link. Kept False from then on.
    """

    lam: jax.Array
    n: jax.Array
    w: jax.Array
    ok: jax.Array


def cable_geometries(robot: Robot, R: jax.Array) -> CableGeometry:
    """Geometry of every cable for rotations R (..., 3, 3): a `CableGeometry` of (..., m)."""
    return cable_geometry(cable_points(robot.P, robot.rA, robot.h, R), robot.a)


def initial_state(
    robot: Robot,
    R0: Any,
    lam: Any,
    n: Any = None,
    *,
    wrap_angle: Any = None,
    atol_rad: float = 1e-3,
) -> WrapState:
    """The wrap state at rotation `R0` from each cable's direction and revolution count.

    Give either `n` (the wrap angle is then `((lam phi - beta) mod 2 pi) + 2 pi n`) or
    `wrap_angle` (e.g. the paper's Table 4 values; `n` is then derived, and the angle must
    agree with the geometry to `atol_rad` modulo 2 pi). With neither, `n = 0`.

    Args:
        robot: the robot.
        R0: (3, 3) link-to-world rotation at the first sample.
        lam: (m,) directions in {-1, 0, +1}.
        n: optional (m,) revolution counts >= 0 (ignored where lam = 0, must then be 0).
        wrap_angle: optional (m,) wrap angles, rad.
        atol_rad: tolerance of the check of `wrap_angle` against the geometry.

    Returns:
        The `WrapState` (float dtype of the robot).

    Raises:
        ValueError: on bad shapes or values, when `lam = 0` is impossible (the straight cable
            would cut the link), when a base point is inside the cylinder at `R0`, or when a
            given wrap angle does not fit the geometry.
    """
    m = robot.m
    R0a = np.asarray(R0, dtype=np.float64)
    validate_rotations(R0a[None] if R0a.ndim == 2 else R0a, name="R0")
    if R0a.ndim != 2:
        raise ValueError(f"R0: expected shape (3, 3), got {R0a.shape}")
    lam_a = np.asarray(lam)
    if lam_a.shape != (m,):
        raise ValueError(f"lam: expected shape ({m},), got {lam_a.shape}")
    if not np.all(np.isin(lam_a, (-1, 0, 1))):
        raise ValueError(f"lam: values must be -1, 0 or +1, got {lam_a.tolist()}")
    lam_a = lam_a.astype(np.int32)
    if n is not None and wrap_angle is not None:
        raise ValueError("initial_state: give n or wrap_angle, not both")

    with jax.ensure_compile_time_eval():
        g = cable_geometries(robot, jnp.asarray(R0a, dtype=robot.P.dtype))
    phi = np.asarray(g.phi, dtype=np.float64)
    beta = np.asarray(g.beta, dtype=np.float64)
    outside = np.asarray(g.outside)
    for i in range(m):
        if not outside[i]:
            raise ValueError(
                f"P[{i}]: base point is inside or on the cylinder at R0 (rho <= a); "
                "no cable path exists"
            )
        if lam_a[i] == 0 and abs(phi[i]) > beta[i] + 1e-12:
            raise ValueError(
                f"lam[{i}] = 0 is impossible at R0: the straight cable would cut the link "
                f"(phi = {phi[i]:.6g} rad is outside [-beta, beta] = +/-{beta[i]:.6g} rad); "
                f"use lam = {1 if phi[i] > 0 else -1}"
            )
    base = np.mod(lam_a * phi - beta, TWO_PI)
    if wrap_angle is not None:
        w = np.asarray(wrap_angle, dtype=np.float64)
        if w.shape != (m,) or not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ValueError(f"wrap_angle: expected ({m},) finite values >= 0, got {w!r}")
        for i in range(m):
            if lam_a[i] == 0:
                if w[i] != 0:
                    raise ValueError(f"wrap_angle[{i}]: must be 0 for a free cable (lam = 0)")
                continue
            k = np.round((w[i] - base[i]) / TWO_PI)
            if abs(w[i] - base[i] - TWO_PI * k) > atol_rad or k < 0:
                raise ValueError(
                    f"wrap_angle[{i}] = {w[i]:.6g} rad does not fit the geometry at R0 for "
                    f"lam = {lam_a[i]}: the possible values are {base[i]:.6g} + 2 pi n, n >= 0"
                )
            w[i] = base[i] + TWO_PI * k
    else:
        n_a = np.zeros(m, dtype=np.int64) if n is None else np.asarray(n)
        if n_a.shape != (m,) or not np.all(n_a == np.round(n_a)) or np.any(n_a < 0):
            raise ValueError(f"n: expected ({m},) integers >= 0, got {np.asarray(n).tolist()}")
        bad = np.nonzero((lam_a == 0) & (n_a != 0))[0]
        if bad.size:
            raise ValueError(f"n[{int(bad[0])}]: must be 0 for a free cable (lam = 0)")
        w = np.where(lam_a == 0, 0.0, base + TWO_PI * n_a)
    n_out = np.floor(w / TWO_PI).astype(np.int32)
    dt = robot.P.dtype
    return WrapState(
        lam=jnp.asarray(lam_a, dtype=jnp.int32),
        n=jnp.asarray(n_out, dtype=jnp.int32),
        w=jnp.asarray(w, dtype=dt),
        ok=jnp.ones(m, dtype=bool),
    )
