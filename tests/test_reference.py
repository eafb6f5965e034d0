"""Tests of the independent NumPy reference, and of the JAX library against it.

Part 1 checks the paper-route reference (``reference_numpy.py``) against figures derived by
hand from the geometry (in the comments below, not from code output) and against
first-principles properties (tangency, shortest path, Jacobian by finite differences).

Part 2 compares ``wrapjax`` with the reference sample by sample on the paper's two
trajectories and on seeded random smooth trajectories. Run with ``-s`` to see the maximum
differences.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

try:
    from . import reference_numpy as ref
except ImportError:  # tests/ is not a package: pytest puts it on sys.path
    import reference_numpy as ref

DEG = math.pi / 180.0
TWO_PI = 2.0 * math.pi

# --------------------------------------------------------------------------------------
# Hand derivation for the paper robot (docs/model.md section 6), a = 1, |P_i| = 39.
#
# In {O_i}, rho_i = 39 for every cable at every pose of trajectory 1 (R = Rz(theta) keeps
# the axis vertical), so the tangent half-angle is beta = acos(1/39) = 1.5451470 rad
# = 88.53075 deg and the tangent length is t = sqrt(39^2 - 1) = sqrt(1520) = 38.98718.
# z_i = -h_i (P_i lies in the plane z = 0).
#
# The projection of P_i seen from {O_i} is at angle phi_i(theta) = angle(P_i) - rA_i - theta:
#   cable 1: 0      - 0      - theta = -theta
#   cable 2: pi/2   - pi/3   - theta = pi/6 - theta
#   cable 3: pi     - pi     - theta = -theta
#   cable 4: -pi/2  - 4pi/3  - theta = pi/6 - theta   (mod 2 pi)
#
# Table 4 (theta = 0):
#   cable 1, lam = -1: B at phi + beta = beta, reached clockwise: w = 2 pi - beta
#            = 2 pi - acos(1/39) = 4.7380 rad.
#   cable 3, lam = +1: B at phi - beta = -beta, reached counter-clockwise: w = 2 pi - beta.
#   cables 2, 4: phi = 30 deg, inside [-beta, beta]: free.
#
# Trajectory 1, theta = 0 .. 540 deg (samples k = 0 .. 1080 at 0.5 deg):
#   cable 1 (lam = -1): w = -(phi + beta) + 2 pi = 2 pi - beta + theta, increasing. Never
#     unwraps. n = floor(w / 2 pi) becomes 1 at theta = beta = 88.53 deg (first sample with
#     n = 1: 89.0 deg, k = 178) and 2 at theta = beta + 360 = 448.53 deg (k = 898).
#     At 540 deg: lam = -1, n = 2, w = 5 pi - beta = 14.1628.
#   cable 3 (lam = +1): w = phi - beta + 2 pi = 2 pi - beta - theta, decreasing; w = 0 at
#     theta = 360 - 88.53 = 271.47 deg: free from 271.5 deg (k = 543). Free while
#     phi = -theta (mod 2 pi) stays in [-beta, beta], i.e. until theta = 360 + 88.53
#     = 448.53 deg; past -beta it wraps with lam = -1 from w = 0 (first sample 449.0 deg,
#     k = 898), w = -(phi + beta) = theta - 2 pi - beta. At 540 deg: lam = -1, n = 0,
#     w = pi - beta = 1.5964.
#   cables 2 and 4: free while pi/6 - theta >= -beta, i.e. theta <= 30 + 88.53 = 118.53
#     deg; then lam = -1 (first sample 119.0 deg, k = 238), w = theta - pi/6 - beta.
#     n = 1 from w = 2 pi, theta = 390 + 88.53 = 478.53 deg (k = 958). At 540 deg:
#     lam = -1, n = 1, w = 3 pi - pi/6 - beta = 17 pi / 6 - beta = 7.3560.
#   Lengths while wrapped (unrolled cylinder): l = sqrt((a w + t)^2 + z^2).
# --------------------------------------------------------------------------------------
BETA = math.acos(1.0 / 39.0)
T39 = math.sqrt(39.0**2 - 1.0)
H = (14.2, 16.2, 20.2, 24.2)


def trajectory_1() -> tuple[np.ndarray, np.ndarray]:
    """Paper trajectory 1: ``R = Rz(theta)``, theta 0..540 deg in 0.5 deg steps."""
    theta = np.arange(1081) * 0.5 * DEG
    return theta, np.stack([ref.rot_z(t) for t in theta])


def trajectory_2() -> tuple[np.ndarray, np.ndarray]:
    """Paper trajectory 2: ``R = Rz(theta) Ry(30 deg)``, theta 0..270 deg, 0.5 deg steps."""
    theta = np.arange(541) * 0.5 * DEG
    return theta, np.stack([ref.rot_z(t) @ ref.rot_y(30.0 * DEG) for t in theta])


@pytest.fixture(scope="module")
def paper_traj1():
    """Reference rollout of trajectory 1 from Table 4."""
    a, P, rA, h, lam0, w0 = ref.paper_setup()
    theta, R = trajectory_1()
    return theta, R, ref.reference_rollout(a, P, rA, h, R, lam0, w0)


# ----------------------------------- part 1: self-checks ------------------------------


def test_paper_setup_table4():
    a, P, rA, h, lam0, w0 = ref.paper_setup()
    assert a == 1.0
    np.testing.assert_array_equal(lam0, [-1, 0, 1, 0])
    expected = 2.0 * math.pi - math.acos(1.0 / 39.0)
    assert abs(expected - 4.7380) < 5e-5  # the value printed in Table 4
    np.testing.assert_allclose(w0, [expected, 0.0, expected, 0.0], rtol=0, atol=1e-12)


def test_paper_phi_matches_tangent_points():
    """Eq. 28 / Tables 1-2 put B at the tangent point ``phi -+ beta`` (model.md section 3)."""
    rng = np.random.default_rng(0)
    for _ in range(2000):
        a = rng.uniform(0.5, 2.0)
        rho = a * rng.uniform(1.01, 40.0)
        ang = rng.uniform(-math.pi, math.pi)
        x, y = rho * math.cos(ang), rho * math.sin(ang)
        beta = math.acos(a / rho)
        for lam in (1, -1):
            phi = ref.paper_phi(x, y, a, lam)
            assert -0.5 * math.pi < phi < TWO_PI
            target = (ang - beta) if lam == 1 else -(ang + beta)
            d = (phi - target + math.pi) % TWO_PI - math.pi
            assert abs(d) < 1e-12


def test_trajectory1_table4_sample0(paper_traj1):
    _, _, out = paper_traj1
    np.testing.assert_array_equal(out["lam"][0], [-1, 0, 1, 0])
    np.testing.assert_array_equal(out["n"][0], [0, 0, 0, 0])
    w = 2.0 * math.pi - BETA
    np.testing.assert_allclose(out["wrap_angle"][0], [w, 0, w, 0], atol=1e-12)
    # Free cables at theta = 0: straight from P_i to A_i = (cos rA, sin rA, h).
    for i, ang in ((1, math.pi / 3.0), (3, 4.0 * math.pi / 3.0)):
        P = np.array([0.0, 39.0, 0.0]) if i == 1 else np.array([0.0, -39.0, 0.0])
        A = np.array([math.cos(ang), math.sin(ang), H[i]])
        assert abs(out["length"][0, i] - np.linalg.norm(P - A)) < 1e-12
    # Wrapped cables: unrolled length.
    for i in (0, 2):
        assert abs(out["length"][0, i] - math.hypot(w + T39, H[i])) < 1e-11


def _first_index(mask: np.ndarray) -> int:
    idx = np.nonzero(mask)[0]
    return int(idx[0]) if idx.size else -1


def test_trajectory1_transitions_hand_derived(paper_traj1):
    theta, _, out = paper_traj1
    lam, n = out["lam"], out["n"]
    # Expected events (see the derivation at the top of this file).
    k_b = math.floor(BETA / DEG / 0.5) + 1  # first sample past 88.53 deg: 178
    assert k_b == 178
    # cable 1: lam = -1 throughout; n: 0 -> 1 at k = 178, 1 -> 2 at k = 898.
    assert np.all(lam[:, 0] == -1)
    exp_n1 = np.where(np.arange(1081) >= 178, 1, 0) + np.where(np.arange(1081) >= 898, 1, 0)
    np.testing.assert_array_equal(n[:, 0], exp_n1)
    # cable 3: +1 up to k = 542 (271.0 deg), free 543..897, -1 from 898 (449.0 deg).
    exp_l3 = np.where(np.arange(1081) <= 542, 1, np.where(np.arange(1081) <= 897, 0, -1))
    np.testing.assert_array_equal(lam[:, 2], exp_l3)
    assert np.all(n[:, 2] == 0)
    # cables 2 and 4: free up to k = 237 (118.5 deg), -1 from k = 238; n = 1 from k = 958.
    for i in (1, 3):
        exp_l = np.where(np.arange(1081) <= 237, 0, -1)
        np.testing.assert_array_equal(lam[:, i], exp_l)
        np.testing.assert_array_equal(n[:, i], np.where(np.arange(1081) >= 958, 1, 0))
    # The transition angles themselves.
    assert abs((2.0 * math.pi - BETA) / DEG - 271.46925) < 1e-4
    assert abs((2.0 * math.pi + BETA) / DEG - 448.53075) < 1e-4
    assert abs((math.pi / 6.0 + BETA) / DEG - 118.53075) < 1e-4
    assert abs(theta[_first_index(lam[:, 2] == 0)] / DEG - 271.5) < 1e-9


def test_trajectory1_wrap_angles_hand_derived(paper_traj1):
    theta, _, out = paper_traj1
    w = out["wrap_angle"]
    k = np.arange(1081)
    np.testing.assert_allclose(w[:, 0], 2.0 * math.pi - BETA + theta, rtol=0, atol=1e-11)
    w3 = np.where(
        k <= 542, 2.0 * math.pi - BETA - theta, np.where(k <= 897, 0.0, theta - TWO_PI - BETA)
    )
    np.testing.assert_allclose(w[:, 2], w3, rtol=0, atol=1e-11)
    for i in (1, 3):
        wi = np.where(k <= 237, 0.0, theta - math.pi / 6.0 - BETA)
        np.testing.assert_allclose(w[:, i], wi, rtol=0, atol=1e-11)


def test_trajectory1_final_state_540(paper_traj1):
    _, _, out = paper_traj1
    np.testing.assert_array_equal(out["lam"][-1], [-1, -1, -1, -1])
    np.testing.assert_array_equal(out["n"][-1], [2, 1, 0, 1])
    w_end = np.array([5 * math.pi - BETA, 17 * math.pi / 6 - BETA, math.pi - BETA, 0.0])
    w_end[3] = w_end[1]
    np.testing.assert_allclose(w_end, [14.16281, 7.35603, 1.59644, 7.35603], atol=1e-5)
    np.testing.assert_allclose(out["wrap_angle"][-1], w_end, rtol=0, atol=1e-11)
    l_end = [math.hypot(w_end[i] + T39, H[i]) for i in range(4)]
    np.testing.assert_allclose(out["length"][-1], l_end, rtol=1e-13)


def test_trajectory1_length_continuous(paper_traj1):
    """No jumps at transitions: |dl| <= max |J . e_z| * d theta (plus curvature slack)."""
    _, _, out = paper_traj1
    dl = np.abs(np.diff(out["length"], axis=0))
    bound = np.abs(out["jacobian"][:, :, 2]).max() * 0.5 * DEG * 1.01
    assert dl.max() <= bound


def _helix_path_length(a, p, lam, w, zB):
    """Length of helix A -> B(w, zB) plus the straight segment B -> P (in {O_i})."""
    B = np.array([a * math.cos(lam * w), a * math.sin(lam * w), zB])
    return math.hypot(a * w, zB) + float(np.linalg.norm(p - B))


def _check_shortest_and_tangent(a, p, lam, w, B):
    """First-order optimality in (w, z_B), tangency (eq. 12) and the unrolled closed form."""
    x, y, z = p
    if lam == 0:
        return
    zB = B[2]
    for dw, dz in ((1e-6, 0.0), (0.0, 1e-6)):
        lp = _helix_path_length(a, p, lam, w + dw, zB + dz)
        lm = _helix_path_length(a, p, lam, w - dw, zB - dz)
        assert abs((lp - lm) / 2e-6) < 1e-6
    tangent = np.array([-lam * a * math.sin(lam * w), lam * a * math.cos(lam * w), zB / w])
    d = p - B
    cos_angle = d @ tangent / (np.linalg.norm(d) * np.linalg.norm(tangent))
    assert abs(cos_angle - 1.0) < 1e-12
    t = math.sqrt(x * x + y * y - a * a)
    length, _ = ref.cable_geometry(a, x, y, z, lam, w)
    assert abs(length - math.hypot(a * w + t, z)) < 1e-10 * length


def test_shortest_path_and_tangency_random():
    rng = np.random.default_rng(1)
    for _ in range(500):
        a = rng.uniform(0.5, 2.0)
        rho = a * rng.uniform(1.2, 40.0)
        ang = rng.uniform(-math.pi, math.pi)
        p = np.array([rho * math.cos(ang), rho * math.sin(ang), rng.uniform(-40.0, 40.0)])
        lam = int(rng.choice([-1, 1]))
        w = ref.paper_phi(p[0], p[1], a, lam) % TWO_PI + TWO_PI * int(rng.integers(0, 3))
        if w < 1e-3:
            continue
        _, B = ref.cable_geometry(a, *p, lam, w)
        _check_shortest_and_tangent(a, p, lam, w, B)


def _length_at(a, P_i, rA_i, h_i, R, lam, n, w):
    x, y, z = ref.point_in_cable_frame(P_i, R, rA_i, h_i)
    lam, n, w = ref.step_cable(a, x, y, lam, n, w)
    return ref.cable_geometry(a, x, y, z, lam, w)[0]


def _expm_so3(v: np.ndarray) -> np.ndarray:
    """Rotation matrix ``exp(hat(v))`` (Rodrigues)."""
    th = float(np.linalg.norm(v))
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    if th < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + math.sin(th) / th * K + (1.0 - math.cos(th)) / th**2 * (K @ K)


def test_jacobian_finite_difference_trajectory2():
    """Row i of the Jacobian = d l_i / d omega (world frame, R' = hat(omega) R)."""
    a, P, rA, h, lam0, _ = ref.paper_setup()
    _, R = trajectory_2()
    w0 = ref.initial_wrap_angles(a, P, rA, h, R[0], lam0, np.zeros(4, dtype=int))
    out = ref.reference_rollout(a, P, rA, h, R, lam0, w0)
    eps = 1e-6
    for k in range(0, R.shape[0], 37):
        for i in range(4):
            lam, n, w = out["lam"][k, i], out["n"][k, i], out["wrap_angle"][k, i]
            if lam != 0 and w < 1e-3:
                continue  # too close to a transition for a central difference
            fd = np.zeros(3)
            for j in range(3):
                e = np.zeros(3)
                e[j] = eps
                lp = _length_at(a, P[i], rA[i], h[i], _expm_so3(e) @ R[k], lam, n, w)
                lm = _length_at(a, P[i], rA[i], h[i], _expm_so3(-e) @ R[k], lam, n, w)
                fd[j] = (lp - lm) / (2 * eps)
            np.testing.assert_allclose(out["jacobian"][k, i], fd, rtol=0, atol=1e-6)


def test_trajectory2_reference_sanity():
    """Trajectory 2: valid everywhere, continuous length, tangency at every wrapped sample."""
    a, P, rA, h, lam0, _ = ref.paper_setup()
    _, R = trajectory_2()
    w0 = ref.initial_wrap_angles(a, P, rA, h, R[0], lam0, np.zeros(4, dtype=int))
    out = ref.reference_rollout(a, P, rA, h, R, lam0, w0)
    assert out["valid"].all()
    np.testing.assert_array_equal(out["lam"][0], lam0)
    dl = np.abs(np.diff(out["length"], axis=0))
    assert dl.max() <= np.abs(out["jacobian"]).max() * math.sqrt(3) * 0.5 * DEG
    for k in range(0, R.shape[0], 10):
        for i in range(4):
            x, y, z = ref.point_in_cable_frame(P[i], R[k], rA[i], h[i])
            lam, w = out["lam"][k, i], out["wrap_angle"][k, i]
            if lam != 0 and w > 1e-3:
                _, B = ref.cable_geometry(a, x, y, z, lam, w)
                _check_shortest_and_tangent(a, np.array([x, y, z]), lam, w, B)


# ------------------------------ random smooth trajectories -----------------------------


@functools.cache
def random_case(seed: int):
    """A random robot, a smooth random trajectory and a consistent initial state.

    Args:
        seed: Seed of the NumPy generator.

    Returns:
        ``(a, P, rA, h, R, lam0, w0)``.
    """
    rng = np.random.default_rng(seed)
    while True:
        m = int(rng.integers(4, 7))
        a = float(rng.uniform(0.5, 2.0))
        az = rng.uniform(0.0, TWO_PI, m)
        el = rng.uniform(-0.6, 0.6, m)
        r = rng.uniform(20.0, 50.0, m)
        P = r[:, None] * np.stack(
            [np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1
        )
        rA = rng.uniform(0.0, TWO_PI, m)
        h = rng.uniform(2.0, 30.0, m)
        T = 800
        spin = rng.uniform(-0.02, 0.02)  # rad / sample about the link axis
        R = np.empty((T, 3, 3))
        R[0] = _expm_so3(np.array([*rng.uniform(-0.4, 0.4, 2), rng.uniform(-math.pi, math.pi)]))
        wb = np.zeros(3)
        for k in range(1, T):
            wb = 0.97 * wb + rng.normal(0.0, 0.002, 3)  # smooth body-rate random walk
            wb = np.clip(wb, -0.015, 0.015)
            R[k] = R[k - 1] @ _expm_so3(wb + np.array([0.0, 0.0, spin]))
        # Keep well away from the axis (rho > 3 a) and below a 0.3 rad change of the
        # in-plane angle of P_i per sample, so that sampling is never the issue.
        ok = True
        for i in range(m):
            ang_prev = None
            for k in range(T):
                x, y, _ = ref.point_in_cable_frame(P[i], R[k], rA[i], h[i])
                if math.hypot(x, y) < 3.0 * a:
                    ok = False
                ang = math.atan2(y, x)
                if ang_prev is not None:
                    if abs((ang - ang_prev + math.pi) % TWO_PI - math.pi) > 0.3:
                        ok = False
                ang_prev = ang
        if not ok:
            continue
        lam0 = np.zeros(m, dtype=int)
        n0 = rng.integers(0, 3, m)
        for i in range(m):
            x, y, _ = ref.point_in_cable_frame(P[i], R[0], rA[i], h[i])
            beta = math.acos(a / math.hypot(x, y))
            choices = [0, 1, -1] if abs(math.atan2(y, x)) <= beta else [1, -1]
            lam0[i] = int(rng.choice(choices))
        w0 = ref.initial_wrap_angles(a, P, rA, h, R[0], lam0, n0)
        frac = (w0 % TWO_PI) / TWO_PI
        if np.any((lam0 != 0) & ((frac < 1e-3) | (frac > 1 - 1e-3))):
            continue  # avoid initial states on a revolution boundary
        return a, P, rA, h, R, lam0, w0


@functools.cache
def random_reference(seed: int) -> dict[str, np.ndarray]:
    """Reference rollout of ``random_case(seed)`` (cached: shared by several tests)."""
    return ref.reference_rollout(*random_case(seed))


RANDOM_SEEDS = (11, 12, 13, 14, 15, 16)


def test_random_cases_exercise_transitions():
    """The random trajectories do reach transitions and revolution changes."""
    n_lam, n_n = 0, 0
    for seed in RANDOM_SEEDS:
        a, P, rA, h, R, lam0, w0 = random_case(seed)
        out = random_reference(seed)
        assert out["valid"].all()
        np.testing.assert_array_equal(out["lam"][0], lam0)
        np.testing.assert_allclose(out["wrap_angle"][0], w0, atol=1e-12)
        n_lam += int(np.count_nonzero(np.diff(out["lam"], axis=0)))
        n_n += int(np.count_nonzero(np.diff(out["n"], axis=0)))
        dl = np.abs(np.diff(out["length"], axis=0))
        assert dl.max() < 2.0  # continuous (per-sample motion is below 0.03 rad)
    print(f"\nrandom cases: {n_lam} direction changes, {n_n} revolution changes")
    assert n_lam >= 5 and n_n >= 5


# ------------------------------- part 2: vs the library --------------------------------

try:
    import wrapjax
except Exception:  # the library may be mid-development: part 1 still runs
    wrapjax = None
_HAS_API = wrapjax is not None and all(
    hasattr(wrapjax, name) for name in ("Robot", "initial_state", "rollout", "paper_robot")
)
needs_lib = pytest.mark.skipif(not _HAS_API, reason="wrapjax rollout API not available yet")

_MAX_ERR: dict[str, float] = {}


def _compare(tag, a, P, rA, h, R, lam0, w0, expected=None):
    """Roll out both implementations and compare them sample by sample."""
    if expected is None:
        expected = ref.reference_rollout(a, P, rA, h, R, lam0, w0)
    robot = wrapjax.Robot(a=a, P=P, rA=rA, h=h)
    state0 = wrapjax.initial_state(robot, R[0], lam0, wrap_angle=w0)
    _, out = wrapjax.rollout(robot, R, state0)
    lam = np.asarray(out.lam)
    n = np.asarray(out.n)
    bad = np.argwhere((lam != expected["lam"]) | (n != expected["n"]))
    if bad.size:
        k, i = bad[0]
        pytest.fail(
            f"{tag}: state differs first at sample {k}, cable {i}: library lam={lam[k, i]} "
            f"n={n[k, i]}, reference lam={expected['lam'][k, i]} n={expected['n'][k, i]} "
            f"({len(bad)} mismatching entries)"
        )
    if hasattr(out, "valid"):
        np.testing.assert_array_equal(np.asarray(out.valid), expected["valid"])
    line = [tag]
    for key in ("length", "wrap_angle", "leave_point", "jacobian", "direction", "pitch"):
        got = np.asarray(getattr(out, key), dtype=float)
        want = expected[key]
        assert got.shape == want.shape, (key, got.shape, want.shape)
        scale = max(1.0, float(np.abs(want).max()))
        err = np.abs(got - want)
        rel = float((err / np.maximum(np.abs(want), scale)).max())
        _MAX_ERR[key] = max(_MAX_ERR.get(key, 0.0), rel)
        line.append(f"{key}: abs {err.max():.2e} rel {rel:.2e}")
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * scale, err_msg=key)
    print("\n" + " | ".join(line))


@pytest.mark.slow
@needs_lib
def test_library_trajectory1():
    a, P, rA, h, lam0, w0 = ref.paper_setup()
    _, R = trajectory_1()
    _compare("trajectory 1", a, P, rA, h, R, lam0, w0)


@pytest.mark.slow
@needs_lib
def test_library_trajectory2():
    a, P, rA, h, lam0, _ = ref.paper_setup()
    _, R = trajectory_2()
    w0 = ref.initial_wrap_angles(a, P, rA, h, R[0], lam0, np.zeros(4, dtype=int))
    _compare("trajectory 2", a, P, rA, h, R, lam0, w0)


@pytest.mark.slow
@needs_lib
@pytest.mark.parametrize("seed", RANDOM_SEEDS)
def test_library_random(seed):
    _compare(f"random seed {seed}", *random_case(seed), expected=random_reference(seed))


@needs_lib
def test_library_paper_robot_matches_reference_setup():
    a, P, rA, h, lam0, w0 = ref.paper_setup()
    robot = wrapjax.paper_robot()
    np.testing.assert_allclose(float(np.asarray(robot.a)), a)
    np.testing.assert_allclose(np.asarray(robot.P), P, atol=1e-12)
    np.testing.assert_allclose(np.asarray(robot.rA) % TWO_PI, rA % TWO_PI, atol=1e-12)
    np.testing.assert_allclose(np.asarray(robot.h), h, atol=1e-12)
    if hasattr(wrapjax, "paper_initial_state"):
        state = wrapjax.paper_initial_state()
        np.testing.assert_array_equal(np.asarray(state.lam), lam0)
        np.testing.assert_allclose(np.asarray(state.w), w0, atol=1e-9)
        np.testing.assert_array_equal(np.asarray(state.n), [0, 0, 0, 0])
