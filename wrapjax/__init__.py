"""wrapjax: differentiable kinematics of cable robots whose cables wrap around their links.

Public API (everything else lives in private modules):

* `Robot`, `load_robot`, `load_initial`, `save_robot`: the robot description.
* `WrapState`, `initial_state`: the wrap state (`lam`, `n`, wrap angle) of each cable.
* `step`, `rollout`, `RolloutOutput`, `pose_kinematics`: kinematics along trajectories.
* `jacobian_closed_form`, `jacobian_autodiff`: length Jacobians d length / d omega.
* `rot_x`, `rot_y`, `rot_z`, `euler_zyx_deg`, `interpolate_rotations`: rotations.
* `paper_robot`, `paper_initial_state`, `paper_trajectory`: the paper's example.
* `structure_matrix`, `LinkWeight`, `external_torque`: statics of one pose.
* `wrench_closure`, `wrench_feasible`, `tension_distribution`: per-pose tension tests.
* `workspace`, `euler_grid`, `tilt_grid`, `OrientationGrid`, `WorkspaceResult`: maps of the
  conventional, wrapping-allowed and recovered workspace.
* `plot_lengths`, `plot_configuration`, `plot_workspace`: pictures (matplotlib).
* `design` (submodule): gradient-based design of anchor points with optax.
"""

from . import design
from ._jacobian import jacobian_autodiff, jacobian_closed_form
from ._paper import paper_initial_state, paper_robot, paper_trajectory
from ._plot import plot_configuration, plot_lengths
from ._plot_workspace import plot_workspace_slices as plot_workspace
from ._robot import Robot
from ._robot_io import load_initial, load_robot, save_robot
from ._rollout import RolloutOutput, pose_kinematics, rollout, step
from ._rotations import euler_zyx_deg, interpolate_rotations, rot_x, rot_y, rot_z
from ._state import WrapState, initial_state
from ._statics import LinkWeight, external_torque, structure_matrix
from ._tension import tension_distribution, wrench_closure, wrench_feasible
from ._workspace import OrientationGrid, WorkspaceResult, euler_grid, tilt_grid, workspace

__version__ = "0.1.0"

__all__ = [
    "LinkWeight",
    "OrientationGrid",
    "Robot",
    "RolloutOutput",
    "WorkspaceResult",
    "WrapState",
    "design",
    "euler_grid",
    "euler_zyx_deg",
    "external_torque",
    "initial_state",
    "interpolate_rotations",
    "jacobian_autodiff",
    "jacobian_closed_form",
    "load_initial",
    "load_robot",
    "paper_initial_state",
    "paper_robot",
    "paper_trajectory",
    "plot_configuration",
    "plot_lengths",
    "plot_workspace",
    "pose_kinematics",
    "rollout",
    "rot_x",
    "rot_y",
    "rot_z",
    "save_robot",
    "step",
    "structure_matrix",
    "tension_distribution",
    "tilt_grid",
    "workspace",
    "wrench_closure",
    "wrench_feasible",
]
