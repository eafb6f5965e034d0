"""Cable-cable interference (issue 11 item 2): hand-built cases with known answers for (a)
straight-straight, (b) helix-helix on the surface and self-overlap, (c) straight-helix; an
independent NumPy/SciPy brute force (dense sampling of both paths); symmetry, relabelling,
rotation invariance, vmap == loop; finiteness at the limits; input errors.

Scenes are built from the helices they should contain: for cable i with direction lam, wrap
angle w, pitch b and straight length ell, the leave point in {O_i} is
B = (a cos(lam w), a sin(lam w), b w), the straight segment continues the helix's tangent
(-a lam sin(lam w), a lam cos(lam w), b) / sqrt(a^2 + b^2), and P_i = B + ell u (model.md
section 2), so the expected helices are known from the construction, not from the code.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

import wrapjax as wj
from wrapjax._src.rollout import RolloutOutput
from wrapjax._src.statics import interference as itf
from wrapjax._src.statics.interference import (
    CableInterference,
    cable_interference,
    cables_clear_mask,
    interference_from_kinematics,
)

EYE = np.eye(3)


# ---------------------------------------------------------------------------------------------
# Scene construction (from the maths of the model, not from the code under test).


def _rz(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def wrapped_base_point(a, rA, h, lam, w, b, ell):
    """Link-frame base point of a cable whose helix is (lam, w, b) and straight length ell."""
    n = math.hypot(a, b)
    B = np.array([a * math.cos(lam * w), a * math.sin(lam * w), b * w])
    u = np.array([-a * lam * math.sin(lam * w), a * lam * math.cos(lam * w), b]) / n
    return _rz(rA) @ (B + ell * u) + np.array([0.0, 0.0, h])


def scene(a, cables, R=EYE):
    """Robot (base points rotated by R so the link pose is R) and state from cable specs.

    Each spec is ("wrap", rA, h, lam, w, b, ell) or ("free", rA, h, P_link).
    """
    P, rA, h, lam, w = [], [], [], [], []
    for c in cables:
        if c[0] == "wrap":
            _, rA_i, h_i, lam_i, w_i, b_i, ell = c
            P.append(wrapped_base_point(a, rA_i, h_i, lam_i, w_i, b_i, ell))
            lam.append(lam_i)
            w.append(w_i)
        else:
            _, rA_i, h_i, P_link = c
            P.append(np.asarray(P_link, float))
            lam.append(0)
            w.append(0.0)
        rA.append(rA_i)
        h.append(h_i)
    P = np.asarray(P) @ np.asarray(R).T
    robot = wj.Robot(a=a, P=P, rA=rA, h=h)
    m = len(cables)
    n = np.floor(np.asarray(w) / (2 * math.pi)).astype(np.int32)
    state = wj.WrapState(
        jnp.asarray(lam, jnp.int32), jnp.asarray(n), jnp.asarray(w, float), jnp.ones(m, bool)
    )
    return robot, state


def random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def random_scene(rng, near: bool, m: int = 4):
    """A random robot, pose and wrap state (lam in {-1, 0, 1}, up to 1.5 turns)."""
    a = rng.uniform(0.6, 1.6)
    if near:  # attachments crowded together: helices cross, segments pass close
        rA = rng.uniform(0.0, 1.0, m)
        h = rng.uniform(10.0, 11.0 + a, m)
    else:
        rA = rng.uniform(0.0, 2 * math.pi, m)
        h = rng.uniform(5.0, 25.0, m)
    cables = []
    for i in range(m):
        kind = rng.integers(0, 3)
        if kind == 0:
            dirn = rng.normal(size=3)
            dirn[:2] += 2.0 * np.array([math.cos(rA[i]), math.sin(rA[i])])
            P_link = np.array([a * math.cos(rA[i]), a * math.sin(rA[i]), h[i]]) + rng.uniform(
                10, 30
            ) * dirn / np.linalg.norm(dirn)
            cables.append(("free", rA[i], h[i], P_link))
        else:
            lam = 1 if kind == 1 else -1
            w = rng.uniform(0.05, 3 * math.pi)
            b = rng.uniform(-0.6, 0.6) * a
            cables.append(("wrap", rA[i], h[i], lam, w, b, rng.uniform(5.0, 30.0)))
    R = random_rotation(rng)
    robot, state = scene(a, cables, R)
    return robot, state, R


# ---------------------------------------------------------------------------------------------
# Independent reference: dense sampling of both centre lines (SciPy k-d trees).


def paths_numpy(robot, state, R, n_seg=4001, n_hel=2001):
    """Per cable: straight-segment samples (3D), helix samples (3D) and helix (s, z), spacings.

    The helix of cable i is (a cos(rA + lam r), a sin(rA + lam r), h + b r), r in [0, w], in
    the link frame, with b from the construction: b = z / (w + t / a) (model.md section 2,
    recomputed here from P in the link frame, not taken from the library)."""
    a = float(robot.a)
    P = np.asarray(robot.P)
    out = []
    for i in range(P.shape[0]):
        lam, w = int(state.lam[i]), float(state.w[i])
        rA, h = float(robot.rA[i]), float(robot.h[i])
        p = _rz(rA).T @ (R.T @ P[i] - np.array([0, 0, h]))
        rho = math.hypot(p[0], p[1])
        t = math.sqrt(rho * rho - a * a)
        b = p[2] / (w + t / a) if lam != 0 else 0.0
        r = np.linspace(0.0, w, n_hel)
        ang = rA + lam * r
        hel_link = np.stack([a * np.cos(ang), a * np.sin(ang), h + b * r], axis=1)
        hel = hel_link @ R.T
        B = hel[-1]
        tau = np.linspace(0.0, 1.0, n_seg)[:, None]
        seg = B + tau * (P[i] - B)
        sz = np.stack([np.mod(a * ang, 2 * math.pi * a), h + b * r], axis=1)
        out.append(
            dict(
                seg=seg,
                hel=hel,
                sz=sz,
                h_seg=np.linalg.norm(P[i] - B) / (n_seg - 1),
                h_hel=math.hypot(a, b) * w / (n_hel - 1),
                b=b,
                B=B,
            )
        )
    return out


def min_dist(X, Y):
    return float(cKDTree(Y).query(X, k=1)[0].min())


def min_geodesic(X, Y, period):
    """Minimum distance on the strip (s mod period, z) between two sets of (s, z) samples."""
    z0 = min(X[:, 1].min(), Y[:, 1].min())
    Z = 4.0 * (max(X[:, 1].max(), Y[:, 1].max()) - z0) + 1.0
    shift = np.array([0.0, -z0])
    tree = cKDTree(np.mod(Y + shift, [period, Z]), boxsize=[period, Z])
    return float(tree.query(np.mod(X + shift, [period, Z]), k=1)[0].min())


# ---------------------------------------------------------------------------------------------
# Primitive distances against answers known by hand.


def _seg(p0, p1):
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    return jnp.asarray(p0), jnp.asarray(p1 - p0)


@pytest.mark.parametrize(
    "s1, s2, expected",
    [
        (((0, 0, 0), (1, 0, 0)), ((0.5, -1, 0.3), (0.5, 1, 0.3)), 0.3),  # skew, crossing
        (((0, 0, 0), (1, 0, 0)), ((2, -1, 0.3), (2, 1, 0.3)), math.hypot(1.0, 0.3)),  # past end
        (((0, 0, 0), (4, 0, 0)), ((1, 0.25, 0), (3, 0.25, 0)), 0.25),  # parallel, overlapping
        (((0, 0, 0), (1, 0, 0)), ((3, 0, 1), (5, 0, 1)), math.hypot(2.0, 1.0)),  # parallel apart
        (((0, 0, 0), (1, 0, 0)), ((-1, 0, 0), (-3, 0, 0)), 1.0),  # collinear, apart
        (((0, 0, 0), (0, 0, 0)), ((0.5, 2, 0), (0.5, 2, 0)), math.hypot(0.5, 2.0)),  # points
        (((0, 0, 0), (2, 0, 0)), ((1, -1, 1), (1, -1, 1)), math.sqrt(2.0)),  # point - segment
        (((0, 0, 0), (10, 0, 0)), ((0, -1e-9, 0), (10, 1e-9, 0)), 0.0),  # nearly parallel cross
    ],
)
def test_segment_distance_known(s1, s2, expected):
    p, d = _seg(*s1)
    q, e = _seg(*s2)
    assert float(itf._segment_distance(p, d, q, e)) == pytest.approx(expected, abs=1e-12)
    assert float(itf._segment_distance(q, e, p, d)) == pytest.approx(expected, abs=1e-12)


def test_segment_distance_symmetric_and_against_sampling():
    rng = np.random.default_rng(1)
    p, d, q, e = (rng.normal(size=(200, 3)) for _ in range(4))
    e[:50] = 1e-7 * rng.normal(size=(50, 3)) + 0.7 * d[:50]  # near-parallel pairs
    D = np.asarray(itf._segment_distance(*map(jnp.asarray, (p, d, q, e))))
    D2 = np.asarray(itf._segment_distance(*map(jnp.asarray, (q, e, p, d))))
    np.testing.assert_allclose(D, D2, rtol=0, atol=1e-12)
    s = np.linspace(0.0, 1.0, 1001)
    for k in range(0, 200, 7):
        X = p[k] + s[:, None] * d[k]
        Y = q[k] + s[:, None] * e[k]
        ref = min_dist(X, Y)
        bound = 0.5 * (np.linalg.norm(d[k]) + np.linalg.norm(e[k])) / 1000
        assert ref - bound - 1e-12 <= D[k] <= ref + 1e-12


@pytest.mark.slow
def test_surface_distance_periodic_images_many_turns():
    """Two long parallel-ish unrolled segments several periods apart along s: the lattice
    choice finds the nearest image (brute force over images k = -20..20)."""
    rng = np.random.default_rng(2)
    period = 2 * math.pi * 1.3
    for _ in range(15):
        p1, p2 = rng.normal(size=2) * [20, 3], rng.normal(size=2) * [20, 3]
        e1, e2 = rng.normal(size=2) * [30, 2], rng.normal(size=2) * [30, 2]
        got = float(itf._surface_distance(*map(jnp.asarray, (p1, e1, p2, e2)), period))
        s = np.linspace(0, 1, 3001)[:, None]
        X, Y = p1 + s * e1, p2 + s * e2
        ref = min(min_dist(X, Y + [k * period, 0.0]) for k in range(-20, 21))
        bound = 0.5 * (np.linalg.norm(e1) + np.linalg.norm(e2)) / 3000
        assert ref - bound - 1e-12 <= got <= ref + 1e-12


# ---------------------------------------------------------------------------------------------
# (a) straight - straight, hand-built robots.


def test_parallel_straight_cables_at_exactly_one_diameter():
    d = 0.25
    robot, state = scene(
        1.0, [("free", 0.0, 10.0, (40.0, 0.0, 10.0)), ("free", 0.0, 10.0 + d, (40.0, 0.0, 10.25))]
    )
    ci = cable_interference(robot, EYE, state, d)
    assert abs(float(ci.clearance[0, 1])) <= 1e-12
    assert abs(float(ci.clearance_straight[0, 1])) <= 1e-12
    assert not bool(ci.pairs[0, 1]) and bool(ci.clear)
    over = cable_interference(robot, EYE, state, d * (1 + 1e-9))
    assert bool(over.pairs[0, 1]) and bool(over.pairs[1, 0]) and not bool(over.clear)


def test_parallel_straight_cables_side_by_side():
    """Two parallel horizontal cables along x from A_1 = (1, 0, 10), A_2 = (cos t, sin t, 10):
    the lines are sin t apart; the attachments are t apart along the surface (> sin t)."""
    t = 0.3
    A2 = np.array([math.cos(t), math.sin(t), 10.0])
    robot, state = scene(
        1.0,
        [("free", 0.0, 10.0, (40.0, 0.0, 10.0)), ("free", t, 10.0, A2 + [39.0, 0.0, 0.0])],
    )
    d = math.sin(t)
    ci = cable_interference(robot, EYE, state, d)
    assert abs(float(ci.clearance_straight[0, 1])) <= 1e-12
    assert abs(float(ci.clearance[0, 1])) <= 1e-12
    assert float(ci.clearance_surface[0, 1]) == pytest.approx(t - d, abs=1e-12)


@pytest.mark.parametrize("gap", [0.2, 0.1, 0.05])
def test_skew_straight_cables_crossing_known_gap(gap):
    """Mirror-image cables from (cos t, +-sin t) to (40, -+10) in the planes z = 10 and
    z = 10 + gap: their plan views cross on y = 0, so the distance is exactly the gap."""
    t, d = 0.3, 0.1
    robot, state = scene(
        1.0,
        [
            ("free", t, 10.0, (40.0, -10.0, 10.0)),
            ("free", -t, 10.0 + gap, (40.0, 10.0, 10.0 + gap)),
        ],
    )
    ci = cable_interference(robot, EYE, state, d)
    assert float(ci.clearance_straight[0, 1]) == pytest.approx(gap - d, abs=1e-12)
    assert float(ci.clearance[0, 1]) == pytest.approx(gap - d, abs=1e-12)
    if abs(gap - d) > 1e-9:  # at tangency the sign is that of a rounding error (10 + gap)
        assert bool(ci.pairs[0, 1]) == (gap < d)


# ---------------------------------------------------------------------------------------------
# (b) helix - helix on the surface and self-overlap.


@pytest.mark.parametrize("b", [0.0, 0.3, -0.45])
def test_tangent_helices_one_diameter_apart(b):
    """Two equal helices, the second raised by dz = d sqrt(a^2 + b^2) / a: in the unrolled
    plane they are parallel lines d apart (perpendicular), and so are their straight
    continuations in 3D (|e_z x u| dz = d)."""
    a, d = 1.2, 0.2
    dz = d * math.hypot(a, b) / a
    cab = [("wrap", 0.4, 10.0, 1, 2.0, b, 15.0), ("wrap", 0.4, 10.0 + dz, 1, 2.0, b, 15.0)]
    robot, state = scene(a, cab)
    ci = cable_interference(robot, EYE, state, d)
    assert abs(float(ci.clearance_surface[0, 1])) <= 1e-12
    assert abs(float(ci.clearance_straight[0, 1])) <= 1e-12
    # (c) measures 3D chords: never above the geodesic d here, and within the chord/geodesic
    # bound d^3 / (24 a^2) of it.
    assert -(d**3) / (24 * a * a) - 1e-12 <= float(ci.clearance_cross[0, 1]) <= 1e-12
    if b == 0.0:
        assert abs(float(ci.clearance[0, 1])) <= 1e-12
        thinner = cable_interference(robot, EYE, state, d * (1 - 1e-9))
        assert not bool(thinner.pairs[0, 1]) and bool(thinner.clear)
    closer = scene(a, [cab[0], ("wrap", 0.4, 10.0 + dz * (1 - 1e-9), 1, 2.0, b, 15.0)])
    assert bool(cable_interference(*closer[:1], EYE, closer[1], d).pairs[0, 1])


@pytest.mark.parametrize("a", [1.0, 1.5])
@pytest.mark.parametrize("offset", [0.0, -math.pi / 2, 2.0])
def test_crossing_helices_known_crossing_point(a, offset):
    """Helix 1 from angle c (c = offset), lam = +1, w = pi; helix 2 from angle c + pi,
    lam = -1, pitch b both: unrolled, z = 10 + b/a (s - a c) and z = 10 + b/a (a (c + pi) - s)
    cross at s = a (c + pi/2), z = 10 + b pi / 2 (offset -pi/2 puts it on the seam s = 0).
    Cut helix 2 short of it (w_2 = pi/2 - eps) and its end is 2 b eps / sqrt(1 + b^2/a^2)
    from helix 1; just past it (pi/2 + eps) they cross."""
    b, d, eps = 0.5, 0.1, 0.01
    c = offset

    def pair(w2):
        return scene(
            a,
            [("wrap", c, 10.0, 1, math.pi, b, 20.0), ("wrap", c + math.pi, 10.0, -1, w2, b, 20.0)],
        )

    ci = cable_interference(*pair(math.pi)[:1], EYE, pair(math.pi)[1], d)
    assert float(ci.clearance_surface[0, 1]) == pytest.approx(-d, abs=1e-12)
    assert bool(ci.pairs[0, 1])
    r, s = pair(math.pi / 2 - eps)
    short = cable_interference(r, EYE, s, d)
    expected = 2 * b * eps / math.sqrt(1 + (b / a) ** 2)
    assert float(short.clearance_surface[0, 1]) == pytest.approx(expected - d, abs=1e-12)
    r, s = pair(math.pi / 2 + eps)
    assert float(cable_interference(r, EYE, s, d).clearance_surface[0, 1]) == pytest.approx(
        -d, abs=1e-12
    )


def test_crossing_helices_on_later_turns():
    """Helix 1 makes 1.5 turns (w = 3 pi) and helix 2 starts half a turn round: they cross on
    helix 1's second turn (found through the periodic images, not the first one)."""
    a, b, d = 1.0, 0.4, 0.1
    # Helix 1: z = 10 + b r, angle r. Helix 2: angle pi - r', z = 10 + 2 pi b + b r'
    # (lam = -1, starting at z_0 = 10 + 2 pi b); r = 2 pi + pi/2 on helix 1 (angle pi/2 mod
    # 2 pi, z = 10 + 2.5 pi b) meets r' = pi/2 on helix 2 (angle pi/2, z = 10 + 2.5 pi b).
    robot, state = scene(
        a,
        [
            ("wrap", 0.0, 10.0, 1, 3 * math.pi, b, 20.0),
            ("wrap", math.pi, 10.0 + 2 * math.pi * b, -1, math.pi, b, 20.0),
        ],
    )
    ci = cable_interference(robot, EYE, state, d)
    assert float(ci.clearance_surface[0, 1]) == pytest.approx(-d, abs=1e-12)


def test_self_overlap_pitch_per_turn():
    """Successive turns are 2 pi a |b| / sqrt(a^2 + b^2) apart on the surface."""
    a, d = 1.3, 0.2
    b_touch = d * a / math.sqrt((2 * math.pi * a) ** 2 - d * d)  # exactly one diameter
    b_axial = d / (2 * math.pi)  # axial pitch per turn = d: the turns overlap slightly

    def self_clear(b, w, lam=1):
        r, s = scene(a, [("wrap", 0.0, 10.0, lam, w, b, 20.0), ("free", 3.0, 20.0, (-30, 5, 20))])
        ci = cable_interference(r, EYE, s, d)
        return float(ci.self_clearance[0]), bool(ci.self_overlap[0]), ci

    c, o, ci = self_clear(b_touch, 3 * math.pi)
    assert abs(c) <= 1e-12  # tangency: the sign of c is that of a rounding error
    assert not self_clear(b_touch * (1 + 1e-9), 3 * math.pi)[1]
    assert math.isinf(float(ci.self_clearance[1])) and not bool(ci.self_overlap[1])
    c, o, _ = self_clear(-b_touch, 3 * math.pi, lam=-1)
    assert abs(c) <= 1e-12
    c, o, _ = self_clear(b_touch * (1 - 1e-9), 3 * math.pi)
    assert o
    c, o, _ = self_clear(b_axial, 2.5 * math.pi)
    assert c == pytest.approx(d * (a / math.hypot(a, b_axial) - 1.0), abs=1e-12) and c < 0 and o
    # Less than a turn: the nearest images are the leave point and the start one turn away.
    w = 2 * math.pi - 0.05
    c, o, _ = self_clear(b_axial, w)
    expected = math.hypot(a * (2 * math.pi - w), b_axial * w) - d
    assert c == pytest.approx(expected, abs=1e-12) and not o
    c, o, _ = self_clear(b_axial, math.pi)
    assert c > 1.0 and not o


# ---------------------------------------------------------------------------------------------
# (c) straight segment - helix.


def test_cross_segment_over_helix_interior():
    """Helix 1 is a horizontal arc (b = 0) at z = 10 over angles [-0.5, 0.5]; cable 2 is free,
    attached at A_2 = (a, 0, 10 + g) and leaving it (nearly) tangentially: the nearest pair is
    A_2 and the arc's midpoint r = 0.5, an interior sample the refinement has to find."""
    a, g, d = 1.0, 0.15, 0.1
    robot, state = scene(
        a, [("wrap", -0.5, 10.0, 1, 1.0, 0.0, 20.0), ("free", 0.0, 10.0 + g, (1.5, 30.0, 10.15))]
    )
    ci = cable_interference(robot, EYE, state, d, cross_samples=64)
    assert float(ci.clearance_cross[0, 1]) == pytest.approx(g - d, abs=1e-12)
    assert float(ci.clearance_cross[1, 0]) == pytest.approx(g - d, abs=1e-12)


def test_cross_segment_past_helix_start():
    """Cable 2 tangent along x = a (from A_2 = (a, 0, 10 + g) towards +y), helix 1 an arc at
    z = 10 from angle theta_1 = 0.3: the nearest pair is the arc's start and the segment point
    (a, a sin theta_1, 10 + g), at sqrt(a^2 (1 - cos theta_1)^2 + g^2)."""
    a, g, d, t1 = 1.0, 0.05, 0.1, 0.3
    robot, state = scene(
        a, [("wrap", t1, 10.0, 1, 1.5, 0.0, 20.0), ("free", 0.0, 10.0 + g, (a, 30.0, 10.0 + g))]
    )
    ci = cable_interference(robot, EYE, state, d)
    expected = math.hypot(a * (1 - math.cos(t1)), g) - d
    assert float(ci.clearance_cross[0, 1]) == pytest.approx(expected, abs=1e-12)
    assert float(ci.clearance[0, 1]) == pytest.approx(expected, abs=1e-12)
    # Along the surface A_2 is farther from the arc: sqrt((a theta_1)^2 + g^2).
    assert float(ci.clearance_surface[0, 1]) == pytest.approx(math.hypot(a * t1, g) - d, abs=1e-12)


def test_cross_segment_cutting_through_helix():
    """A free cable whose straight segment goes through the link (an invalid path) from
    (a, 0, 10) to (-40, 0, 10) cuts helix 1 (an arc at z = 10 over angles [2, 4]) at (-a, 0)."""
    robot, state = scene(
        1.0, [("wrap", 2.0, 10.0, 1, 2.0, 0.0, 20.0), ("free", 0.0, 10.0, (-40.0, 0.0, 10.0))]
    )
    ci = cable_interference(robot, EYE, state, 0.1)
    assert float(ci.clearance_cross[0, 1]) == pytest.approx(-0.1, abs=1e-12)
    assert bool(ci.pairs[0, 1]) and not bool(ci.clear)


# ---------------------------------------------------------------------------------------------
# Against the brute force, random robots and poses.


@pytest.mark.parametrize("seed", range(6))
def test_against_brute_force(seed):
    rng = np.random.default_rng(100 + seed)
    robot, state, R = random_scene(rng, near=seed % 2 == 0)
    d = 0.2
    ci = cable_interference(robot, R, state, d)
    paths = paths_numpy(robot, state, R)
    a = float(robot.a)
    out = wj.pose_kinematics(robot, R, state.lam, state.w)
    m = robot.P.shape[0]
    for i in range(m):
        # The helices we sample end at the library's leave points, with its pitch.
        np.testing.assert_allclose(paths[i]["B"], np.asarray(out.leave_point[i]), atol=1e-9)
        assert paths[i]["b"] == pytest.approx(float(out.pitch[i]), abs=1e-12)
        for j in range(i + 1, m):
            pi, pj = paths[i], paths[j]
            # (a): exact closed form vs sampled minimum.
            ref = min_dist(pi["seg"], pj["seg"])
            bound = 0.5 * (pi["h_seg"] + pj["h_seg"]) + 1e-9
            got = float(ci.clearance_straight[i, j]) + d
            assert ref - bound <= got <= ref + 1e-9, (i, j, got, ref)
            # (b): geodesic on the surface.
            ref = min_geodesic(pi["sz"], pj["sz"], 2 * math.pi * a)
            bound = 0.5 * (pi["h_hel"] + pj["h_hel"]) + 1e-9
            got = float(ci.clearance_surface[i, j]) + d
            assert ref - bound <= got <= ref + 1e-9, (i, j, got, ref)
            # ... and the chord bound: a pair at chord c = |(2a sin(dtheta/2), dz)| is at
            # geodesic |(a dtheta, dz)|, so c* <= g* <= sqrt(c*^2 + (a t)^2 - 4a^2 sin^2(t/2))
            # with t = 2 asin(min(1, c*/2a)) (c* the 3D minimum).
            chord = min_dist(pi["hel"], pj["hel"])
            th = 2 * math.asin(min(1.0, chord / (2 * a)))
            upper = math.sqrt(chord**2 + (a * th) ** 2 - (2 * a * math.sin(th / 2)) ** 2)
            assert chord - bound <= got <= upper + bound
            # (c): either way round; never below the true minimum, above it by < cross_tol.
            ref = min(min_dist(pi["seg"], pj["hel"]), min_dist(pj["seg"], pi["hel"]))
            bound = 0.5 * max(pi["h_seg"] + pj["h_hel"], pj["h_seg"] + pi["h_hel"]) + 1e-9
            got = float(ci.clearance_cross[i, j]) + d
            assert ref - bound <= got <= ref + float(ci.cross_tol[i, j]) + 1e-9, (i, j)
            # In practice the refinement reaches the sampled minimum.
            assert got <= ref + 1e-6, (i, j, got, ref)
    # Self-overlap: the helix against itself one period further (unrolled, brute force).
    for i in range(m):
        if int(state.lam[i]) == 0:
            assert math.isinf(float(ci.self_clearance[i]))
            continue
        sz = np.stack(
            [
                a * int(state.lam[i]) * np.linspace(0, 1, 2001),
                paths[i]["b"] * np.linspace(0, 1, 2001),
            ],
            1,
        ) * float(state.w[i])
        ref = min_dist(sz + [2 * math.pi * a, 0.0], sz)
        got = float(ci.self_clearance[i]) + d
        assert ref - paths[i]["h_hel"] - 1e-9 <= got <= ref + 1e-9


# ---------------------------------------------------------------------------------------------
# Properties: symmetry, relabelling, rotation invariance, batching.


def _perm_scene(robot, state, perm):
    r = wj.Robot(
        a=robot.a,
        P=np.asarray(robot.P)[perm],
        rA=np.asarray(robot.rA)[perm],
        h=np.asarray(robot.h)[perm],
    )
    s = jax.tree_util.tree_map(lambda x: jnp.asarray(x)[perm], state)
    return r, s


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 10_000), near=st.booleans())
def test_symmetry_relabelling_and_rotation_invariance(seed, near):
    rng = np.random.default_rng(seed)
    robot, state, R = random_scene(rng, near)
    d = rng.uniform(0.05, 0.5)
    ci = cable_interference(robot, R, state, d)
    for f in ("clearance", "clearance_straight", "clearance_surface", "clearance_cross"):
        M = np.asarray(getattr(ci, f))
        np.testing.assert_array_equal(M, M.T)
        assert np.all(np.isinf(np.diag(M))) and np.all(np.isfinite(M[~np.eye(4, dtype=bool)]))
    np.testing.assert_array_equal(np.asarray(ci.pairs), np.asarray(ci.pairs).T)
    # Relabelling the cables permutes the answers (each pair computed afresh).
    perm = rng.permutation(4)
    cp = cable_interference(
        *_perm_scene(robot, state, perm)[:1], R, _perm_scene(robot, state, perm)[1], d
    )
    np.testing.assert_allclose(
        np.asarray(cp.clearance), np.asarray(ci.clearance)[np.ix_(perm, perm)], atol=1e-12
    )
    np.testing.assert_allclose(np.asarray(cp.self_clearance), np.asarray(ci.self_clearance)[perm])
    # Rotating the whole scene (base points and link) changes nothing.
    Q = random_rotation(rng)
    rq = wj.Robot(a=robot.a, P=np.asarray(robot.P) @ Q.T, rA=robot.rA, h=robot.h)
    cq = cable_interference(rq, Q @ R, state, d)
    np.testing.assert_allclose(np.asarray(cq.clearance), np.asarray(ci.clearance), atol=1e-9)
    np.testing.assert_allclose(
        np.asarray(cq.self_clearance), np.asarray(ci.self_clearance), atol=1e-9
    )
    np.testing.assert_array_equal(np.asarray(cq.pairs), np.asarray(ci.pairs))


@pytest.mark.slow
def test_vmap_equals_loop_and_batched_inputs():
    rng = np.random.default_rng(7)
    robot, state, _ = random_scene(rng, near=True)
    R = np.stack([random_rotation(rng) for _ in range(5)])
    lam = np.tile(np.asarray(state.lam), (5, 1))
    w = np.asarray(state.w)[None] * rng.uniform(0.5, 1.5, (5, 1))
    batch_state = wj.WrapState(
        jnp.asarray(lam), jnp.zeros_like(lam), jnp.asarray(w), jnp.ones(lam.shape, bool)
    )
    cb = cable_interference(robot, R, batch_state, 0.3)
    assert cb.clearance.shape == (5, 4, 4) and cb.clear.shape == (5,)
    for t in range(5):
        st_t = jax.tree_util.tree_map(lambda x, t=t: x[t], batch_state)
        c1 = cable_interference(robot, R[t], st_t, 0.3)
        for f in CableInterference._fields:
            np.testing.assert_allclose(
                np.asarray(getattr(cb, f)[t]), np.asarray(getattr(c1, f)), atol=1e-12, err_msg=f
            )
    # One state for every pose; a (T, m) RolloutOutput through the low-level entry point.
    cs = cable_interference(robot, R, state, 0.3)
    out = jax.vmap(lambda R_: wj.pose_kinematics(robot, R_, state.lam, state.w))(jnp.asarray(R))
    ck = interference_from_kinematics(out, robot, R, 0.3)
    np.testing.assert_allclose(np.asarray(cs.clearance), np.asarray(ck.clearance), atol=1e-12)
    # Under jit and an outer vmap (a traced diameter is accepted).
    f = jax.jit(
        jax.vmap(
            lambda R_, d_: interference_from_kinematics(
                jax.tree_util.tree_map(
                    lambda x: x[None], wj.pose_kinematics(robot, R_, state.lam, state.w)
                ),
                robot,
                R_[None],
                d_,
            ).clearance[0]
        )
    )
    np.testing.assert_allclose(
        np.asarray(f(jnp.asarray(R), jnp.full(5, 0.3))), np.asarray(cs.clearance), atol=1e-12
    )
    mask = cables_clear_mask(robot, R, lam, w, 0.3)
    np.testing.assert_array_equal(np.asarray(mask), np.asarray(cb.clear))


def test_per_cable_diameters_threshold_is_the_mean():
    d = np.array([0.1, 0.3])
    robot, state = scene(
        1.0, [("free", 0.0, 10.0, (40.0, 0.0, 10.0)), ("free", 0.0, 10.2, (40.0, 0.0, 10.2))]
    )
    ci = cable_interference(robot, EYE, state, d)
    assert abs(float(ci.clearance[0, 1])) <= 1e-12  # 0.2 apart, threshold (0.1 + 0.3) / 2


# ---------------------------------------------------------------------------------------------
# Limits: nothing NaN; gradients finite.


@pytest.mark.slow
def test_finite_at_the_limits_and_gradients():
    # All free, w = 0 wrapped cables, exactly parallel segments, coincident attachments.
    a = 1.0
    B = jnp.array([[1.0, 0.0, 10.0], [1.0, 0.0, 10.0], [0.0, 1.0, 10.0], [1.0, 0.0, 12.0]])
    P = np.array([[40.0, 0.0, 10.0], [40.0, 0.0, 10.0], [0.0, 40.0, 10.0], [40.0, 0.0, 12.0]])
    robot = wj.Robot(a=a, P=P, rA=[0.0, 0.0, math.pi / 2, 0.0], h=[10.0, 10.0, 10.0, 12.0])
    u = (P - B) / np.linalg.norm(P - B, axis=1, keepdims=True)
    zeros = jnp.zeros(4)
    out = RolloutOutput(
        length=jnp.linalg.norm(P - B, axis=1),
        wrap_angle=zeros,
        lam=jnp.array([0, 1, -1, 0]),
        n=jnp.zeros(4, jnp.int32),
        leave_point=B,
        direction=jnp.asarray(u),
        pitch=zeros,
        jacobian=jnp.zeros((4, 3)),
        valid=jnp.ones(4, bool),
    )
    ci = interference_from_kinematics(out, robot, EYE, 0.1)
    off = ~np.eye(4, dtype=bool)
    for f in CableInterference._fields:
        v = np.asarray(getattr(ci, f))
        assert not np.any(np.isnan(v)), f
    assert np.all(np.isfinite(np.asarray(ci.clearance)[off]))
    assert float(ci.clearance[0, 1]) == pytest.approx(-0.1, abs=1e-12)  # coincident cables
    assert float(ci.clearance[0, 3]) == pytest.approx(2.0 - 0.1, abs=1e-12)

    def loss(B_, P_):
        r = jax.tree_util.tree_unflatten(
            jax.tree_util.tree_structure(robot), [robot.a, P_, robot.rA, robot.h]
        )
        c = interference_from_kinematics(out._replace(leave_point=B_), r, EYE, 0.1).clearance
        return jnp.sum(jnp.where(off, c, 0.0))

    gB, gP = jax.grad(loss, argnums=(0, 1))(B, jnp.asarray(P))
    assert np.all(np.isfinite(np.asarray(gB))) and np.all(np.isfinite(np.asarray(gP)))


@pytest.mark.slow
def test_float32():
    robot, state = scene(
        1.0, [("free", 0.0, 10.0, (40.0, 0.0, 10.0)), ("wrap", 1.0, 12.0, 1, 2.0, 0.3, 20.0)]
    )
    r32 = wj.Robot(a=1.0, P=robot.P, rA=robot.rA, h=robot.h, dtype=jnp.float32)
    c32 = cable_interference(r32, EYE, state, 0.2)
    c64 = cable_interference(robot, EYE, state, 0.2)
    assert c32.clearance.dtype == jnp.float32
    np.testing.assert_allclose(np.asarray(c32.clearance), np.asarray(c64.clearance), atol=1e-4)


# ---------------------------------------------------------------------------------------------
# Bad input.


def test_errors_name_the_problem():
    assert wj.cable_interference is cable_interference  # public names
    assert wj.interference_from_kinematics is interference_from_kinematics
    assert wj.CableInterference is CableInterference and wj.cables_clear_mask is cables_clear_mask
    robot, state = wj.paper_robot(), wj.paper_initial_state()
    with pytest.raises(ValueError, match="cable_diameter: not given"):
        cable_interference(robot, EYE, state)
    for bad, msg in (
        (-0.1, "finite diameter > 0"),
        (float("nan"), "finite"),
        ([0.1, 0.2], "shape"),
    ):
        with pytest.raises(ValueError, match="cable_diameter") as err:
            cable_interference(robot, EYE, state, bad)
        assert msg in str(err.value)
    with pytest.raises(ValueError, match=r"cable_diameter \(cable 3\)"):
        cable_interference(robot, EYE, state, [0.1, 0.1, 0.0, 0.1])
    with pytest.raises(ValueError, match="cross_samples"):
        cable_interference(robot, EYE, state, 0.1, cross_samples=2)
    with pytest.raises(ValueError, match="R: expected shape"):
        cable_interference(robot, np.eye(2), state, 0.1)
    with pytest.raises(TypeError, match="state"):
        cable_interference(robot, EYE, (1, 2), 0.1)
    # The robot's own cable_diameter is used when none is given.
    object.__setattr__(robot, "cable_diameter", 0.2)
    ci = cable_interference(robot, EYE, state)
    ref = cable_interference(wj.paper_robot(), EYE, state, 0.2)
    np.testing.assert_array_equal(np.asarray(ci.clearance), np.asarray(ref.clearance))
