"""The one home of numerical constants and guarded elementary functions.

Kernels import their epsilons and guards from here, so that a threshold is chosen once.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

__all__ = ["TWO_PI", "safe_norm_components"]

TWO_PI = 2.0 * math.pi


def safe_norm_components(*v: jax.Array) -> jax.Array:
    """|v| of the vector whose components are `v`, elementwise, with a finite gradient at
    v = 0 (double-where guard)."""
    sq = v[0] * v[0]
    for c in v[1:]:
        sq = sq + c * c
    nz = sq > 0
    return jnp.where(nz, jnp.sqrt(jnp.where(nz, sq, 1.0)), 0.0)


# Trajectory files (wrapjax/_src/io/trajectory_csv.py): a quaternion row with a smaller norm is
# refused as zero; a rotation-matrix row (printed to a few digits) is accepted when
# max |R^T R - I| and |det R - 1| are within this tolerance, then projected onto SO(3).
QUATERNION_MIN_NORM = 1e-12
TRAJECTORY_MATRIX_TOL = 1e-4

# Pose from lengths (wrapjax/_src/pose.py): Levenberg-Marquardt damping (relative to the mean
# eigenvalue of J^T J), its range, the largest rotation per step (rad), and the step norm below
# which the undamped Gauss-Newton step ends the iteration, as a multiple of sqrt(eps).
POSE_DAMPING_INIT = 1e-4
POSE_DAMPING_MIN = 1e-12
POSE_DAMPING_MAX = 1e8
POSE_MAX_STEP_RAD = 0.5
POSE_STEP_TOL_FACTOR = 0.01

# Sphere wrap continuity (wrapjax/_src/kernels/sphere.py): a step is ambiguous where the plane
# of the path is ill-defined in it: the points and the centre nearly collinear at either end,
# min(sin Delta) <= SPHERE_PLANE_STEP_FACTOR x the step's relative size, and the plane normal
# turned by more than SPHERE_PLANE_TURN_MAX_RAD between the samples.
SPHERE_PLANE_STEP_FACTOR = 2.0
SPHERE_PLANE_TURN_MAX_RAD = 0.25 * math.pi

# Cable-cable interference (wrapjax/_src/statics/interference.py): two segments are treated as
# parallel (no interior closest point) where |d1 x d2|^2 <= INTERFERENCE_PARALLEL_SIN2 |d1|^2
# |d2|^2 (sin^2 of their angle); golden-section iterations refining the straight-helix distance
# (the bracket shrinks by 0.618^60 ~ 3e-13).
INTERFERENCE_PARALLEL_SIN2 = 1e-28
INTERFERENCE_GOLDEN_ITERS = 60
