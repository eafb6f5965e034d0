"""Writes the example notebooks (`python notebooks/_make_notebooks.py`).

The .ipynb files are generated from the cell sources below (without outputs), so that the
notebooks stay reviewable as code; both are committed. `tests/test_notebooks.py` executes
every generated notebook top to bottom.
"""

from __future__ import annotations

from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

HERE = Path(__file__).resolve().parent


def setup(
    extra: str = "", plots: str = "plot_configuration, plot_lengths", pyplot: bool = True
) -> str:
    """The first code cell: imports, then float64 (before any array is made)."""
    lines = ["import jax"]
    if pyplot:
        lines.append("import matplotlib.pyplot as plt")
    lines += ["import numpy as np", "", "import wrapjax as wj"]
    if extra:
        lines.append(extra)
    lines += [
        f"from wrapjax import {plots}",
        "",
        'jax.config.update("jax_enable_x64", True)',
        "%matplotlib inline",
    ]
    return "\n".join(lines)


def paper_example() -> nbformat.NotebookNode:
    cells = [
        new_markdown_cell("""\
# 01 - The paper's validation example

The 4-cable robot of the paper's section 6: a cylinder of radius `a = 1 cm` on a spherical
joint at the origin, base points 39 cm out on the world x and y axes, attachment points at
heights 14.2 to 24.2 cm (`docs/model.md`, section 6). Cables 1 and 3 start
wrapped almost a full turn (Table 4), cables 2 and 4 start free.

This notebook rolls the robot along **trajectory 1** (`R = Rz(theta_z)`, `theta_z` from 0 to
540 deg), plots the cable lengths against `theta_z` (the paper's Fig. 12) and draws the
configuration in 3D."""),
        new_code_cell(setup(pyplot=False)),
        new_code_cell("""\
robot = wj.paper_robot()
print(robot)
for i in range(robot.m):
    P = np.asarray(robot.P[i])
    print(f"cable {i + 1}: P = {P}, rA = {np.degrees(float(robot.rA[i])):6.1f} deg, "
          f"h = {float(robot.h[i]):.1f} cm")"""),
        new_markdown_cell("""\
## Rollout of trajectory 1

The wrap state (direction `lam`, revolutions `n`, wrap angle) is history: it starts from
Table 4 and is carried from sample to sample by `wrapjax.rollout` (a `lax.scan` over the
discrete recurrence, everything else in parallel). Samples every 0.5 deg."""),
        new_code_cell("""\
theta, R = wj.paper_trajectory("z", step_deg=0.5)
state0 = wj.paper_initial_state(robot)
state_T, out = jax.jit(wj.rollout)(robot, R, state0)
print(f"{len(theta)} samples, all valid: {bool(np.all(np.asarray(out.valid)))}")
print("initial state: lam =", np.asarray(state0.lam), " w =", np.round(np.asarray(state0.w), 4))
print("final state:   lam =", np.asarray(state_T.lam), " n =", np.asarray(state_T.n),
      " w =", np.round(np.asarray(state_T.w), 4))"""),
        new_code_cell("""\
# Where each cable changes state (direction lam, revolutions n) along the trajectory.
lam, n = np.asarray(out.lam), np.asarray(out.n)
for i in range(robot.m):
    changes = np.nonzero((np.diff(lam[:, i]) != 0) | (np.diff(n[:, i]) != 0))[0] + 1
    text = ", ".join(f"{theta[t]:.1f} deg: (lam, n) {lam[t - 1, i]:+d},{n[t - 1, i]} -> "
                     f"{lam[t, i]:+d},{n[t, i]}" for t in changes)
    print(f"cable {i + 1}: {text or 'no change'}")"""),
        new_markdown_cell("## Cable lengths against `theta_z` (cf. the paper's Fig. 12)"),
        new_code_cell("""\
fig = plot_lengths(theta, out, title="Paper robot, trajectory 1", unit=robot.units)"""),
        new_markdown_cell("""\
## 3D configuration

At the start (`theta_z = 0`, Table 4) and at the end (`theta_z = 540 deg`). Helices are the
wrapped parts, straight lines run from the leave points `B_i` (x) to the base points `P_i`."""),
        new_code_cell("""\
first = jax.tree_util.tree_map(lambda x: x[0], out)
fig = plot_configuration(robot, R[0], first, title="theta_z = 0 deg (Table 4)")"""),
        new_code_cell("""\
last = jax.tree_util.tree_map(lambda x: x[-1], out)
fig = plot_configuration(robot, R[-1], last, title=f"theta_z = {theta[-1]:g} deg")"""),
        new_markdown_cell("""\
## The length Jacobian

Row `i` of `d length / d omega` is `-(B_i x u_i)` (envelope theorem, `docs/model.md` section 4).
Autodiff through the closed-form length (with the discrete state held) agrees:"""),
        new_code_cell("""\
t = 300  # theta_z = 150 deg
J_closed = np.asarray(out.jacobian[t])
J_auto = np.asarray(jax.jit(wj.jacobian_autodiff)(robot, R[t], out.lam[t], out.wrap_angle[t]))
print(np.round(J_closed, 5))
print("max |closed form - autodiff| =", float(np.abs(J_closed - J_auto).max()))"""),
    ]
    return new_notebook(cells=cells, metadata=_metadata())


def design_example() -> nbformat.NotebookNode:
    cells = [
        new_markdown_cell("""\
# 03 - Designing the anchor points with optax

**Task** (`wrapjax.design.paper_task()`, also `wrapjax design --paper`): the paper robot's
link axis should sweep a **45 deg cone** about the world Z-axis,
`R(psi) = Rz(psi) Ry(45 deg) Rz(-psi)`, `psi = 0..360 deg` (121 poses visited in order),
starting from the Table 4 wrap directions (cables 1 and 3 wrapped, `n = 0`), and stay
**wrench closure** (WC) at every pose: some strictly positive cable tensions hold the link
in equilibrium, so any small torque can be resisted. The paper's design does this for only
about three quarters of the cone.

**Design variables**: base points `P` in the box `|x|, |y| <= 45`, `0 <= z <= 10` cm (a
frame around the paper's base plane) and attachment heights `h` in `[5, 35]` cm. The
constraints are enforced by projection after every adam step.

**Smooth objective**: a smooth hinge on a per-pose WC margin (`closure_objective`): the
margin combines the smallest entry of the self-stress `T* = P_null(W) 1` (for 4 cables
`min T* > 0` *is* the WC condition) with the conditioning `sigma_min / sigma_rms` of the
structure matrix `W = [B_i x u_i]`. The wrap state is recomputed from the design at every
evaluation (fixed directions and turns at the first pose, wrap angles from the geometry) and
carried along the path; it carries no gradient, so a step follows the gradient of the active
smooth branch.

**Honest measure**: the exact, non-smooth fraction of the 121 poses that are WC (null-space
sign test, an LP for other cable counts), before and after - and on poses that were not
optimised for."""),
        new_code_cell(setup(plots="design, plot_configuration")),
        new_code_cell("""\
task = design.paper_task()
print(task.description)
before = design.wrench_closure_mask(task.robot, task.target)
print(f"paper robot: {before.sum()} of {before.size} target poses are wrench closure "
      f"({before.mean():.1%})")"""),
        new_markdown_cell("## Optimise"),
        new_code_cell("""\
new, hist = design.optimize(task.robot, task.objective, steps=task.steps,
                            optimizer=task.optimizer, constraints=task.constraints,
                            params=task.params, progress=False)
print(f"objective: {hist.objective[0]:.5f} -> {hist.objective[-1]:.6f} in {task.steps} steps")
print("inside the box:", task.constraints.violation(new) == 0.0)
fig, ax = plt.subplots(figsize=(6, 3.5))
ax.semilogy(hist.objective)
ax.set_xlabel("step")
ax.set_ylabel("smooth objective")
ax.set_title("closure_objective during the optimisation")
ax.grid(True, alpha=0.3)"""),
        new_markdown_cell("""\
## Before / after, measured exactly

On the 121 target poses, on a 4x denser sampling of the same cone, and on neighbouring
cones (40 and 50 deg) that the optimiser never saw."""),
        new_code_cell("""\
res = design.compare(task.robot, new, task.objective, task.target,
                     objective_values=hist.objective[[0, -1]])
print("objective before/after:", np.round(res["objective"], 6))
print(f"WC fraction on the target: {res['measure']['before']:.3f} -> "
      f"{res['measure']['after']:.3f}")
for tilt, count in ((45.0, 481), (40.0, 121), (50.0, 121)):
    check = design.cone_target(tilt, count=count, lam0=task.target.lam0)
    print(f"cone {tilt:g} deg, {count} poses: {design.closure_fraction(task.robot, check):.3f}"
          f" -> {design.closure_fraction(new, check):.3f}")"""),
        new_code_cell("""\
# The smooth margin along the cone, and where the exact test says WC.
pose_margins = jax.jit(jax.vmap(design.pose_margin))


def margin(rob):
    return pose_margins(design.structure_matrices(design.target_rollout(rob, task.target)))


psi = np.linspace(0.0, 360.0, task.target.R.shape[0])
after = design.wrench_closure_mask(new, task.target)
fig, ax = plt.subplots(figsize=(7, 3.5))
for rob, mask, label in ((task.robot, before, "paper design"), (new, after, "optimised")):
    line, = ax.plot(psi, np.asarray(margin(rob)), label=f"{label} (WC {mask.mean():.0%})")
    ax.plot(psi[~mask], np.asarray(margin(rob))[~mask], "x", color=line.get_color())
ax.axhline(0.0, color="k", lw=0.8)
ax.set_xlabel("psi (deg)")
ax.set_ylabel("smooth WC margin")
ax.set_title("x: not wrench closure (exact test)")
ax.legend()
ax.grid(True, alpha=0.3)"""),
        new_markdown_cell("## The designs"),
        new_code_cell("""\
P0, P1 = np.asarray(task.robot.P), np.asarray(new.P)
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
ax1.add_patch(plt.Rectangle((-45, -45), 90, 90, fill=False, ls=":", color="0.5"))
for i in range(new.m):
    ax1.annotate("", xy=P1[i, :2], xytext=P0[i, :2], arrowprops=dict(arrowstyle="->"))
    ax1.plot(*P0[i, :2], "o", color=f"C{i}", mfc="none")
    ax1.plot(*P1[i, :2], "s", color=f"C{i}", label=f"cable {i + 1}: z = {P1[i, 2]:.1f} cm")
ax1.set_aspect("equal")
ax1.set_title("base points, top view (o: paper, s: optimised)")
ax1.legend(fontsize=8)
x = np.arange(new.m)
ax2.bar(x - 0.2, np.asarray(task.robot.h), 0.4, label="paper")
ax2.bar(x + 0.2, np.asarray(new.h), 0.4, label="optimised")
ax2.set_xticks(x, [f"cable {i + 1}" for i in x])
ax2.set_ylabel("attachment height h (cm)")
ax2.legend()
fig.tight_layout()"""),
        new_code_cell("""\
# The first target pose (psi = 0), which the paper design does not hold in wrench closure.
out0 = jax.tree_util.tree_map(lambda x: x[0], design.target_rollout(task.robot, task.target))
fig = plot_configuration(task.robot, task.target.R[0], out0,
                         title=f"paper design, psi = 0 (WC: {bool(before[0])})")"""),
        new_code_cell("""\
out1 = jax.tree_util.tree_map(lambda x: x[0], design.target_rollout(new, task.target))
fig = plot_configuration(new, task.target.R[0], out1,
                         title=f"optimised design, psi = 0 (WC: {bool(after[0])})")"""),
        new_markdown_cell("""\
## Save and reload

The optimised robot is written as TOML with the initial-state rule (directions and turns at
the first target pose), here into a temporary folder, and loads back exactly."""),
        new_code_cell("""\
import tempfile
from pathlib import Path

path = Path(tempfile.mkdtemp(prefix="wrapjax_nb03_")) / "paper_optimised.toml"
wj.save_robot(new, path, lam=task.target.lam0, n=task.target.n0,
              name="paper, optimised for the 45 deg cone", units="cm")
again = wj.load_robot(path)
assert np.array_equal(np.asarray(again.P), np.asarray(new.P))
assert design.closure_fraction(again, task.target) == res["measure"]["after"]
print(path.read_text()[:400])"""),
    ]
    return new_notebook(cells=cells, metadata=_metadata())


def workspace_example() -> nbformat.NotebookNode:
    cells = [
        new_markdown_cell("""\
# 02 - Workspace maps and the recovered region

For every pose of an orientation grid, `wrapjax.workspace` decides whether the link is in
wrench closure (WC) under two models (`docs/model.md` section 5):

* **conventional**: straight cables only; a pose where any straight cable cuts the link
  (interference) is discarded;
* **wrapping-allowed**: the wrap-aware cable paths of `wrapjax` (helix + tangent segment);
* **recovered** = wrapping-allowed and not conventional: the paper's headline region.

The wrap state is history, so each map says which state it assumes. Here: the paper robot,
link axis tilted by `tilt` towards azimuth `azimuth` (`R = Rz(azimuth) Ry(tilt)`, no spin),
in mode `"continuation"`: every pose is reached from the home pose with the Table 4 state,
first tilting, then turning in azimuth (`wrapjax.workspace` docstring), so the map is that of
one stated family of paths. Mode `"enumerate"` instead tries every wrap branch at each pose
(an upper bound over histories)."""),
        new_code_cell("""\
import tempfile
from pathlib import Path

import jax
import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Image, display

import wrapjax as wj

jax.config.update("jax_enable_x64", True)
%matplotlib inline"""),
        new_code_cell("""\
robot = wj.paper_robot()
grid = wj.tilt_grid(np.arange(0.0, 361.0, 5.0), np.arange(0.0, 91.0, 3.0), 0.0)
res = wj.workspace(robot, grid, state0=wj.paper_initial_state(robot), progress=False)
print(f"{res.poses} poses, mode {res.mode}")
for key, val in res.fractions.items():
    print(f"  {key:13s} {val:.3f} of the orientation volume "
          f"({res.count_fractions[key]:.3f} of the grid points)")"""),
        new_markdown_cell("""\
## Maps

Colour: the wrap-aware closure margin (0 = no closure); black contour: the conventional
workspace's boundary; hatched: the recovered region."""),
        new_code_cell("""\
# The picture goes to a temporary folder: running the notebook leaves no files behind.
out_dir = Path(tempfile.mkdtemp(prefix="wrapjax_nb02_"))
display(Image(filename=str(wj.plot_workspace(res, out_dir / "workspace_tilt.png"))))"""),
        new_code_cell("""\
az, tilt = grid.axes[0], grid.axes[1]
cat = np.zeros(res.conventional.shape[:2])
cat[res.conventional[..., 0] & res.wrapping[..., 0]] = 1
cat[res.recovered[..., 0]] = 2
lost = res.conventional[..., 0] & ~res.wrapping[..., 0]
cat[lost] = 3
fig, ax = plt.subplots(figsize=(8, 3.8))
cmap = plt.matplotlib.colors.ListedColormap(["0.9", "tab:blue", "tab:orange", "tab:red"])
ax.pcolormesh(az, tilt, cat.T, cmap=cmap, vmin=-0.5, vmax=3.5, shading="nearest")
ax.set_xlabel("azimuth (deg)")
ax.set_ylabel("tilt (deg)")
ax.set_title("grey: neither, blue: both models, orange: recovered (wrapping only), "
             "red: conventional only", fontsize=9)
fig.tight_layout()"""),
        new_markdown_cell("""\
## Without history: the best wrap branch at every pose

`mode="enumerate"` tries lam in {0, +1, -1} with n = 0 for every cable at every pose, so it
bounds what any history could reach with at most one partial turn per cable."""),
        new_code_cell("""\
res_any = wj.workspace(robot, grid, mode="enumerate", n_max=0, progress=False)
for key in ("conventional", "wrapping", "recovered"):
    print(f"  {key:13s} continuation {res.fractions[key]:.3f}   "
          f"enumerate {res_any.fractions[key]:.3f}")"""),
    ]
    return new_notebook(cells=cells, metadata=_metadata())


def pose_example() -> nbformat.NotebookNode:
    cells = [
        new_markdown_cell("""\
# 04 - Pose from measured cable lengths

To control a cable robot one measures cable lengths (winch encoders) and needs the pose. With
cables wrapped around the link the lengths depend on the wrap state (direction `lam`,
revolutions `n`), which is history. This notebook runs the paper robot along trajectory 1
(540 deg about Z, through every state change of the paper's Fig. 12), adds length noise,
**tracks** the rotation and the wrap state back from the lengths, identifies the **start-up
state** from one set of lengths, and **calibrates** the robot's base points and heights from
measured data by gradient descent."""),
        new_code_cell(setup(extra="import jax.numpy as jnp", plots="plot_lengths")),
        new_code_cell("""\
def rotation_error_rad(Ra, Rb):
    \"\"\"Angle of Ra^T Rb, (..., 3, 3) -> (...): 2 asin(|Ra - Rb|_F / sqrt 8), exact near 0.\"\"\"
    d = np.linalg.norm(np.asarray(Ra) - np.asarray(Rb), axis=(-2, -1))
    return 2 * np.arcsin(np.minimum(d / np.sqrt(8.0), 1.0))


robot, s0 = wj.paper_robot(), wj.paper_initial_state()
theta, R = wj.paper_trajectory("z", step_deg=1.0)
_, ro = jax.jit(wj.rollout)(robot, R, s0)
sigma = 1e-3  # length noise, cm (10 um)
rng = np.random.default_rng(0)
L = np.asarray(ro.length) + sigma * rng.normal(size=ro.length.shape)
_, tr = jax.jit(wj.track)(robot, L, s0, R[0], length_std=sigma)
err = rotation_error_rad(R, tr.R)
print(f"{len(theta)} samples: converged {np.mean(tr.converged):.0%}, "
      f"lam and n recovered exactly: {bool((tr.lam == ro.lam).all() and (tr.n == ro.n).all())}")
print(f"rotation error: median {np.degrees(np.median(err)):.2e} deg, "
      f"max {np.degrees(err.max()):.2e} deg")"""),
        new_markdown_cell("""\
The error against the reported uncertainty (`PoseEstimate.covariance` for the given noise:
`sqrt(trace)` is the expected size of the rotation error), with the samples where any cable
changes state marked. The spin about the link axis is the weakly observed direction while
cables are straight; wrapped cables observe it well."""),
        new_code_cell("""\
est = jax.jit(jax.vmap(lambda l, r, lam, n, w: wj.pose_from_lengths(
    robot, l, wj.WrapState(lam, n, w, jnp.ones_like(lam, bool)), r, length_std=sigma,
    transitions=False)))(L, tr.R, tr.lam, tr.n, tr.wrap_angle)
expected = np.sqrt(np.trace(np.asarray(est.covariance), axis1=1, axis2=2))
changes = np.nonzero(((np.diff(ro.lam, axis=0) != 0) | (np.diff(ro.n, axis=0) != 0)).any(1))[0]
fig, ax = plt.subplots(figsize=(8, 3.5))
ax.semilogy(theta, np.degrees(err), lw=0.8, label="|rotation error|")
ax.semilogy(theta, np.degrees(expected), lw=1.2, label="expected (sqrt trace of covariance)")
for t in changes:
    ax.axvline(theta[t + 1], color="0.7", lw=0.6)
ax.set_xlabel("theta_z (deg)")
ax.set_ylabel("deg")
ax.set_title("tracking with 10 um length noise (grey: a cable changes state)")
ax.legend(fontsize=8)
fig.tight_layout()"""),
        new_markdown_cell("""\
## The start-up state

At switch-on neither the pose nor the wrap state is known. `identify_state` tries every
branch and ranks the candidates. At the Table 4 pose cables 1 and 3 see their base points
straight ahead (`phi = 0`), so wrapping either way round by the same angle gives the same
length: several states fit exactly. A small known motion separates them."""),
        new_code_cell("""\
res = wj.identify_state(robot, np.asarray(ro.length[0]))
print(res.statement)
for c in res.candidates[:6]:
    print(f"  lam {np.asarray(c.lam)}, n {np.asarray(c.n)}: residual {float(c.residual):.1e} cm")
fits = [c for c in res.candidates if c.fits]
motion = wj.separating_motion(robot, fits)
R_after = np.asarray(R[0]) @ motion.R_delta
_, after = wj.rollout(robot, np.stack([np.asarray(R[0]), R_after]), s0, substeps=8)
k, rms = wj.resolve_state(robot, fits, motion, np.asarray(after.length[1]))
print(f"separating motion: {motion.name} (predictions differ by {motion.separation:.3f} cm)")
print(f"picked lam {np.asarray(fits[k].lam)}; true lam {np.asarray(s0.lam)}")"""),
        new_markdown_cell("""\
## Calibration

The estimate is differentiable with respect to the robot's parameters (implicit function
theorem), so a robot model can be fitted to data: here a "true" robot whose base points are
0.5 cm and heights 0.3 cm off the nominal design, observed with known rotations (e.g. from a
motion-capture session) on trajectory 2; the nominal model is fitted by adam on the squared
rotation errors and checked on samples it was not fitted on (trajectory 1)."""),
        new_code_cell("""\
import optax

true = robot.replace(P=robot.P + jnp.asarray([0.5, -0.5, 0.5]), h=robot.h - 0.3)
th2, R2 = wj.paper_trajectory("tilted", step_deg=5.0)
s2 = wj.paper_initial_state(true, np.asarray(R2[0]))
_, ro2 = wj.rollout(true, R2, s2)
_, ro1 = wj.rollout(true, R[::8], wj.initial_state(true, np.eye(3), lam=s0.lam, n=s0.n))
L2 = np.asarray(ro2.length) + sigma * rng.normal(size=ro2.length.shape)
L1 = np.asarray(ro1.length) + sigma * rng.normal(size=ro1.length.shape)


def rot_err(rob, Ls, Rs, out):
    est = jax.vmap(lambda l, r, lam, n, w: wj.pose_from_lengths(
        rob, l, wj.WrapState(lam, n, w, jnp.ones_like(lam, bool)), r, transitions=False))(
        Ls, Rs, out.lam, out.n, out.wrap_angle)
    # |R_est - R|_F^2 = 8 sin^2(angle / 2), about 2 angle^2: a smooth squared rotation error.
    return jnp.mean(jnp.sum((est.R - Rs) ** 2, axis=(-2, -1))) / 2


params = {"P": robot.P, "h": robot.h}
loss = jax.jit(lambda p: rot_err(robot.replace_unchecked(**p), L2, R2, ro2))
grad = jax.jit(jax.grad(lambda p: rot_err(robot.replace_unchecked(**p), L2, R2, ro2)))
opt = optax.adam(0.02)
state = opt.init(params)
rms = lambda p, Ls, Rs, out: np.degrees(np.sqrt(float(rot_err(
    robot.replace_unchecked(**p), Ls, Rs, out))))
print(f"before: train {rms(params, L2, R2, ro2):.4f} deg, "
      f"held-out {rms(params, L1, R[::8], ro1):.4f} deg")
for _ in range(150):
    upd, state = opt.update(grad(params), state)
    params = optax.apply_updates(params, upd)
print(f"after:  train {rms(params, L2, R2, ro2):.4f} deg, "
      f"held-out {rms(params, L1, R[::8], ro1):.4f} deg")
print("height error before / after (cm):", np.round(np.asarray(robot.h - true.h), 3),
      np.round(np.asarray(params["h"] - true.h), 3))"""),
    ]
    return new_notebook(cells=cells, metadata=_metadata())


SPOOL_XML = """\
<mujoco model="spool">
  <compiler angle="radian"/>
  <worldbody>
    <geom name="post" type="cylinder" size="{r} 0.2"/>
    <site name="s0" pos="-0.3 0 0"/>
    <body name="arm">
      <joint name="hinge" type="hinge" axis="0 0 1"/>
      <site name="s1" pos="{x} 0 0.02"/>
      <geom type="sphere" size="0.01" pos="0.3 0 0"/>
    </body>
  </worldbody>
  <tendon>
    <spatial name="cable"><site site="s0"/><geom geom="post"/><site site="s1"/></spatial>
  </tendon>
</mujoco>"""


def tendon_example() -> nbformat.NotebookNode:
    cells = [
        new_markdown_cell("""\
# 05 - Tendons of MuJoCo models: MuJoCo's lengths, carried wrap state, 2 pi, gradients

`wrapjax.load_mjcf` reads a MuJoCo MJCF model (bodies, joints, sites, spatial tendons over
sphere and cylinder geoms, sidesites, pulleys) into a `wrapjax.Model`. At one configuration
`wrapjax.tendon_state` is MuJoCo's own, memoryless choice of every wrap (straight, or which
side); along a trajectory `wrapjax.tendon_rollout` **carries** the wrap state from sample to
sample, so a tendon never snaps to the other side of a surface and a cylinder wrap can pass
2 pi. `wrapjax.analyse_tendons` runs both along a `wrapjax.sweep_trajectory` and
`wrapjax.plot_tendons` draws them.

Moment arm = -dL/dq (the biomechanical convention), minus MuJoCo's `ten_J`; for a hinge in
length unit per rad. This notebook: myo-sim's elbow model against MuJoCo's `mj_tendon`, an
elbow sweep where MuJoCo's path snaps and the carried one does not, a cylinder wrap past
2 pi, and a gradient checked by finite differences."""),
        new_code_cell(setup(extra="import mujoco\nimport myo_sim", plots="plot_tendons")),
        new_code_cell("""\
from pathlib import Path

ELBOW = Path(myo_sim.__file__).parent / "models" / "legacy" / "elbow" / "myoelbow_2dof6muscles.xml"
model = wj.load_mjcf(ELBOW)
m = mujoco.MjModel.from_xml_path(str(ELBOW))
print(f"{model.nbody - 1} bodies, joints {model.jnt_names}, {model.ntendon} tendons, "
      f"{model.nwrap} wrap segments on {len(model.wrap_names)} surfaces {model.wrap_type}")
for j, name in enumerate(model.jnt_names):
    lo, hi = np.rad2deg(np.asarray(model.jnt_range[j]))
    print(f"  {name}: range {lo:.0f} .. {hi:.0f} deg")"""),
        new_markdown_cell("""\
## Against MuJoCo at random configurations

At random q inside the joint ranges: wrapjax's memoryless path (`TendonAnalysis.mujoco_length`,
`.mujoco_moment_arm`: lengths and -dL/dq on the state `tendon_state` picks at each q) against
MuJoCo's C `mj_tendon` (`ten_length`, `-ten_J`)."""),
        new_code_cell("""\
def mujoco_tendons(m, Q):
    \"\"\"MuJoCo's ten_length (T, ntendon) and -ten_J (T, ntendon, nv) at each qpos.\"\"\"
    d = mujoco.MjData(m)
    L, M = np.zeros((len(Q), m.ntendon)), np.zeros((len(Q), m.ntendon, m.nv))
    for k, q in enumerate(Q):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_tendon(m, d)
        L[k] = d.ten_length
        # ten_J is sparse in mujoco 4 (its rows' structure is in the model): spread it out.
        mujoco.mju_sparse2dense(M[k], d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
        M[k] *= -1
    return L, M


T = 201  # the elbow sweep below has as many samples: one compilation for both
rng = np.random.default_rng(0)
lo, hi = np.asarray(model.jnt_range).T
Q_random = lo + (hi - lo) * rng.random((T, model.nq))
res_random = wj.analyse_tendons(model, Q_random)
L_mj, M_mj = mujoco_tendons(m, Q_random)
print(f"{T} random q: max |length - MuJoCo| = "
      f"{np.abs(res_random.mujoco_length[0] - L_mj).max():.2e} m, max |moment arm - MuJoCo| = "
      f"{np.abs(res_random.mujoco_moment_arm[0] - M_mj).max():.2e} m")"""),
        new_markdown_cell("""\
## Sweeping the elbow: where MuJoCo's memoryless path snaps

Inside the elbow's range (0 .. 130 deg) the carried state and MuJoCo's agree (`wrapjax
tendons --myo elbow` counts 0 differing samples). Flexing further, to 200 deg (past the
joint limit, which MuJoCo does not enforce on kinematics), the triceps paths over the
`TRI_wrap` cylinder reach the point where the other side is shorter: MuJoCo's path snaps
over, the length jumps; the carried path stays on its side. `|` marks a carried state change,
dashed is MuJoCo's path where it differs."""),
        new_code_cell("""\
traj = wj.sweep_trajectory(model, T, joints="r_elbow_flex", ranges={"r_elbow_flex": (0.0, 3.5)})
res = wj.analyse_tendons(model, traj)
L_mj, M_mj = mujoco_tendons(m, traj.Q[0])
print("max |memoryless length - MuJoCo| along the sweep:",
      f"{np.abs(res.mujoco_length[0] - L_mj).max():.2e} m")
x_deg = np.rad2deg(traj.x[0])
for t, name in enumerate(model.tendon_names):
    differs = res.differs[0, :, t]
    jump_mj = np.abs(np.diff(res.mujoco_length[0, :, t])).max()
    jump = np.abs(np.diff(res.length[0, :, t])).max()
    where = f"from {x_deg[differs][0]:.0f} deg" if differs.any() else "nowhere"
    print(f"tendon {t + 1} ({name}): MuJoCo differs {where} ({differs.sum()} samples); "
          f"largest step between samples: MuJoCo {1e3 * jump_mj:.1f} mm, carried "
          f"{1e3 * jump:.1f} mm")
for t, changes in enumerate(wj.tendon_state_changes(model, res)):
    for c in changes:
        print(f"tendon {t + 1}: carried wrap {c.wrap} ({c.surface}) {c.side_from} -> "
              f"{c.side_to} at {x_deg[c.sample]:.1f} deg")"""),
        new_code_cell("""\
fig = plot_tendons(model, traj, res, unit="m", title="myoelbow: elbow flexion past its range")"""),
        new_markdown_cell("""\
## A cylinder wrap past 2 pi

A cable from a fixed site round a fixed post (radius `r = 0.05`) to a site on an arm turning
about the post's axis. From -2.5 rad the cable is straight, touches the post at
`-2 asin(r / R)` and then winds on: the carried wrap angle passes 2 pi (`turns` 0 -> 1) at
`pi + 2 acos(r / R)`; MuJoCo's memoryless path always takes the shorter way round. Unrolled,
the wrapped length is `hypot(2 sqrt(R^2 - r^2) + r w, dz)` for wrap angle `w`."""),
        new_code_cell(
            'SPOOL = """\\\n'
            + SPOOL_XML
            + '"""\n'
            + """\
R_SITE, R_POST, DZ = 0.3, 0.05, 0.02
spool = wj.load_mjcf(SPOOL.format(r=R_POST, x=R_SITE))
straj = wj.sweep_trajectory(spool, 161, ranges={"hinge": (-2.5, 9.0)})
sres = wj.analyse_tendons(spool, straj)
theta = straj.x[0]
for c in wj.tendon_state_changes(spool, sres)[0]:
    print(f"sample {c.sample} ({theta[c.sample]:.3f} rad): side {c.side_from} -> "
          f"{c.side_to}, turns {c.turns_from} -> {c.turns_to}")
print(f"closed form: entry after {-2 * np.arcsin(R_POST / R_SITE):.3f} rad, "
      f"2 pi after {np.pi + 2 * np.arccos(R_POST / R_SITE):.3f} rad")
w = theta + 2 * np.arcsin(R_POST / R_SITE)
L_ref = np.hypot(2 * np.sqrt(R_SITE**2 - R_POST**2) + R_POST * w, DZ)
on = w > 0
print(f"final wrap angle {sres.angle[0, -1, 0]:.3f} rad = {sres.angle[0, -1, 0] / np.pi:.2f} pi;"
      f" max |length - unrolled| = {np.abs(sres.length[0, on, 0] - L_ref[on]).max():.1e} m")"""
        ),
        new_code_cell("""\
fig = plot_tendons(spool, straj, sres, unit="m", title="spool: a wrap past 2 pi")"""),
        new_markdown_cell("""\
## A gradient, checked by finite differences

The model is a pytree: `jax.grad` of a loss over a carried rollout gives a `Model` of
gradients. Here the mean squared cable length over the spool sweep, with respect to the post's
radius and the arm site's x coordinate; the check rebuilds the model from the XML with the
value moved by +-h (central differences)."""),
        new_code_cell("""\
Q = straj.Q[0]


@jax.jit
def loss(mdl):
    _, out = wj.tendon_rollout(mdl, Q, wj.tendon_state(mdl, Q[0]))
    return (out.length**2).mean()


value, g = jax.jit(jax.value_and_grad(loss))(spool)
h = 1e-6
fd_r = (loss(wj.load_mjcf(SPOOL.format(r=R_POST + h, x=R_SITE)))
        - loss(wj.load_mjcf(SPOOL.format(r=R_POST - h, x=R_SITE)))) / (2 * h)
fd_x = (loss(wj.load_mjcf(SPOOL.format(r=R_POST, x=R_SITE + h)))
        - loss(wj.load_mjcf(SPOOL.format(r=R_POST, x=R_SITE - h)))) / (2 * h)
s1 = spool.site_names.index("s1")
print(f"loss {float(value):.6f} m^2")
print(f"d loss / d radius: autodiff {float(g.wrap_radius[0]):.8f}, finite differences "
      f"{float(fd_r):.8f}")
print(f"d loss / d s1.x:   autodiff {float(g.site_pos[s1, 0]):.8f}, finite differences "
      f"{float(fd_x):.8f}")"""),
    ]
    return new_notebook(cells=cells, metadata=_metadata())


def _metadata() -> dict:
    return {
        "kernelspec": {"display_name": "Python 3", "language": "python", "name": "python3"},
        "language_info": {"name": "python"},
    }


NOTEBOOKS = {
    "01_paper_example.ipynb": paper_example,
    "02_workspace.ipynb": workspace_example,
    "03_design.ipynb": design_example,
    "04_pose_estimation.ipynb": pose_example,
    "05_tendons.ipynb": tendon_example,
}


def main(argv: list[str] | None = None) -> None:
    """Writes every notebook next to this script; with --execute, also runs each one (in a
    temporary folder, with nbclient) and stores its outputs."""
    import argparse
    import tempfile

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--execute", action="store_true", help="run and store the outputs")
    ap.add_argument("names", nargs="*", help="notebooks to write (default: all)")
    args = ap.parse_args(argv)
    for name, make in NOTEBOOKS.items():
        if args.names and name not in args.names:
            continue
        nb = make()
        for k, cell in enumerate(nb.cells):  # stable ids: regenerating gives the same file
            cell["id"] = f"{name[:2]}-{k:02d}"
        nbformat.validate(nb)
        if args.execute:
            import nbclient

            with tempfile.TemporaryDirectory() as tmp:
                nbclient.NotebookClient(
                    nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": tmp}}
                ).execute()
        nbformat.write(nb, HERE / name)
        print(f"wrote {HERE / name}" + (" (executed)" if args.execute else ""))


if __name__ == "__main__":
    main()
