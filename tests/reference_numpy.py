"""Independent plain-NumPy reference of the cable-wrapping model (paper route).

This module re-implements the kinematics of cables wrapping around a cylindrical link the
way the source paper does it, deliberately *not* the way the JAX library does it, so that
the two can be compared sample by sample:

* the angles of eqs. 19-20, ``theta_i = asin(a / rho)`` in ``[0, pi/2]`` and
  ``gamma_i = atan(x / y)`` in ``[-pi/2, pi/2]``;
* the quadrant formulas of Tables 1-2 (eqs. 21-26), folded into eq. 28,
  ``phi_i = pi/2 (1 - lam sgn y) + (theta_i - lam gamma_i)``, and eq. 27,
  ``r_AB = phi_i + 2 n_i pi``;
* the revolution counting of section 4.2: ``n`` changes by ``+lam`` when the leave point
  ``B_i`` moves from quadrant IV to quadrant I of the ``x_i y_i`` plane between two
  samples (it crosses the ``+x_i`` axis counter-clockwise) and by ``-lam`` for the reverse
  crossing;
* the wrapping / free transitions of section 5 (cases 1-4);
* the pitch of eq. 29 written with ``cot(theta_i) = sqrt(rho^2 - a^2) / a``, and the length
  computed as helix length plus straight length (not the unrolled closed form).

Everything is plain Python loops over samples and cables, in float64. Units are whatever
the caller uses (the paper: cm, rad).

Notes on the paper's text (checked against the geometry, see ``docs/model.md`` section 3):

* Eq. 28 returns an angle in ``(-pi/2, 2 pi)`` whose jump of ``2 pi`` sits where ``P_i``
  (not ``B_i``) crosses the ``+x_i`` axis. For the counting rule of section 4.2 ("``n``
  changes when ``B_i`` crosses ``+x_i``") to be consistent with eq. 27, ``phi_i`` is reduced
  to ``[0, 2 pi)`` before eq. 27 is applied; the paper's negative range ``(-pi/2, 0)`` (its
  case 1, meaningful at ``n = 0``) then shows up as ``n = -1``, i.e. ``r_AB < 0``: the
  cable has unwrapped.
* Quadrants are those of the *physical* position of ``B_i`` in ``{O_i}``, at angle
  ``lam * r_AB``. With that reading, "``n = n_p + lam`` on IV -> I" holds for both
  directions.
* The paper keeps the previous direction ``lam_p`` for a free cable and reverses it in
  case 4. The outcome does not depend on ``lam_p`` (both directions are tried), so the
  reference does not store it.
"""

from __future__ import annotations

import math

import numpy as np

TWO_PI = 2.0 * math.pi
HALF_PI = 0.5 * math.pi


def rot_z(theta: float) -> np.ndarray:
    """Rotation matrix about the z-axis.

    Args:
        theta: Angle in radians.

    Returns:
        The (3, 3) rotation matrix.
    """
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(theta: float) -> np.ndarray:
    """Rotation matrix about the y-axis.

    Args:
        theta: Angle in radians.

    Returns:
        The (3, 3) rotation matrix.
    """
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_x(theta: float) -> np.ndarray:
    """Rotation matrix about the x-axis.

    Args:
        theta: Angle in radians.

    Returns:
        The (3, 3) rotation matrix.
    """
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def point_in_cable_frame(P_i, R, rA_i: float, h_i: float) -> tuple[float, float, float]:
    """Coordinates ``(x, y, z)`` of the base point ``P_i`` in the cable frame ``{O_i}``.

    Args:
        P_i: Base point in the world frame, shape (3,).
        R: Link pose (link to world), shape (3, 3).
        rA_i: Angular position of the attachment point on the link.
        h_i: Height of the attachment point along the link axis.

    Returns:
        The tuple ``(x, y, z)``.
    """
    q = np.asarray(R).T @ np.asarray(P_i, dtype=float)
    q = q - np.array([0.0, 0.0, h_i])
    p = rot_z(rA_i).T @ q
    return float(p[0]), float(p[1]), float(p[2])


def paper_theta_gamma(x: float, y: float, a: float) -> tuple[float, float]:
    """The paper's angles of eqs. 19-20.

    ``theta_i = asin(a / rho)`` is the angle ``O_i P_i B_i`` in ``[0, pi/2]``;
    ``gamma_i = atan(x / y)`` is in ``[-pi/2, pi/2]``. At ``y = 0`` the value is the limit
    from ``y > 0`` (the side that eqs. 25-26 attach ``y = 0`` to).

    Args:
        x: ``x`` of ``P_i`` in ``{O_i}``.
        y: ``y`` of ``P_i`` in ``{O_i}``.
        a: Cylinder radius.

    Returns:
        The pair ``(theta_i, gamma_i)``.
    """
    rho = math.hypot(x, y)
    theta = math.asin(a / rho)
    gamma = math.atan(x / y) if y != 0.0 else math.copysign(HALF_PI, x)
    return theta, gamma


def paper_phi(x: float, y: float, a: float, lam: int) -> float:
    """Eq. 28: the angle part ``phi_i`` of the wrap angle, in ``(-pi/2, 2 pi)``.

    ``phi_i = pi/2 (1 - lam sgn(y)) + (theta_i - lam gamma_i)`` which, case by case, is
    Table 1 (``lam = +1``: eqs. 21-22) and Table 2 (``lam = -1``: eqs. 23-24). ``y = 0``
    counts as ``y >= 0`` (eq. 25).

    Args:
        x: ``x`` of ``P_i`` in ``{O_i}``.
        y: ``y`` of ``P_i`` in ``{O_i}``.
        a: Cylinder radius.
        lam: Wrap direction, +1 or -1.

    Returns:
        ``phi_i`` (radians).
    """
    theta, gamma = paper_theta_gamma(x, y, a)
    if lam == 1:
        # Table 1: quadrants I, II (y >= 0): eq. 21; quadrants III, IV (y < 0): eq. 22.
        return (theta - gamma) if y >= 0.0 else math.pi + (theta - gamma)
    if lam == -1:
        # Table 2: quadrants I, II (y >= 0): eq. 23; quadrants III, IV (y < 0): eq. 24.
        return math.pi + (theta + gamma) if y >= 0.0 else (theta + gamma)
    raise ValueError(f"lam must be +1 or -1, got {lam}")


def quadrant(angle: float) -> int:
    """Quadrant (1..4) of the ``x_i y_i`` plane that a direction at ``angle`` lies in.

    Args:
        angle: Angle from the ``+x_i`` axis, counter-clockwise, radians (any value).

    Returns:
        1, 2, 3 or 4.
    """
    r = angle % TWO_PI
    return min(int(r // HALF_PI), 3) + 1


def step_cable(
    a: float, x: float, y: float, lam_p: int, n_p: int, w_p: float
) -> tuple[int, int, float]:
    """Advance one cable's wrap state to a new pose (paper sections 4.2 and 5).

    Args:
        a: Cylinder radius.
        x: ``x`` of ``P_i`` in ``{O_i}`` at the new pose.
        y: ``y`` of ``P_i`` in ``{O_i}`` at the new pose.
        lam_p: Previous wrap direction (-1, 0, +1).
        n_p: Previous number of revolutions.
        w_p: Previous wrap angle ``r_p`` (0 when free).

    Returns:
        The new ``(lam, n, w)``.
    """
    if lam_p != 0:
        # Wrapping in the previous sample: keep the direction, count revolutions (4.2).
        phi = paper_phi(x, y, a, lam_p)
        phi_hat = phi % TWO_PI  # eq. 28 reduced to [0, 2 pi): jumps only where B crosses +x
        q_prev = quadrant(lam_p * w_p)  # physical quadrant of B at the previous sample
        q_now = quadrant(lam_p * phi_hat)
        n = n_p
        if q_prev == 4 and q_now == 1:
            n = n_p + lam_p
        elif q_prev == 1 and q_now == 4:
            n = n_p - lam_p
        w = phi_hat + TWO_PI * n  # eq. 27
        if w < 0.0:
            # Case 1: r_AB in (-pi/2, 0) at n = 0: B has passed A, the cable is straight.
            return 0, 0, 0.0
        return lam_p, n, w
    # Free in the previous sample (r_p = 0): transitions start from n = 0.
    phi_pos = paper_phi(x, y, a, +1)
    phi_neg = paper_phi(x, y, a, -1)
    if 0.0 < phi_pos <= HALF_PI:
        return 1, 0, phi_pos  # case 2, positive wrap starting in quadrant I
    if 0.0 < phi_neg <= HALF_PI:
        return -1, 0, phi_neg  # case 4 (reversed direction), then case 2
    if phi_pos <= 0.0 or phi_neg <= 0.0:
        return 0, 0, 0.0  # case 1 (possibly after the reversal of case 4): stays free
    # Both directions give r_AB in (pi/2, 2 pi): the free cable jumped past the tangent by
    # more than the sampling allows. Outside the paper's assumptions; take the smaller wrap.
    if phi_pos <= phi_neg:
        return 1, 0, phi_pos
    return -1, 0, phi_neg


def cable_geometry(
    a: float, x: float, y: float, z: float, lam: int, w: float
) -> tuple[float, np.ndarray]:
    """Length and leave point of one cable in ``{O_i}`` for a given wrap state.

    Args:
        a: Cylinder radius.
        x: ``x`` of ``P_i`` in ``{O_i}``.
        y: ``y`` of ``P_i`` in ``{O_i}``.
        z: ``z`` of ``P_i`` in ``{O_i}``.
        lam: Wrap direction (-1, 0, +1).
        w: Wrap angle ``r_AB`` (ignored when free).

    Returns:
        ``(length, B_i)`` with ``B_i`` of shape (3,) in ``{O_i}``.
    """
    p = np.array([x, y, z])
    if lam == 0:
        B = np.array([a, 0.0, 0.0])  # B = A
        return float(np.linalg.norm(p - B)), B
    rho = math.hypot(x, y)
    cot_theta = math.sqrt(rho * rho - a * a) / a  # = cot(asin(a / rho))
    b = z / (w + cot_theta)  # eq. 29
    B = np.array([a * math.cos(lam * w), a * math.sin(lam * w), b * w])  # eq. 18 at r = w
    helix = w * math.sqrt(a * a + b * b)  # length of the helix A -> B (eq. 3 with eq. 18)
    straight = float(np.linalg.norm(p - B))
    return helix + straight, B


def reference_rollout(a, P, rA, h, R, lam0, w0) -> dict[str, np.ndarray]:
    """Roll the wrap state of every cable along a sampled link trajectory.

    Sample 0 is obtained by one state update from ``(lam0, n0 = floor(w0 / 2 pi), w0)`` at
    ``R[0]``; a geometrically consistent initial state is reproduced unchanged. Every later
    sample is updated from the state of the sample before.

    Args:
        a: Cylinder radius.
        P: Base points in the world frame, shape (m, 3).
        rA: Angular positions of the attachment points, shape (m,).
        h: Heights of the attachment points, shape (m,).
        R: Link poses (link to world), shape (T, 3, 3).
        lam0: Initial wrap directions, shape (m,), values in {-1, 0, +1}.
        w0: Initial wrap angles, shape (m,) (0 for free cables).

    Returns:
        Dict of arrays: ``length`` (T, m), ``wrap_angle`` (T, m), ``lam`` (T, m) int,
        ``n`` (T, m) int, ``leave_point`` (T, m, 3) in the world frame, ``jacobian``
        (T, m, 3) (row ``d length / d omega`` with ``omega`` the world-frame angular
        velocity of the link), ``direction`` (T, m, 3) (unit vector from ``B_i`` to
        ``P_i``, world frame), ``pitch`` (T, m) (eq. 29's ``b_i``, 0 when free) and
        ``valid`` (T, m) bool (False where ``rho <= a``; the other outputs are NaN there
        and the state is carried unchanged).
    """
    a = float(a)
    P = np.asarray(P, dtype=float)
    rA = np.asarray(rA, dtype=float)
    h = np.asarray(h, dtype=float)
    R = np.asarray(R, dtype=float)
    m = P.shape[0]
    T = R.shape[0]
    out = {
        "length": np.full((T, m), np.nan),
        "wrap_angle": np.full((T, m), np.nan),
        "lam": np.zeros((T, m), dtype=int),
        "n": np.zeros((T, m), dtype=int),
        "leave_point": np.full((T, m, 3), np.nan),
        "jacobian": np.full((T, m, 3), np.nan),
        "direction": np.full((T, m, 3), np.nan),
        "pitch": np.full((T, m), np.nan),
        "valid": np.zeros((T, m), dtype=bool),
    }
    for i in range(m):
        lam = int(lam0[i])
        w = float(w0[i]) if lam != 0 else 0.0
        n = int(math.floor(w / TWO_PI)) if lam != 0 else 0
        for k in range(T):
            x, y, z = point_in_cable_frame(P[i], R[k], rA[i], h[i])
            ok = math.hypot(x, y) > a
            if ok:
                lam, n, w = step_cable(a, x, y, lam, n, w)
            out["lam"][k, i] = lam
            out["n"][k, i] = n
            out["valid"][k, i] = ok
            if not ok:
                continue
            out["wrap_angle"][k, i] = w
            length, B_i = cable_geometry(a, x, y, z, lam, w)
            B_world = R[k] @ (rot_z(rA[i]) @ B_i + np.array([0.0, 0.0, h[i]]))
            d = P[i] - B_world
            u = d / np.linalg.norm(d)
            out["length"][k, i] = length
            out["leave_point"][k, i] = B_world
            out["jacobian"][k, i] = -np.cross(B_world, u)
            out["direction"][k, i] = u
            out["pitch"][k, i] = B_i[2] / w if lam != 0 else 0.0
    return out


def initial_wrap_angles(a, P, rA, h, R0, lam, n) -> np.ndarray:
    """Wrap angles ``r_AB = phi_i + 2 n_i pi`` (eqs. 27-28) for a chosen ``lam`` and ``n``.

    Args:
        a: Cylinder radius.
        P: Base points, shape (m, 3).
        rA: Attachment angles, shape (m,).
        h: Attachment heights, shape (m,).
        R0: Link pose, shape (3, 3).
        lam: Wrap directions, shape (m,) (0: free, angle 0).
        n: Revolutions, shape (m,).

    Returns:
        Wrap angles, shape (m,).
    """
    w = np.zeros(len(lam))
    for i, li in enumerate(lam):
        if li == 0:
            continue
        x, y, _ = point_in_cable_frame(P[i], R0, rA[i], h[i])
        w[i] = paper_phi(x, y, a, int(li)) % TWO_PI + TWO_PI * int(n[i])
    return w


def paper_setup() -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The paper's validation robot (section 6, Tables 3-4; ``docs/model.md`` section 6).

    Cylinder of radius 1 cm, four cables, cm and rad. At ``theta_z = 0`` cable 1 wraps with
    ``lam = -1`` and cable 3 with ``lam = +1``, both at ``n = 0`` (derived from the wrap
    angle 4.7380 < 2 pi); cables 2 and 4 are free.

    Returns:
        ``(a, P, rA, h, lam0, w0)`` with ``w0`` derived from the geometry at ``R = I``.
    """
    a = 1.0
    P = np.array([[39.0, 0.0, 0.0], [0.0, 39.0, 0.0], [-39.0, 0.0, 0.0], [0.0, -39.0, 0.0]])
    rA = np.array([0.0, math.pi / 3.0, math.pi, 4.0 * math.pi / 3.0])
    h = np.array([14.2, 16.2, 20.2, 24.2])
    lam0 = np.array([-1, 0, 1, 0])
    w0 = initial_wrap_angles(a, P, rA, h, np.eye(3), lam0, np.zeros(4, dtype=int))
    return a, P, rA, h, lam0, w0
