"""The paper's validation example (model.md section 6): robot, initial state, trajectories."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from wrapjax._src.robot import Robot
from wrapjax._src.rotations import rot_y, rot_z
from wrapjax._src.state import WrapState, initial_state

__all__ = ["paper_robot", "paper_initial_state", "paper_trajectory", "PAPER_LAM0"]

#: Table 4 directions at theta_z = 0 (cables 1..4).
PAPER_LAM0 = (-1, 0, 1, 0)
#: Table 4 wrap angles at theta_z = 0, rad (4.7380 = 2 pi - acos(1/39) for cables 1 and 3).
PAPER_W0 = (4.7380, 0.0, 4.7380, 0.0)


def paper_robot(dtype=None) -> Robot:
    """The 4-cable, 1-cylinder validation robot (units cm, rad).

    Cylinder radius a = 1 cm, base points at 39 cm on the world x and y axes, attachment
    angles (0, pi/3, pi, 4 pi/3) and heights (14.2, 16.2, 20.2, 24.2) cm; infinite link
    ("long enough such that the cables would never leave the surface").
    """
    P = np.array([[39.0, 0.0, 0.0], [0.0, 39.0, 0.0], [-39.0, 0.0, 0.0], [0.0, -39.0, 0.0]])
    rA = np.array([0.0, math.pi / 3, math.pi, 4 * math.pi / 3])
    h = np.array([14.2, 16.2, 20.2, 24.2])
    return Robot(a=1.0, P=P, rA=rA, h=h, dtype=dtype, name="paper", units="cm")


def paper_initial_state(robot: Robot | None = None, R0=None) -> WrapState:
    """The Table 4 initial state.

    With `R0` None (theta_z = 0, the pose of Table 4) the directions and wrap angles of
    Table 4 are the input and `n` is derived from the wrap angle (the table's n = 1 for
    cable 3 contradicts its own wrap angle of 4.7380 rad under eq. 27). At another `R0`
    (e.g. trajectory 2's tilted start) the Table 4 directions are used with `n = 0`.
    """
    robot = paper_robot() if robot is None else robot
    lam = np.array(PAPER_LAM0)
    if R0 is None:
        return initial_state(robot, np.eye(3), lam, wrap_angle=np.array(PAPER_W0))
    return initial_state(robot, R0, lam, n=np.zeros(4, dtype=int))


def paper_trajectory(name: str = "z", step_deg: float = 0.5, dtype=None):
    """The paper's trajectories as (theta_z_deg (T,), R (T, 3, 3)).

    Args:
        name: "z" (trajectory 1: R = Rz(theta_z), 0..540 deg) or "tilted" (trajectory 2:
            R = Rz(theta_z) Ry(30 deg), 0..270 deg).
        step_deg: sample spacing, deg.
        dtype: float dtype of R.
    """
    if step_deg <= 0:
        raise ValueError(f"step_deg: must be > 0, got {step_deg}")
    if name == "z":
        end, tilt = 540.0, 0.0
    elif name == "tilted":
        end, tilt = 270.0, 30.0
    else:
        raise ValueError(f"trajectory: unknown name {name!r}; expected 'z' or 'tilted'")
    count = int(round(end / step_deg))
    theta = np.linspace(0.0, end, count + 1)
    R = np.asarray(
        rot_z(jnp.deg2rad(jnp.asarray(theta, dtype=jnp.float64 if dtype is None else dtype)))
    )
    R = R @ np.asarray(rot_y(jnp.deg2rad(jnp.asarray(tilt, dtype=R.dtype))))
    return theta, jnp.asarray(R, dtype=dtype)
