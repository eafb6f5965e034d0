"""The branch certificate (issue 8, item 1): a coarse rollout is either right or flagged.

A rollout chooses each cable's next state by continuity from the previous sample. With coarse
samples the continuous angle of the base point seen from the link axis can move by more than
pi - beta in one step; taken modulo 2 pi it then lands on the far side, and a naive rule enters
a wrap in the wrong direction. The reference here is the same trajectory sub-sampled finely
(`substeps`), which follows the shortest rotation between samples, the path the certificate
assumes: wherever the coarse rollout says `valid`, its state and length must equal the fine
one's.
"""

from __future__ import annotations

import math

import jax
import numpy as np
import pytest

import wrapjax as wj
from tests._cases import rodrigues


def _user_rig(phi0_rad=1.0):
    """The issue's rig: metres, a = 0.02, base points 0.15 m from the axis, L = 0.30.

    Each attachment angle is the base point's azimuth minus `phi0_rad`, so at R = I every base
    point is seen from its attachment at phi = +phi0_rad (free while phi0 < beta)."""
    ang = np.deg2rad([0.0, 90.0, 180.0, 270.0])
    P = np.stack([0.15 * np.cos(ang), 0.15 * np.sin(ang), np.zeros(4)], axis=1)
    return wj.Robot(a=0.02, P=P, rA=ang - phi0_rad, h=[0.22, 0.23, 0.24, 0.25], L=0.30)


@pytest.mark.parametrize(
    "yaw_deg, lam_true, phi_true_deg",
    [
        # A yaw of psi turns every base point, seen from the link, by -psi, so phi = 57.3 - psi
        # (continuous). beta = acos(0.02 / 0.15) = 82.34 deg.
        (100.0, 0, 57.2958 - 100.0),  # -42.7: still free
        (150.0, -1, 57.2958 - 150.0),  # -92.7: wraps lam = -1, w = 10.4 deg
        (-110.0, 1, 57.2958 + 110.0),  # 167.3: wraps lam = +1, w = 85.0 deg
        # 207.3 deg: modulo 2 pi it is -152.7 deg, where a naive rule enters lam = -1 with
        # w = 70.4 deg (below max_step_rad): the true state is lam = +1, w = 125.0 deg.
        (-150.0, 1, 57.2958 + 150.0),
        (-170.0, 1, 57.2958 + 170.0),  # 227.3 deg; naive: lam = -1, w = 50.4 deg
    ],
)
def test_one_coarse_yaw_step_is_right_or_flagged(yaw_deg, lam_true, phi_true_deg):
    """Hand-derived states after one large yaw step from the all-free home pose."""
    robot = _user_rig()
    beta_deg = math.degrees(math.acos(0.02 / 0.15))
    s0 = wj.initial_state(robot, np.eye(3), lam=[0] * 4, n=[0] * 4)
    R = np.stack([np.eye(3), np.asarray(wj.rot_z(math.radians(yaw_deg)))])
    _, out = wj.rollout(robot, R, s0)
    w_true = math.radians(max(abs(phi_true_deg) - beta_deg, 0.0))
    for i in range(4):
        if bool(out.valid[1, i]):
            assert int(out.lam[1, i]) == lam_true, (yaw_deg, i)
            assert float(out.wrap_angle[1, i]) == pytest.approx(w_true, abs=1e-4)
    # With sub-steps (the same shortest rotation, finely) the answer is the true one and valid.
    _, fine = wj.rollout(robot, R, s0, substeps=64, max_step_rad=math.inf)
    assert bool(np.all(fine.valid[1]))
    np.testing.assert_array_equal(fine.lam[1], lam_true)
    np.testing.assert_allclose(fine.wrap_angle[1], w_true, atol=1e-4)


def _home_state(robot, R0):
    """The shortest state at R0: free where the straight cable clears the link, else wrapped
    the short way round (lam = sign(phi), w = |phi| - beta), from the geometry in NumPy."""
    P = np.asarray(robot.P)
    p = P @ np.asarray(R0)  # rows: R0^T P_i
    rA, a = np.asarray(robot.rA), float(robot.a)  # h only shifts z
    x = np.cos(rA) * p[:, 0] + np.sin(rA) * p[:, 1]
    y = -np.sin(rA) * p[:, 0] + np.cos(rA) * p[:, 1]
    rho = np.hypot(x, y)
    if np.any(rho <= 1.05 * a):
        return None
    phi, beta = np.arctan2(y, x), np.arccos(a / rho)
    lam = np.where(np.abs(phi) <= beta, 0, np.sign(phi)).astype(int)
    return wj.initial_state(robot, R0, lam=lam, n=np.zeros(len(lam), int))


def _random_case(rng):
    m = 4
    a = 1.0
    dirs = rng.normal(size=(m, 3))
    dirs[:, 2] *= 0.5
    dist = rng.uniform(3.0, 40.0, size=(m, 1))
    P = dirs / np.linalg.norm(dirs, axis=1, keepdims=True) * dist
    robot = wj.Robot(a=a, P=P, rA=rng.uniform(0, 2 * math.pi, m), h=rng.uniform(0, 5, m))
    T = 6
    R = [rodrigues(rng.normal(size=3), rng.uniform(0, 0.5))]
    near_axis = rng.uniform() < 0.7
    for _ in range(T - 1):
        angle = math.radians(rng.uniform(20, 170))
        if near_axis:  # mostly a turn about the link's own axis, slightly tilted
            axis = np.array([*rng.normal(scale=0.02, size=2), 1.0])
            R.append(R[-1] @ rodrigues(axis, angle * rng.choice([-1, 1])))
        else:
            R.append(rodrigues(rng.normal(size=3), angle) @ R[-1])
    R = np.stack(R)
    return robot, R


def test_coarse_rollout_valid_means_equal_to_fine():
    """Random robots (base points 3-40 radii from the axis), random axes, steps of 20-170 deg:
    where the coarse rollout is valid it equals the finely sub-sampled one."""
    rng = np.random.default_rng(2026)
    fine_roll = jax.jit(lambda r, R, s: wj.rollout(r, R, s, substeps=200))
    coarse_roll = jax.jit(wj.rollout)
    compared = 0
    flagged = 0
    for _ in range(60):
        robot, R = _random_case(rng)
        s0 = _home_state(robot, R[0])
        if s0 is None:
            continue
        _, coarse = coarse_roll(robot, R, s0)
        _, fine = fine_roll(robot, R, s0)
        both = np.asarray(coarse.valid) & np.asarray(fine.valid)
        # The fine rollout (steps under 1 deg) is itself certified wherever the geometry allows.
        only_coarse = np.asarray(coarse.valid) & ~np.asarray(fine.valid)
        assert not only_coarse.any()
        np.testing.assert_array_equal(np.asarray(coarse.lam)[both], np.asarray(fine.lam)[both])
        np.testing.assert_array_equal(np.asarray(coarse.n)[both], np.asarray(fine.n)[both])
        np.testing.assert_allclose(
            np.asarray(coarse.length)[both], np.asarray(fine.length)[both], rtol=1e-12
        )
        compared += int(both[1:].sum())
        flagged += int((np.asarray(fine.valid) & ~np.asarray(coarse.valid)).sum())
    # The test has teeth: many coarse steps are compared, and some are (rightly) flagged.
    assert compared > 200
    assert flagged > 20


def test_release_and_entry_the_other_way_in_one_step():
    """Audit of the wrapped -> free -> wrapped(-) transition within one certified step.

    One cable, rho = 2a (beta = 60 deg), seen from the attachment at phi = +70 deg at R = I:
    wrapped lam = +1, w = 10 deg. A turn of the link by +170 deg about its axis moves phi to
    70 - 170 = -100 deg continuously: the wrap unwinds (released at phi = +60) and the cable
    wraps the other way past -60: lam = -1, w = 40 deg. The bound is the turn itself (170 deg
    < 180), so the step is certified; max_step_rad (the heuristic layer, which would flag this
    170 deg change) is lifted to isolate the certificate."""
    from tests._cases import one_cable

    robot = one_cable(math.radians(70.0), rho=2.0, z=3.0, a=1.0)
    s0 = wj.initial_state(robot, np.eye(3), lam=[1], n=[0])
    assert float(s0.w[0]) == pytest.approx(math.radians(10.0), abs=1e-12)
    R = np.stack([np.eye(3), np.asarray(wj.rot_z(math.radians(170.0)))])
    _, out = wj.rollout(robot, R, s0, max_step_rad=math.inf)
    assert bool(out.valid[1, 0])
    assert int(out.lam[1, 0]) == -1
    assert float(out.wrap_angle[1, 0]) == pytest.approx(math.radians(40.0), abs=1e-12)
    # Rz(181 deg) is reached by the shortest rotation, -179 deg: phi = 70 + 179 = 249 deg,
    # still lam = +1 with w = 189 deg (the rollout's path between samples is the geodesic).
    R2 = np.stack([np.eye(3), np.asarray(wj.rot_z(math.radians(181.0)))])
    _, out2 = wj.rollout(robot, R2, s0, max_step_rad=math.inf)
    assert bool(out2.valid[1, 0])
    assert int(out2.lam[1, 0]) == 1
    assert float(out2.wrap_angle[1, 0]) == pytest.approx(math.radians(189.0), abs=1e-12)
