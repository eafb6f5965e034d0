"""wrapjax: differentiable kinematics of cable robots whose cables wrap around their links.

Public API (everything else lives in private modules):

* `Robot`, `load_robot`, `load_initial`, `save_robot`: the robot description;
  `load` / `LoadedRobot`: a robot file and its initial wrap state in one call.
* `load_trajectory`, `Trajectory`: a trajectory CSV (Euler angles, quaternions or
  rotation matrices, optional time) as rotations.
* `WrapState`, `initial_state`: the wrap state (`lam`, `n`, wrap angle) of each cable.
* `step`, `rollout`, `RolloutOutput`, `pose_kinematics`: kinematics along trajectories.
* `jacobian_closed_form`, `jacobian_autodiff`: length Jacobians d length / d omega.
* `rot_x`, `rot_y`, `rot_z`, `euler_zyx_deg`, `interpolate_rotations`: rotations.
* `paper_robot`, `paper_initial_state`, `paper_trajectory`: the paper's example.
* `save_mjcf`, `mjcf_xml`: a `Model` as MuJoCo MJCF; `robot_model`, `robot_qpos`,
  `robot_tendon_state`, `tendon_wrap_state`, `world_jacobian`: the link robot as a `Model`.
* `structure_matrix`, `LinkWeight`, `external_torque`: statics of one pose.
* `wrench_closure`, `wrench_feasible`, `tension_distribution`: per-pose tension tests.
* `workspace`, `euler_grid`, `tilt_grid`, `OrientationGrid`, `WorkspaceResult`: maps of the
  conventional, wrapping-allowed and recovered workspace.
* `sweep_trajectory`, `load_qpos_csv`, `JointTrajectory`, `analyse_tendons`,
  `TendonAnalysis`, `tendon_state_changes`: tendon lengths and moment arms of a `Model` along
  joint trajectories, the carried path next to MuJoCo's memoryless one;
  `tendon_kinematics_batch`, `TendonKinematics`, `TendonLengths`: lengths and ten_J of a
  `Model` at a batch of independent poses (MuJoCo's memoryless choice, or given states);
  `tendon_jacobian_entries`, `JacobianEntries`: the layout of its sparse ten_J.
* `plot_lengths`, `plot_configuration`, `plot_workspace`, `plot_tendons`: pictures.
* `design` (submodule): gradient-based design of anchor points with optax.

Layout (dependencies point one way, top to bottom):

* `wrapjax/_src/numerics.py`: epsilons and guarded elementary functions (`xla_flags.py`,
  `compiler.py`: XLA:CPU flags and a fusion boundary);
* `wrapjax/_src/rotations.py`: rotation helpers;
* `wrapjax/_src/kernels/`: wrap kernels, one module per surface (`link_geometry.py` and
  `link_wrap.py`: a cable wrapping the robot's own cylindrical link);
* `wrapjax/_src/robot.py`, `state.py`, `rollout.py`, `jacobian.py`, `paper.py`: the link robot,
  its wrap state, the rollout along trajectories and the length Jacobians;
* `wrapjax/_src/statics/`: structure matrix, wrench closure, tensions;
* `wrapjax/_src/workspace/`: orientation grids and workspace sweeps;
* `wrapjax/_src/design/`: objectives and the optax optimiser (public as `wrapjax.design`);
* `wrapjax/_src/io/`: robot files (TOML), trajectories, reports;
* `wrapjax/_src/viz/`: pictures (matplotlib);
* `wrapjax/cli/`: the command line, one module per sub-command.
"""

# First of all, before anything starts JAX: the XLA:CPU workaround flag (see xla_flags.py).
from wrapjax._src import xla_flags as _xla_flags  # isort: skip
from wrapjax import design as design
from wrapjax._src.compile_cache import enable_compile_cache as enable_compile_cache
from wrapjax._src.io.mjcf import load_mjcf as load_mjcf
from wrapjax._src.io.mjcf_write import mjcf_xml as mjcf_xml
from wrapjax._src.io.mjcf_write import save_mjcf as save_mjcf
from wrapjax._src.io.qpos_csv import QposRangeWarning as QposRangeWarning
from wrapjax._src.io.qpos_csv import load_qpos_csv as load_qpos_csv
from wrapjax._src.io.robot_toml import LoadedRobot as LoadedRobot
from wrapjax._src.io.robot_toml import load as load
from wrapjax._src.io.robot_toml import load_initial as load_initial
from wrapjax._src.io.robot_toml import load_robot as load_robot
from wrapjax._src.io.robot_toml import save_robot as save_robot
from wrapjax._src.io.trajectory_csv import Trajectory as Trajectory
from wrapjax._src.io.trajectory_csv import load_trajectory as load_trajectory
from wrapjax._src.jacobian import jacobian_autodiff as jacobian_autodiff
from wrapjax._src.jacobian import jacobian_closed_form as jacobian_closed_form
from wrapjax._src.paper import paper_initial_state as paper_initial_state
from wrapjax._src.paper import paper_robot as paper_robot
from wrapjax._src.paper import paper_trajectory as paper_trajectory
from wrapjax._src.pose import PoseEstimate as PoseEstimate
from wrapjax._src.pose import PoseInputError as PoseInputError
from wrapjax._src.pose import SeparatingMotion as SeparatingMotion
from wrapjax._src.pose import StateCandidate as StateCandidate
from wrapjax._src.pose import StateIdentification as StateIdentification
from wrapjax._src.pose import TrackOutput as TrackOutput
from wrapjax._src.pose import identify_state as identify_state
from wrapjax._src.pose import pose_from_lengths as pose_from_lengths
from wrapjax._src.pose import resolve_state as resolve_state
from wrapjax._src.pose import separating_motion as separating_motion
from wrapjax._src.pose import track as track
from wrapjax._src.robot import Robot as Robot
from wrapjax._src.rollout import RolloutOutput as RolloutOutput
from wrapjax._src.rollout import pose_kinematics as pose_kinematics
from wrapjax._src.rollout import rollout as rollout
from wrapjax._src.rollout import step as step
from wrapjax._src.rotations import euler_zyx_deg as euler_zyx_deg
from wrapjax._src.rotations import interpolate_rotations as interpolate_rotations
from wrapjax._src.rotations import rot_x as rot_x
from wrapjax._src.rotations import rot_y as rot_y
from wrapjax._src.rotations import rot_z as rot_z
from wrapjax._src.state import WrapState as WrapState
from wrapjax._src.state import initial_state as initial_state
from wrapjax._src.statics.interference import CableInterference as CableInterference
from wrapjax._src.statics.interference import cable_interference as cable_interference
from wrapjax._src.statics.interference import cables_clear_mask as cables_clear_mask
from wrapjax._src.statics.interference import (
    interference_from_kinematics as interference_from_kinematics,
)
from wrapjax._src.statics.structure import LinkWeight as LinkWeight
from wrapjax._src.statics.structure import external_torque as external_torque
from wrapjax._src.statics.structure import structure_matrix as structure_matrix
from wrapjax._src.statics.tension import tension_distribution as tension_distribution
from wrapjax._src.statics.tension import wrench_closure as wrench_closure
from wrapjax._src.statics.tension import wrench_feasible as wrench_feasible
from wrapjax._src.tendon.analysis import JointTrajectory as JointTrajectory
from wrapjax._src.tendon.analysis import TendonAnalysis as TendonAnalysis
from wrapjax._src.tendon.analysis import TendonStateChange as TendonStateChange
from wrapjax._src.tendon.analysis import analyse_tendons as analyse_tendons
from wrapjax._src.tendon.analysis import sweep_trajectory as sweep_trajectory
from wrapjax._src.tendon.analysis import tendon_state_changes as tendon_state_changes
from wrapjax._src.tendon.certificate import TendonStepBound as TendonStepBound
from wrapjax._src.tendon.certificate import TendonStepCertificate as TendonStepCertificate
from wrapjax._src.tendon.certificate import tendon_step_bound as tendon_step_bound
from wrapjax._src.tendon.certificate import tendon_step_certificate as tendon_step_certificate
from wrapjax._src.tendon.paths import JacobianEntries as JacobianEntries
from wrapjax._src.tendon.paths import TendonKinematics as TendonKinematics
from wrapjax._src.tendon.paths import TendonLengths as TendonLengths
from wrapjax._src.tendon.paths import tendon_jacobian_entries as tendon_jacobian_entries
from wrapjax._src.tendon.paths import tendon_kinematics_batch as tendon_kinematics_batch
from wrapjax._src.tendon.pose import TendonPoseEstimate as TendonPoseEstimate
from wrapjax._src.tendon.pose import TendonPoseInputError as TendonPoseInputError
from wrapjax._src.tendon.pose import TendonStateCandidate as TendonStateCandidate
from wrapjax._src.tendon.pose import TendonStateIdentification as TendonStateIdentification
from wrapjax._src.tendon.pose import TendonTrackOutput as TendonTrackOutput
from wrapjax._src.tendon.pose import identify_tendon_state as identify_tendon_state
from wrapjax._src.tendon.pose import tendon_pose_from_lengths as tendon_pose_from_lengths
from wrapjax._src.tendon.pose import tendon_track as tendon_track
from wrapjax._src.tendon.rollout import TendonOutput as TendonOutput
from wrapjax._src.tendon.rollout import TendonState as TendonState
from wrapjax._src.tendon.rollout import tendon_rollout as tendon_rollout
from wrapjax._src.tendon.rollout import tendon_state as tendon_state
from wrapjax._src.tree.from_robot import robot_model as robot_model
from wrapjax._src.tree.from_robot import robot_qpos as robot_qpos
from wrapjax._src.tree.from_robot import robot_tendon_state as robot_tendon_state
from wrapjax._src.tree.from_robot import tendon_wrap_state as tendon_wrap_state
from wrapjax._src.tree.from_robot import world_jacobian as world_jacobian
from wrapjax._src.tree.kinematics import body_poses as body_poses
from wrapjax._src.tree.model import Model as Model
from wrapjax._src.viz.rollout_plots import plot_configuration as plot_configuration
from wrapjax._src.viz.rollout_plots import plot_lengths as plot_lengths
from wrapjax._src.viz.tendon_plots import plot_tendons as plot_tendons
from wrapjax._src.viz.workspace_plots import plot_workspace_slices as plot_workspace
from wrapjax._src.workspace.sweep import OrientationGrid as OrientationGrid
from wrapjax._src.workspace.sweep import WorkspaceResult as WorkspaceResult
from wrapjax._src.workspace.sweep import euler_grid as euler_grid
from wrapjax._src.workspace.sweep import load_workspace as load_workspace
from wrapjax._src.workspace.sweep import tilt_grid as tilt_grid
from wrapjax._src.workspace.sweep import workspace as workspace

__version__ = "0.1.0"

__all__ = [
    "CableInterference",
    "JointTrajectory",
    "LinkWeight",
    "LoadedRobot",
    "Model",
    "OrientationGrid",
    "PoseEstimate",
    "PoseInputError",
    "QposRangeWarning",
    "Robot",
    "RolloutOutput",
    "SeparatingMotion",
    "StateCandidate",
    "StateIdentification",
    "TendonAnalysis",
    "JacobianEntries",
    "TendonKinematics",
    "TendonLengths",
    "TendonOutput",
    "TendonPoseEstimate",
    "TendonPoseInputError",
    "TendonStateCandidate",
    "TendonStateIdentification",
    "TendonTrackOutput",
    "TendonState",
    "TendonStateChange",
    "TendonStepBound",
    "TendonStepCertificate",
    "TrackOutput",
    "Trajectory",
    "WorkspaceResult",
    "WrapState",
    "analyse_tendons",
    "body_poses",
    "cable_interference",
    "cables_clear_mask",
    "design",
    "enable_compile_cache",
    "euler_grid",
    "euler_zyx_deg",
    "external_torque",
    "identify_state",
    "identify_tendon_state",
    "initial_state",
    "interference_from_kinematics",
    "interpolate_rotations",
    "jacobian_autodiff",
    "jacobian_closed_form",
    "load",
    "load_initial",
    "load_mjcf",
    "load_qpos_csv",
    "load_robot",
    "load_trajectory",
    "load_workspace",
    "mjcf_xml",
    "paper_initial_state",
    "paper_robot",
    "paper_trajectory",
    "plot_configuration",
    "plot_lengths",
    "plot_tendons",
    "plot_workspace",
    "pose_from_lengths",
    "pose_kinematics",
    "resolve_state",
    "robot_model",
    "robot_qpos",
    "robot_tendon_state",
    "rollout",
    "rot_x",
    "rot_y",
    "rot_z",
    "save_mjcf",
    "save_robot",
    "separating_motion",
    "step",
    "structure_matrix",
    "sweep_trajectory",
    "tendon_jacobian_entries",
    "tendon_kinematics_batch",
    "tendon_pose_from_lengths",
    "tendon_rollout",
    "tendon_state",
    "tendon_track",
    "tendon_state_changes",
    "tendon_step_bound",
    "tendon_step_certificate",
    "tendon_wrap_state",
    "tension_distribution",
    "tilt_grid",
    "track",
    "workspace",
    "world_jacobian",
    "wrench_closure",
    "wrench_feasible",
]

_xla_flags.check()
