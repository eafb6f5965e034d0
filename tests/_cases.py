"""Named test configurations shared by the core tests.

Each case is a single-cable robot and a pose chosen by hand so that the cable is in a known
state; the expected state is derived in the comments from model.md section 3, not from the
library's output.
"""

from __future__ import annotations

import math

import numpy as np

import wrapjax as wj


def rodrigues(axis, angle):
    """Rotation matrix (NumPy) about unit `axis` by `angle` rad."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def one_cable(phi0, rho=10.0, z=5.0, a=1.0, h=3.0, rA=0.3):
    """A 1-cable robot whose base point is at angle `phi0` seen from A at the identity pose.

    In {O_i} the base point is (rho cos phi0, rho sin phi0, z); in the world it is
    Rz(rA) p_i + (0, 0, h).
    """
    p_i = np.array([rho * math.cos(phi0), rho * math.sin(phi0), z])
    c, s = math.cos(rA), math.sin(rA)
    P = np.array([c * p_i[0] - s * p_i[1], s * p_i[0] + c * p_i[1], p_i[2] + h])
    return wj.Robot(a=a, P=P[None], rA=[rA], h=[h])


BETA10 = math.acos(1 / 10)  # tangent half-angle for rho = 10, a = 1 (1.4706 rad)

# name -> (robot, lam, n, expected wrap angle at the identity pose)
CASES = {
    # |phi| < beta: the straight cable clears the link.
    "free": (one_cable(0.4), 0, 0, 0.0),
    # lam = +1: w = (phi - beta) mod 2 pi.
    "wrapped+": (one_cable(2.5), 1, 0, 2.5 - BETA10),
    # lam = -1: w = (-(phi + beta)) mod 2 pi.
    "wrapped-": (one_cable(-2.5), -1, 0, 2.5 - BETA10),
    # two extra revolutions on top of the lam = -1 branch at phi = 0.
    "multi-revolution": (one_cable(0.0), -1, 2, (-BETA10) % (2 * math.pi) + 4 * math.pi),
    # base point close to the surface: beta small, steep dependence on rho.
    "near-tangency": (one_cable(1.0, rho=1.02), 1, 0, 1.0 - math.acos(1 / 1.02)),
    # just past the free/wrap boundary on the + side.
    "just-wrapped": (one_cable(BETA10 + 1e-3), 1, 0, 1e-3),
}
