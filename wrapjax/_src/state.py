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

__all__ = ["WrapState", "WrapStateError", "initial_state", "cable_geometries"]


class WrapStateError(ValueError):
    """An initial wrap state that cannot be built; says which cable and which input to change.

    Attributes:
        cable: 0-based index of the cable at fault (messages say `cable {cable + 1}`), or None.
        key: the input to change: "lam", "n", "wrap_angle", "P" or "R0" (the names of the keys
            of a robot file's `[[cable]]` table, where they exist), or None.
    """

    def __init__(self, message: str, *, cable: int | None = None, key: str | None = None):
        super().__init__(message)
        self.cable = cable
        self.key = key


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
        WrapStateError: (a ValueError) on bad shapes or values, when `lam = 0` is impossible
            (the straight cable would cut the link), when a base point is inside the cylinder
            at `R0`, or when a given wrap angle does not fit the geometry; it names the cable
            (from 1) and carries the input to change (`.cable`, `.key`).
    """
    m = robot.m
    try:
        R0a = np.asarray(R0, dtype=np.float64)
        validate_rotations(R0a[None] if R0a.ndim == 2 else R0a, name="R0")
    except (TypeError, ValueError) as exc:
        raise WrapStateError(str(exc).replace("R0[0]", "R0"), key="R0") from exc
    if R0a.ndim != 2:
        raise WrapStateError(f"R0: expected shape (3, 3), got {R0a.shape}", key="R0")
    lam_a = np.asarray(lam)
    if lam_a.shape != (m,):
        raise WrapStateError(f"lam: expected shape ({m},), got {lam_a.shape}", key="lam")
    bad = np.nonzero(~np.isin(lam_a, (-1, 0, 1)))[0]
    if bad.size:
        i = int(bad[0])
        raise WrapStateError(
            f"cable {i + 1}: lam must be -1, 0 or +1, got {lam_a[i].item()!r}", cable=i, key="lam"
        )
    lam_a = lam_a.astype(np.int32)
    if n is not None and wrap_angle is not None:
        raise WrapStateError("initial_state: give n or wrap_angle, not both", key="n")

    with jax.ensure_compile_time_eval():
        g = cable_geometries(robot, jnp.asarray(R0a, dtype=robot.P.dtype))
    phi = np.asarray(g.phi, dtype=np.float64)
    beta = np.asarray(g.beta, dtype=np.float64)
    outside = np.asarray(g.outside)
    for i in range(m):
        if not outside[i]:
            raise WrapStateError(
                f"cable {i + 1}: base point P is inside or on the cylinder at R0 (rho <= a); "
                "no cable path exists",
                cable=i,
                key="P",
            )
        if lam_a[i] == 0 and abs(phi[i]) > beta[i] + 1e-12:
            raise WrapStateError(
                f"cable {i + 1}: lam = 0 is impossible at R0: the straight cable would cut the "
                f"link (phi = {phi[i]:.6g} rad is outside [-beta, beta] = +/-{beta[i]:.6g} rad); "
                f"use lam = {1 if phi[i] > 0 else -1}",
                cable=i,
                key="lam",
            )
    base = np.mod(lam_a * phi - beta, TWO_PI)
    if wrap_angle is not None:
        w = np.asarray(wrap_angle, dtype=np.float64)
        if w.shape != (m,):
            raise WrapStateError(
                f"wrap_angle: expected shape ({m},), got {w.shape}", key="wrap_angle"
            )
        bad = np.nonzero(~np.isfinite(w) | (w < 0))[0]
        if bad.size:
            i = int(bad[0])
            raise WrapStateError(
                f"cable {i + 1}: wrap_angle must be finite and >= 0, got {w[i].item()!r}",
                cable=i,
                key="wrap_angle",
            )
        for i in range(m):
            if lam_a[i] == 0:
                if w[i] != 0:
                    raise WrapStateError(
                        f"cable {i + 1}: wrap_angle must be 0 for a free cable (lam = 0), "
                        f"got {w[i]:.6g}",
                        cable=i,
                        key="wrap_angle",
                    )
                continue
            k = np.round((w[i] - base[i]) / TWO_PI)
            if abs(w[i] - base[i] - TWO_PI * k) > atol_rad or k < 0:
                raise WrapStateError(
                    f"cable {i + 1}: wrap_angle = {w[i]:.6g} rad does not fit the geometry at R0 "
                    f"for lam = {lam_a[i]}: the possible values are {base[i]:.6g} + 2 pi n, "
                    "n >= 0",
                    cable=i,
                    key="wrap_angle",
                )
            w[i] = base[i] + TWO_PI * k
    else:
        n_a = np.zeros(m, dtype=np.int64) if n is None else np.asarray(n)
        if n_a.shape != (m,):
            raise WrapStateError(f"n: expected shape ({m},), got {n_a.shape}", key="n")
        bad = np.nonzero((n_a != np.round(n_a)) | (n_a < 0))[0]
        if bad.size:
            i = int(bad[0])
            raise WrapStateError(
                f"cable {i + 1}: n must be an integer >= 0, got {n_a[i].item()!r}", cable=i, key="n"
            )
        bad = np.nonzero((lam_a == 0) & (n_a != 0))[0]
        if bad.size:
            i = int(bad[0])
            raise WrapStateError(
                f"cable {i + 1}: n must be 0 for a free cable (lam = 0), got {n_a[i].item()!r}",
                cable=i,
                key="n",
            )
        w = np.where(lam_a == 0, 0.0, base + TWO_PI * n_a)
    n_out = np.floor(w / TWO_PI).astype(np.int32)
    dt = robot.P.dtype
    return WrapState(
        lam=jnp.asarray(lam_a, dtype=jnp.int32),
        n=jnp.asarray(n_out, dtype=jnp.int32),
        w=jnp.asarray(w, dtype=dt),
        ok=jnp.ones(m, dtype=bool),
    )
