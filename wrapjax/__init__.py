"""wrapjax: differentiable kinematics of cable robots whose cables wrap around their links.

Public API (everything else lives in private modules):

* `Robot`, `load_robot`, `load_initial`, `save_robot`: the robot description.
* `WrapState`, `initial_state`: the wrap state (`lam`, `n`, wrap angle) of each cable.
* `step`, `rollout`, `RolloutOutput`, `pose_kinematics`: kinematics along trajectories.
* `jacobian_closed_form`, `jacobian_autodiff`: length Jacobians d length / d omega.
* `rot_x`, `rot_y`, `rot_z`, `euler_zyx_deg`, `interpolate_rotations`: rotations.
* `paper_robot`, `paper_initial_state`, `paper_trajectory`: the paper's example.
"""

from ._jacobian import jacobian_autodiff, jacobian_closed_form
from ._paper import paper_initial_state, paper_robot, paper_trajectory
from ._robot import Robot
from ._robot_io import load_initial, load_robot, save_robot
from ._rollout import RolloutOutput, pose_kinematics, rollout, step
from ._rotations import euler_zyx_deg, interpolate_rotations, rot_x, rot_y, rot_z
from ._state import WrapState, initial_state

__version__ = "0.1.0"

__all__ = [
    "Robot",
    "RolloutOutput",
    "WrapState",
    "euler_zyx_deg",
    "initial_state",
    "interpolate_rotations",
    "jacobian_autodiff",
    "jacobian_closed_form",
    "load_initial",
    "load_robot",
    "paper_initial_state",
    "paper_robot",
    "paper_trajectory",
    "pose_kinematics",
    "rollout",
    "rot_x",
    "rot_y",
    "rot_z",
    "save_robot",
    "step",
]
