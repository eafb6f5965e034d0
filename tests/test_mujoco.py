"""Cross-check against MuJoCo's spatial-tendon cylinder wrapping.

MuJoCo (>= 4.0) wraps a spatial tendon ``P_i -> cylinder (sidesite) -> A_i`` along the
shortest path that goes round the side picked by the sidesite, as an unrolled helix, and
reports its length and its Jacobian. This is an independent implementation of the geometry
of ``docs/model.md`` section 2 and of the Jacobian of section 4, so on the poses where both
models apply they must agree to rounding.

Where they apply: MuJoCo's wrap has no memory. It wraps only when the straight segment
``P_i A_i`` cuts the cylinder (in the cross-section), and then for less than one turn. For
wrap direction ``lam`` and wrap angle ``w`` (tangent half-angle ``beta``) that is
``0 < w < 2 pi - 2 beta``; a wrapjax wrap with ``w`` beyond that (a cable that stays wrapped
although its straight segment would clear the link, e.g. the paper's Table 4 cables at
``theta_z = 0``), or any ``n > 0``, is history that MuJoCo cannot represent. Free cables
compare where the straight segment clears the cylinder.

Three references are compared: MuJoCo, the closed form of ``docs/model.md`` computed here in
numpy (independent of wrapjax), and wrapjax itself (skipped until it is importable).
"""

from __future__ import annotations

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

# The sidesite rule relied on here (the wrap goes the way round the polyline
# P -> sidesite -> A) is MuJoCo >= 4.0's; older versions pick the side by a half-plane test.
if tuple(int(v) for v in mujoco.__version__.split(".")[:2]) < (4, 0):
    pytest.skip(f"needs MuJoCo >= 4.0, found {mujoco.__version__}", allow_module_level=True)

import mujoco_model  # noqa: E402  (needs mujoco, so after the importorskip)

TWO_PI = 2.0 * np.pi

# Keep compared poses this far (rad) from MuJoCo's wrap/no-wrap switch and from w = 0: there
# the side MuJoCo picks, and whether it wraps at all, turns on rounding, and its arc length
# (an acos of a dot product, condition number 1 / sin(angle)) loses digits.
ANGLE_MARGIN = 0.05

# Base points must be clearly outside the cylinder (rho <= a has no tangent, model.md s. 3).
RHO_MARGIN = 0.05

# Agreement aimed for. Both sides are double precision closed forms of the same geometry; the
# errors seen (printed with -s) are <= 3e-14 relative for lengths and <= 1e-13 for Jacobians,
# the largest coming from the 1e-12 outward shift of free cables' attachment sites
# (mujoco_model.ATTACH_RADIUS_EPS). 1e-9 leaves room for other platforms and MuJoCo versions;
# a modelling difference (wrong side, pitch or frame) shows up at >= 1e-3.
LENGTH_RTOL = 1e-9
# Jacobian rows have magnitude |B_i| ~ |h_i|; errors are relative to the largest entry.
JAC_RTOL = 1e-9
# Leave points: relative to the pose's length scale (largest |P_i|).
POINT_RTOL = 1e-9

# Finite differences of MuJoCo's length for the Jacobian frame check: 5-point stencil with
# step 1e-3 rad. Truncation is O(step^4 |r|^5 / L^4) ~ 1e-11, rounding O(1e-15 L / step).
FD_STEP = 1e-3
FD_RTOL = 1e-7

# --------------------------------------------------------------------------------------------
# The paper robot (model.md section 6) and pose helpers.

PAPER_A = 1.0
PAPER_P = np.array([[39.0, 0.0, 0.0], [0.0, 39.0, 0.0], [-39.0, 0.0, 0.0], [0.0, -39.0, 0.0]])
PAPER_RA = np.array([0.0, np.pi / 3, np.pi, 4 * np.pi / 3])
PAPER_H = np.array([14.2, 16.2, 20.2, 24.2])


def rot(axis: str, angle: float) -> np.ndarray:
    """Rotation matrix about a coordinate axis.

    Args:
        axis: One of "x", "y", "z".
        angle: Angle in radians.

    Returns:
        Rotation matrix of shape (3, 3).
    """
    c, s = np.cos(angle), np.sin(angle)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def expm_so3(v: np.ndarray) -> np.ndarray:
    """Rotation matrix exp([v]_x) (Rodrigues).

    Args:
        v: Rotation vector of shape (3,).

    Returns:
        Rotation matrix of shape (3, 3).
    """
    theta = np.linalg.norm(v)
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    if theta < 1e-300:
        return np.eye(3) + K
    return np.eye(3) + np.sin(theta) / theta * K + (1.0 - np.cos(theta)) / theta**2 * K @ K


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """Uniformly distributed random rotation.

    Args:
        rng: Random generator.

    Returns:
        Rotation matrix of shape (3, 3).
    """
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


# --------------------------------------------------------------------------------------------
# Closed form of model.md in numpy (independent of wrapjax).


def cable_coords(a, P, rA, h, R):
    """Base points in each cable's frame {O_i}, with the cross-section angles of model.md s. 3.

    Args:
        a: Cylinder radius.
        P: Base points in the world frame, shape (m, 3).
        rA: Attachment angles, shape (m,).
        h: Attachment heights, shape (m,).
        R: Link-to-world rotation, shape (3, 3).

    Returns:
        Dict with x, y, z, rho, t (tangent length), phi in (-pi, pi], beta; each shape (m,).
    """
    p_link = P @ R  # rows R^T P_i
    c, s = np.cos(rA), np.sin(rA)
    x = c * p_link[:, 0] + s * p_link[:, 1]
    y = -s * p_link[:, 0] + c * p_link[:, 1]
    z = p_link[:, 2] - h
    rho = np.hypot(x, y)
    return dict(
        x=x,
        y=y,
        z=z,
        rho=rho,
        t=np.sqrt(np.maximum(rho**2 - a**2, 0.0)),
        phi=np.arctan2(y, x),
        beta=np.arccos(np.minimum(a / rho, 1.0)),
    )


def wrap_angle_n0(lam, phi, beta):
    """Wrap angle with n = 0 for direction lam (model.md s. 3); 0 where lam = 0.

    Args:
        lam: Wrap directions in {-1, 0, 1}, shape (m,).
        phi: Angle of P_i from A_i in the cross-section, shape (m,).
        beta: Tangent half-angle, shape (m,).

    Returns:
        Wrap angles in [0, 2 pi), shape (m,).
    """
    w_pos = np.mod(phi - beta, TWO_PI)
    w_neg = np.mod(-(phi + beta), TWO_PI)
    return np.where(lam > 0, w_pos, np.where(lam < 0, w_neg, 0.0))


def closed_form(a, P, rA, h, R, lam, w=None):
    """Length, leave point and Jacobian of every cable from model.md sections 2 and 4.

    Args:
        a: Cylinder radius.
        P: Base points in the world frame, shape (m, 3).
        rA: Attachment angles, shape (m,).
        h: Attachment heights, shape (m,).
        R: Link-to-world rotation, shape (3, 3).
        lam: Wrap directions in {-1, 0, 1}, shape (m,).
        w: Wrap angles, shape (m,); default the n = 0 branch.

    Returns:
        Dict with length (m,), wrap_angle (m,), leave_point (m, 3) in the world frame,
        jacobian (m, 3) (d length / d world angular velocity) and the ``cable_coords``.
    """
    g = cable_coords(a, P, rA, h, R)
    lam = np.asarray(lam)
    if w is None:
        w = wrap_angle_n0(lam, g["phi"], g["beta"])
    wrapped = lam != 0
    length_wrap = np.sqrt((a * w + g["t"]) ** 2 + g["z"] ** 2)
    pitch = g["z"] / (w + g["t"] / a)
    # Leave point in {O_i}; for a free cable it is A_i itself (w = 0).
    B_i = np.stack([a * np.cos(lam * w), a * np.sin(lam * w), pitch * w], axis=-1)
    B_i = np.where(wrapped[:, None], B_i, np.stack([np.full_like(w, a), 0 * w, 0 * w], -1))
    c, s = np.cos(rA), np.sin(rA)
    B_link = np.stack(
        [c * B_i[:, 0] - s * B_i[:, 1], s * B_i[:, 0] + c * B_i[:, 1], B_i[:, 2] + h], axis=-1
    )
    B = B_link @ R.T
    length = np.where(wrapped, length_wrap, np.linalg.norm(P - B, axis=-1))
    u = (P - B) / np.linalg.norm(P - B, axis=-1, keepdims=True)
    jac = -np.cross(B, u)
    return dict(length=length, wrap_angle=w, leave_point=B, jacobian=jac, **g)


def comparable(lam, w, g, a):
    """Where MuJoCo's memoryless wrap applies to a wrap state (see module docstring).

    Args:
        lam: Wrap directions, shape (m,).
        w: Wrap angles (any n), shape (m,).
        g: The ``cable_coords`` of the pose.
        a: Cylinder radius.

    Returns:
        Boolean mask, shape (m,).
    """
    outside = g["rho"] > a * (1.0 + RHO_MARGIN)
    # A free cable: its straight segment P_i A_i must clear the cylinder, |phi| < beta.
    free_ok = np.abs(g["phi"]) < g["beta"] - ANGLE_MARGIN
    # A wrapped cable: the segment must cut it, |phi| > beta; for direction lam that is the
    # wrap angle being below 2 pi - 2 beta (and so n = 0).
    wrap_ok = (w > ANGLE_MARGIN) & (w < TWO_PI - 2.0 * g["beta"] - ANGLE_MARGIN)
    return outside & np.where(lam == 0, free_ok, wrap_ok)


def sidesite_angles(lam, w, beta):
    """Sidesite angles (see ``mujoco_model.sidesite_wrapped``) for a wrap state.

    Args:
        lam: Wrap directions, shape (m,).
        w: Wrap angles, shape (m,).
        beta: Tangent half-angles, shape (m,).

    Returns:
        Signed angles from A_i, shape (m,); 0 (radially beyond A_i) for free cables.
    """
    return np.where(lam == 0, 0.0, lam * (w + beta) / 2.0)


# --------------------------------------------------------------------------------------------
# Named configurations.


def _random_lams(rng, a, P, rA, h, R):
    """Per cable, a random wrap state MuJoCo can represent at R, or None if some cable has none."""
    g = cable_coords(a, P, rA, h, R)
    m = len(P)
    ok = {}
    for s in (0, 1, -1):
        lam_s = np.full(m, s)
        ok[s] = comparable(lam_s, wrap_angle_n0(lam_s, g["phi"], g["beta"]), g, a)
    lam = np.zeros(m, dtype=int)
    for i in range(m):
        options = [s for s in (0, 1, -1) if ok[s][i]]
        if not options:
            return None
        lam[i] = rng.choice(options)
    return lam


def _random_pose(rng, a, P, rA, h):
    for _ in range(1000):
        R = random_rotation(rng)
        lam = _random_lams(rng, a, P, rA, h, R)
        if lam is not None:
            return R, lam
    raise RuntimeError("no comparable pose found")


def make_config(name: str):
    """Robot, pose and wrap directions of a named configuration.

    Args:
        name: "wrapped+", "wrapped-", "free", "paper-random-<seed>" or "random-robot-<seed>".

    Returns:
        Tuple (a, P, rA, h, R, lam).
    """
    paper = (PAPER_A, PAPER_P, PAPER_RA, PAPER_H)
    if name in ("wrapped+", "wrapped-"):
        # Link turned ~160 deg about Z (and tilted): every straight segment cuts the link, so
        # each cable can wrap either way round.
        R = rot("z", 2.8) @ rot("x", 0.2)
        lam = np.full(4, 1 if name == "wrapped+" else -1)
        return (*paper, R, lam)
    if name == "free":
        # Near the home pose every straight segment clears the link.
        return (*paper, rot("z", 0.3) @ rot("y", 0.2), np.zeros(4, dtype=int))
    kind, seed = name.rsplit("-", 1)
    rng = np.random.default_rng(int(seed))
    if kind == "paper-random":
        return (*paper, *_random_pose(rng, *paper))
    if kind == "random-robot":
        m = int(rng.integers(4, 7))
        a = float(rng.uniform(0.5, 2.0))
        radius = rng.uniform(20.0, 50.0, size=m)
        azimuth = rng.uniform(0.0, TWO_PI, size=m)
        P = np.stack(
            [radius * np.cos(azimuth), radius * np.sin(azimuth), rng.uniform(-20.0, 20.0, size=m)],
            axis=-1,
        )
        rA = rng.uniform(0.0, TWO_PI, size=m)
        h = rng.uniform(5.0, 30.0, size=m)
        return (a, P, rA, h, *_random_pose(rng, a, P, rA, h))
    raise ValueError(name)


CONFIGS = (
    ["wrapped+", "wrapped-", "free"]
    + [f"paper-random-{k}" for k in range(6)]
    + [f"random-robot-{k}" for k in range(10)]
)
# The oracle sweep over random robots builds one MuJoCo model and one program per robot: the
# first random robot in the default tier, the others in the full tier.
CONFIG_PARAMS = [
    pytest.param(c, marks=pytest.mark.slow) if c.startswith("random-robot-") and c[-1] != "0" else c
    for c in CONFIGS
]


# --------------------------------------------------------------------------------------------
# Comparison helpers.


def _errors(actual, expected, scale):
    """Max abs and max relative (to ``scale``) error."""
    abs_err = float(np.max(np.abs(np.asarray(actual) - np.asarray(expected))))
    return abs_err, abs_err / scale


def _report(label, name, actual, expected, scale):
    abs_err, rel_err = _errors(actual, expected, scale)
    print(f"[{label}:{name}] max abs err {abs_err:.2e}, rel {rel_err:.2e}")
    return rel_err


def _mujoco_at(a, P, rA, h, R, lam, w, beta):
    cables = mujoco_model.MujocoCables(a, P, rA, h)
    cables.set_sidesites(sidesite_angles(lam, w, beta))
    return cables.evaluate(R)


@pytest.mark.parametrize("name", CONFIG_PARAMS)
def test_configuration_is_in_mujoco_domain(name):
    """Sanity: every cable of every configuration is one MuJoCo can represent."""
    a, P, rA, h, R, lam = make_config(name)
    ref = closed_form(a, P, rA, h, R, lam)
    assert comparable(lam, ref["wrap_angle"], ref, a).all()
    if name.startswith("wrapped"):
        assert (lam != 0).all()
    if name == "free":
        assert (lam == 0).all()


@pytest.mark.parametrize("name", CONFIG_PARAMS)
def test_mujoco_matches_closed_form(name):
    """MuJoCo's tendon length, leave point and Jacobian equal the closed form of model.md."""
    a, P, rA, h, R, lam = make_config(name)
    ref = closed_form(a, P, rA, h, R, lam)
    mj = _mujoco_at(a, P, rA, h, R, lam, ref["wrap_angle"], ref["beta"])
    np.testing.assert_array_equal(mj.wrapped, lam != 0)

    rel = _report("closed-form length", name, mj.length, ref["length"], ref["length"].max())
    assert rel < LENGTH_RTOL
    jac_scale = np.abs(ref["jacobian"]).max()
    rel = _report("closed-form jacobian", name, mj.jacobian_world, ref["jacobian"], jac_scale)
    assert rel < JAC_RTOL
    wrapped = lam != 0
    if wrapped.any():
        scale = np.linalg.norm(P, axis=-1).max()
        err = _errors(mj.leave_point[wrapped], ref["leave_point"][wrapped], scale)[1]
        assert err < POINT_RTOL


def _fd_jacobian(cables, R, world: bool):
    """5-point finite-difference d length / d omega, omega in the world or the link frame."""
    jac = np.zeros((cables.m, 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = FD_STEP

        def length(s, e=e):
            dR = expm_so3(s * e)
            return cables.evaluate(dR @ R if world else R @ dR).length

        jac[:, k] = (-length(2) + 8 * length(1) - 8 * length(-1) + length(-2)) / (12 * FD_STEP)
    return jac


@pytest.mark.parametrize("name", ["wrapped+", "wrapped-", "free", "random-robot-0"])
def test_mujoco_jacobian_frames(name):
    """ten_J is w.r.t. the link-frame angular velocity; ten_J @ R^T is the world-frame one."""
    a, P, rA, h, R, lam = make_config(name)
    ref = closed_form(a, P, rA, h, R, lam)
    cables = mujoco_model.MujocoCables(a, P, rA, h)
    cables.set_sidesites(sidesite_angles(lam, ref["wrap_angle"], ref["beta"]))
    mj = cables.evaluate(R)
    scale = np.abs(mj.jacobian_local).max()
    fd_world = _fd_jacobian(cables, R, world=True)
    fd_local = _fd_jacobian(cables, R, world=False)
    assert _report("fd world jacobian", name, mj.jacobian_world, fd_world, scale) < FD_RTOL
    assert _report("fd local jacobian", name, mj.jacobian_local, fd_local, scale) < FD_RTOL
    # The two frames really differ at these poses, so the check above is not vacuous.
    assert _errors(mj.jacobian_local, fd_world, scale)[1] > 1e3 * FD_RTOL


# Offset (rad) of the probing sidesites from a sector edge: well above rounding, well below the
# sector widths of the poses used (> 0.3 rad).
SECTOR_PROBE = 0.01


@pytest.mark.parametrize("name", ["wrapped+", "paper-random-0", "random-robot-0"])
def test_sidesite_sector_rule(name):
    """A sidesite picks the wrap whose sector (opposite-P ray to opposite-A ray) holds it.

    For lam = +1 the sector, in angles from A_i, is (phi - pi, pi) with phi = w+ + beta the
    ccw angle of P_i; the - wrap's sector is the complement. Sidesites just inside and just
    outside each edge must select the expected wrap (compared through the length).
    """
    a, P, rA, h, R, _ = make_config(name)
    m = len(P)
    plus = closed_form(a, P, rA, h, R, np.ones(m, dtype=int))
    minus = closed_form(a, P, rA, h, R, -np.ones(m, dtype=int))
    # Cables whose straight segment cuts the link, so that both wraps exist.
    both = comparable(np.ones(m), plus["wrap_angle"], plus, a)
    both &= comparable(-np.ones(m), minus["wrap_angle"], minus, a)
    assert both.any()
    phi = plus["wrap_angle"] + plus["beta"]  # ccw angle of P_i from A_i, in (beta, 2 pi - beta)
    cables = mujoco_model.MujocoCables(a, P, rA, h)
    # (edge, offset, expect lam = +1): the + sector is (phi - pi, pi), the - sector the rest.
    probes = [
        (phi - np.pi, SECTOR_PROBE, True),
        (phi - np.pi, -SECTOR_PROBE, False),
        (np.full(m, np.pi), -SECTOR_PROBE, True),
        (np.full(m, np.pi), SECTOR_PROBE, False),
    ]
    for edge, offset, expect_plus in probes:
        cables.set_sidesites(edge + offset)
        mj = cables.evaluate(R)
        expected = (plus if expect_plus else minus)["length"]
        np.testing.assert_allclose(mj.length[both], expected[both], rtol=LENGTH_RTOL)


def test_mujoco_has_no_memory():
    """The paper's initial state (Table 4) is outside MuJoCo's model.

    At theta_z = 0 cable 1 is wrapped (lam = -1, w = 2 pi - beta = 4.738 rad) although its
    straight segment clears the link. MuJoCo, given a sidesite on that wrap's side, still
    returns the straight segment: this is why the comparison is restricted to the domain in
    ``comparable``.
    """
    R = np.eye(3)
    lam = np.array([-1, 0, 1, 0])
    ref = closed_form(PAPER_A, PAPER_P, PAPER_RA, PAPER_H, R, lam)
    np.testing.assert_allclose(ref["wrap_angle"][[0, 2]], 4.7380, atol=1e-4)
    mj = _mujoco_at(PAPER_A, PAPER_P, PAPER_RA, PAPER_H, R, lam, ref["wrap_angle"], ref["beta"])
    assert not mj.wrapped.any()
    straight = np.linalg.norm(
        PAPER_P - mujoco_model.attachment_points(PAPER_A, PAPER_RA, PAPER_H) @ R.T, axis=-1
    )
    np.testing.assert_allclose(mj.length, straight, rtol=LENGTH_RTOL)
    assert not comparable(lam, ref["wrap_angle"], ref, PAPER_A)[[0, 2]].any()


# --------------------------------------------------------------------------------------------
# wrapjax against MuJoCo.


def _wrapjax_single(a, P, rA, h, R, lam):
    wrapjax = pytest.importorskip("wrapjax")
    robot = wrapjax.Robot(a=a, P=P, rA=rA, h=h)
    state0 = wrapjax.initial_state(robot, R, lam, n=np.zeros(len(lam), dtype=int))
    _, out = wrapjax.rollout(robot, R[None], state0)
    # The tolerances assume float64 (tests/conftest.py enables jax_enable_x64).
    assert np.asarray(out.length).dtype == np.float64
    return out


def test_wrapjax_paper_robot_is_the_table():
    """wrapjax.paper_robot() is the robot cross-checked here (model.md section 6)."""
    wrapjax = pytest.importorskip("wrapjax")
    robot = wrapjax.paper_robot()
    np.testing.assert_allclose(float(robot.a), PAPER_A, rtol=0, atol=0)
    np.testing.assert_allclose(np.asarray(robot.P), PAPER_P, rtol=0, atol=0)
    # rA and h are given as decimals / multiples of pi: equal to rounding.
    np.testing.assert_allclose(np.asarray(robot.rA), PAPER_RA, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(np.asarray(robot.h), PAPER_H, rtol=1e-15, atol=1e-15)


@pytest.mark.parametrize("name", CONFIG_PARAMS)
def test_wrapjax_matches_mujoco(name):
    """At a single pose, the wrapjax length, leave point and Jacobian equal MuJoCo's."""
    a, P, rA, h, R, lam = make_config(name)
    out = _wrapjax_single(a, P, rA, h, R, lam)
    assert np.all(np.asarray(out.valid[0]))
    np.testing.assert_array_equal(np.asarray(out.lam[0]), lam)
    w = np.asarray(out.wrap_angle[0])
    ref = closed_form(a, P, rA, h, R, lam)
    assert comparable(lam, w, ref, a).all()
    mj = _mujoco_at(a, P, rA, h, R, lam, w, ref["beta"])
    np.testing.assert_array_equal(mj.wrapped, lam != 0)

    length = np.asarray(out.length[0])
    assert _report("wrapjax length", name, length, mj.length, mj.length.max()) < LENGTH_RTOL
    jac = np.asarray(out.jacobian[0])
    scale = np.abs(mj.jacobian_world).max()
    assert _report("wrapjax jacobian", name, jac, mj.jacobian_world, scale) < JAC_RTOL
    wrapped = lam != 0
    if wrapped.any():
        leave = np.asarray(out.leave_point[0])[wrapped]
        scale = np.linalg.norm(P, axis=-1).max()
        assert (
            _report("wrapjax leave point", name, leave, mj.leave_point[wrapped], scale) < POINT_RTOL
        )


def _trajectory(name):
    if name == "trajectory1":
        # model.md s. 6: rotation about Z, 0 to 540 deg, in 0.5 deg steps.
        thetas = np.deg2rad(np.arange(0.0, 540.0 + 0.25, 0.5))
        return np.stack([rot("z", t) for t in thetas])
    # Trajectory 2: axis tilted 30 deg from Z, swept about Z from 0 to 270 deg.
    thetas = np.deg2rad(np.arange(0.0, 270.0 + 0.25, 0.5))
    return np.stack([rot("z", t) @ rot("y", np.deg2rad(30.0)) for t in thetas])


@pytest.mark.slow
@pytest.mark.parametrize(
    "name", ["trajectory1", pytest.param("trajectory2", marks=pytest.mark.slow)]
)
def test_paper_trajectory_matches_mujoco(name):
    """Along the paper's trajectories, wrapjax agrees with MuJoCo wherever MuJoCo applies.

    The state is wrapjax's own (carried from the Table 4 initial state); at each sample the
    sidesites are put on the side wrapjax wraps, and cables in a state MuJoCo cannot represent
    (w >= 2 pi - 2 beta, several turns) are skipped and counted. The paper's own Table 4
    state is one of those (``test_mujoco_has_no_memory``).
    """
    wrapjax = pytest.importorskip("wrapjax")
    a, P, rA, h = PAPER_A, PAPER_P, PAPER_RA, PAPER_H
    Rs = _trajectory(name)
    robot = wrapjax.Robot(a=a, P=P, rA=rA, h=h)
    lam0 = np.array([-1, 0, 1, 0])
    state0 = wrapjax.initial_state(robot, Rs[0], lam0, n=np.zeros(4, dtype=int))
    _, out = wrapjax.rollout(robot, Rs, state0)
    lam_t = np.asarray(out.lam)
    w_t = np.asarray(out.wrap_angle)
    cables = mujoco_model.MujocoCables(a, P, rA, h)
    assert np.asarray(out.length).dtype == np.float64  # tolerances assume float64
    worst_len = worst_jac = worst_leave = 0.0
    scale_leave = np.linalg.norm(P, axis=-1).max()
    compared = np.zeros_like(lam_t, dtype=bool)
    for k, R in enumerate(Rs):
        g = cable_coords(a, P, rA, h, R)
        ok = comparable(lam_t[k], w_t[k], g, a) & np.asarray(out.valid[k])
        if not ok.any():
            continue
        compared[k] = ok
        cables.set_sidesites(sidesite_angles(lam_t[k], w_t[k], g["beta"]))
        mj = cables.evaluate(R)
        np.testing.assert_array_equal(mj.wrapped[ok], lam_t[k][ok] != 0)
        length = np.asarray(out.length[k])
        worst_len = max(worst_len, _errors(length[ok], mj.length[ok], mj.length.max())[1])
        jac = np.asarray(out.jacobian[k])
        scale = np.abs(mj.jacobian_world[ok]).max()
        worst_jac = max(worst_jac, _errors(jac[ok], mj.jacobian_world[ok], scale)[1])
        wr = ok & (lam_t[k] != 0)
        if wr.any():
            leave = np.asarray(out.leave_point[k])[wr]
            err = _errors(leave, mj.leave_point[wr], scale_leave)[1]
            worst_leave = max(worst_leave, err)
    wrapped_cmp = (compared & (lam_t != 0)).sum()
    print(
        f"[{name}] compared {compared.sum()} of {compared.size} cable samples "
        f"({wrapped_cmp} wrapped); max rel err length {worst_len:.2e}, "
        f"jacobian {worst_jac:.2e}, leave point {worst_leave:.2e}"
    )
    # Both trajectories pass through many wrapped samples MuJoCo can represent.
    assert wrapped_cmp > 100
    assert worst_len < LENGTH_RTOL
    assert worst_jac < JAC_RTOL
    assert worst_leave < POINT_RTOL
