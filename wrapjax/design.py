"""Gradient-based design of a robot's anchor points with optax (`wrapjax.design`).

Typical use::

    import optax, wrapjax
    from wrapjax import design

    robot = wrapjax.load_robot("my_robot.toml")            # any robot, m >= 4 cables
    target = design.cone_target(45.0, robot=robot)         # poses to serve, as a path
    objective = design.closure_objective(target)           # smooth loss, robot -> scalar
    box = design.default_constraints(robot)                # or design.Constraints(...)
    new, hist = design.optimize(robot, objective, steps=200, constraints=box)
    hist.best_step, hist.final_worse                       # the best iterate is returned
    design.compare(robot, new, objective, target)          # smooth and exact, before/after

or, all defaults in one call (what `wrapjax design ROBOT.toml` runs)::

    result = design.run_task(design.design_task(robot, tilt_deg=45.0))
    result.robot, result.report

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

By default (`cone_target` without `state` or `lam0`) the state at the first pose is derived
from each design as the workspace derives its home state: free where the straight cable
clears the link, else wrapped the short way round, for any number of cables. The paper's task
(`paper_task`) keeps the paper's Table 4 directions explicitly.

What is returned is the best iterate by an exact measure (the objective's own: the
wrench-closure fraction of the target for the closure objectives, the exact winch travel for
the travel one), not the last one; `DesignHistory` says which step it is and whether the last
iterate is worse than the start (a warning says so too). "Before" is always the robot as
given. The default learning rate is 0.5% of the robot's size (`default_learning_rate`), so the
defaults do not depend on the length unit.

Constraints are enforced by projection after every update (`Constraints.project`): base points
are clipped into a box, heights into an interval (the link `[0, L]` by default when the robot
has a length), the radius into an interval. Fields that are not design variables (`params`)
are held fixed.
"""

from wrapjax._src.design.objectives import MIN_CLOSURE_CABLES as MIN_CLOSURE_CABLES
from wrapjax._src.design.objectives import Measure as Measure
from wrapjax._src.design.objectives import RolloutObjective as RolloutObjective
from wrapjax._src.design.objectives import Target as Target
from wrapjax._src.design.objectives import box_penalty as box_penalty
from wrapjax._src.design.objectives import closure_fraction as closure_fraction
from wrapjax._src.design.objectives import closure_measure as closure_measure
from wrapjax._src.design.objectives import closure_objective as closure_objective
from wrapjax._src.design.objectives import cone_target as cone_target
from wrapjax._src.design.objectives import height_penalty as height_penalty
from wrapjax._src.design.objectives import pose_margin as pose_margin
from wrapjax._src.design.objectives import structure_matrices as structure_matrices
from wrapjax._src.design.objectives import target_rollout as target_rollout
from wrapjax._src.design.objectives import tension_spread_objective as tension_spread_objective
from wrapjax._src.design.objectives import travel_measure as travel_measure
from wrapjax._src.design.objectives import weighted_sum as weighted_sum
from wrapjax._src.design.objectives import winch_travel as winch_travel
from wrapjax._src.design.objectives import winch_travel_objective as winch_travel_objective
from wrapjax._src.design.objectives import wrench_closure_mask as wrench_closure_mask
from wrapjax._src.design.optimize import OBJECTIVES as OBJECTIVES
from wrapjax._src.design.optimize import PAPER_TASK_DESCRIPTION as PAPER_TASK_DESCRIPTION
from wrapjax._src.design.optimize import Constraints as Constraints
from wrapjax._src.design.optimize import DesignHistory as DesignHistory
from wrapjax._src.design.optimize import DesignResult as DesignResult
from wrapjax._src.design.optimize import DesignTask as DesignTask
from wrapjax._src.design.optimize import OptimizeResult as OptimizeResult
from wrapjax._src.design.optimize import compare as compare
from wrapjax._src.design.optimize import default_constraints as default_constraints
from wrapjax._src.design.optimize import default_learning_rate as default_learning_rate
from wrapjax._src.design.optimize import design_task as design_task
from wrapjax._src.design.optimize import objective_by_name as objective_by_name
from wrapjax._src.design.optimize import optimize as optimize
from wrapjax._src.design.optimize import paper_task as paper_task
from wrapjax._src.design.optimize import run_task as run_task

__all__ = [
    "Constraints",
    "DesignHistory",
    "DesignResult",
    "DesignTask",
    "Measure",
    "MIN_CLOSURE_CABLES",
    "OBJECTIVES",
    "OptimizeResult",
    "PAPER_TASK_DESCRIPTION",
    "RolloutObjective",
    "Target",
    "box_penalty",
    "closure_fraction",
    "closure_measure",
    "closure_objective",
    "compare",
    "cone_target",
    "default_constraints",
    "default_learning_rate",
    "design_task",
    "height_penalty",
    "objective_by_name",
    "optimize",
    "paper_task",
    "pose_margin",
    "run_task",
    "structure_matrices",
    "target_rollout",
    "tension_spread_objective",
    "travel_measure",
    "weighted_sum",
    "winch_travel",
    "winch_travel_objective",
    "wrench_closure_mask",
]
