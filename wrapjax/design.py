"""Gradient-based design of a robot's anchor points with optax (`wrapjax.design`).

Typical use::

    import optax, wrapjax
    from wrapjax import design

    robot = wrapjax.paper_robot()
    target = design.cone_target(45.0)                      # poses to serve, as a path
    objective = design.closure_objective(target)           # smooth loss, robot -> scalar
    box = design.Constraints(P_lo=(-40, -40, -5), P_hi=(40, 40, 5), h_lo=5, h_hi=35)
    new, hist = design.optimize(robot, objective, steps=200, constraints=box)
    design.compare(robot, new, objective, target)          # smooth and exact, before/after

How the wrap state is handled
-----------------------------
Which way each cable is wrapped (and how many turns) is history, and it depends on the
design: moving a base point moves the tangent points. The objectives therefore take a
`Target` (a path of poses plus a *rule* for the state at its first pose: fixed directions
`lam0` and revolution counts `n0`, wrap angle from the geometry of the current design) and
rebuild the whole state sequence from the current design at every evaluation, inside `jit`,
with `wrapjax.rollout`. Nothing has to be recomputed outside `jit` between steps. The state is
gradient-free, so each step follows the gradient of the active smooth branch (see
`wrapjax._src.design.objectives`); the non-smooth truth is measured separately by
`closure_fraction`.

Constraints are enforced by projection after every update (`Constraints.project`): base points
are clipped into a box, heights into an interval (the link `[0, L]` by default when the robot
has a length), the radius into an interval. Fields that are not design variables (`params`)
are held fixed.
"""

from wrapjax._src.design.objectives import RolloutObjective as RolloutObjective
from wrapjax._src.design.objectives import Target as Target
from wrapjax._src.design.objectives import box_penalty as box_penalty
from wrapjax._src.design.objectives import closure_fraction as closure_fraction
from wrapjax._src.design.objectives import closure_objective as closure_objective
from wrapjax._src.design.objectives import cone_target as cone_target
from wrapjax._src.design.objectives import height_penalty as height_penalty
from wrapjax._src.design.objectives import pose_margin as pose_margin
from wrapjax._src.design.objectives import structure_matrices as structure_matrices
from wrapjax._src.design.objectives import target_rollout as target_rollout
from wrapjax._src.design.objectives import tension_spread_objective as tension_spread_objective
from wrapjax._src.design.objectives import weighted_sum as weighted_sum
from wrapjax._src.design.objectives import winch_travel_objective as winch_travel_objective
from wrapjax._src.design.objectives import wrench_closure_mask as wrench_closure_mask
from wrapjax._src.design.optimize import PAPER_TASK_DESCRIPTION as PAPER_TASK_DESCRIPTION
from wrapjax._src.design.optimize import Constraints as Constraints
from wrapjax._src.design.optimize import DesignHistory as DesignHistory
from wrapjax._src.design.optimize import DesignTask as DesignTask
from wrapjax._src.design.optimize import compare as compare
from wrapjax._src.design.optimize import optimize as optimize
from wrapjax._src.design.optimize import paper_task as paper_task

__all__ = [
    "Constraints",
    "DesignHistory",
    "RolloutObjective",
    "Target",
    "box_penalty",
    "closure_fraction",
    "closure_objective",
    "compare",
    "cone_target",
    "height_penalty",
    "optimize",
    "paper_task",
    "PAPER_TASK_DESCRIPTION",
    "DesignTask",
    "pose_margin",
    "structure_matrices",
    "target_rollout",
    "tension_spread_objective",
    "weighted_sum",
    "winch_travel_objective",
    "wrench_closure_mask",
]
