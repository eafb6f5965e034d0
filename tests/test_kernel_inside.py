"""MuJoCo's inside wrapping (kernels/inside.py): a sidesite inside the wrap surface.

References: MuJoCo 4.0.1 itself (mj_tendon on small MJCF models built here: ten_length,
ten_J, the contact point in wrap_xpos), and a plain NumPy brute force written from the
geometry: the tendon touches the circle (cylinder cross-section; for the sphere, the sphere
itself) where both end points are outside and the straight segment does not cut it, at the point
of the surface that minimises the path length (a dense scan then golden-section refinement of
the circle angle; on the cylinder the best height for each angle is the unrolled straight line;
on the sphere a 2-parameter search over the whole surface, independent of the plane argument).
"""

import math
import os
import types

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
import scipy.optimize

import wrapjax as wj
from wrapjax._src.io.mjcf_write import save_mjcf
from wrapjax._src.kernels import inside as ins
from wrapjax._src.kernels.surface import initial_state
from wrapjax._src.tendon.paths import tendon_kinematics, wrap_geometry
from wrapjax._src.tendon.rollout import tendon_rollout, tendon_state


def _jitted(ns):
    return types.SimpleNamespace(
        memoryless_state=jax.jit(ns.memoryless_state),
        transition=jax.jit(ns.transition),
        path=jax.jit(ns.path),
    )


CYL = _jitted(ins.INSIDE_KERNELS["cylinder_inside"])
SPH = _jitted(ins.INSIDE_KERNELS["sphere_inside"])
R = 0.5

# --------------------------------------------------------------------------- NumPy reference


def _golden(f, lo, hi, iters=80):
    """Vectorised golden-section minimisation of f on [lo, hi] (arrays)."""
    g = (math.sqrt(5) - 1) / 2
    a, b = lo.copy(), hi.copy()
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(iters):
        left = fc < fd
        b = np.where(left, d, b)
        a = np.where(left, a, c)
        c2, d2 = b - g * (b - a), a + g * (b - a)
        c, d = np.where(left, c2, d), np.where(left, c, d2)
        fnew = f(np.where(left, c, d))
        fc, fd = np.where(left, fnew, fd), np.where(left, fc, fnew)
    return 0.5 * (a + b)


def _cuts(x0, x1, r):
    """The straight segment x0 -> x1 (n, k) passes within r of the origin (its nearest point)."""
    d = x1 - x0
    dd = np.sum(d * d, axis=-1)
    a = np.clip(-np.sum(d * x0, axis=-1) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    return np.linalg.norm(x0 + a[:, None] * d, axis=-1) <= r


def ref_cylinder(p0, p1, r):
    """(contact, P (n, 3), length) by brute force over the circle angle."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    contact = (
        (np.hypot(p0[:, 0], p0[:, 1]) > r)
        & (np.hypot(p1[:, 0], p1[:, 1]) > r)
        & ~_cuts(p0[:, :2], p1[:, :2], r)
    )
    dz = p1[:, 2] - p0[:, 2]

    def length(th):  # th (n,) or (n, k): the shortest 3D path through the vertical line at th
        ex = (slice(None),) + (None,) * (th.ndim - 1)
        cx, cy = r * np.cos(th), r * np.sin(th)
        a = np.hypot(p0[ex + (0,)] - cx, p0[ex + (1,)] - cy)
        b = np.hypot(p1[ex + (0,)] - cx, p1[ex + (1,)] - cy)
        return np.hypot(a + b, dz[ex])

    grid = np.linspace(-np.pi, np.pi, 4097)[None, :].repeat(len(p0), 0)
    k = np.argmin(length(grid), axis=1)
    step = 2 * np.pi / 4096
    th = _golden(length, grid[0, k] - step, grid[0, k] + step)
    a = np.hypot(p0[:, 0] - r * np.cos(th), p0[:, 1] - r * np.sin(th))
    b = np.hypot(p1[:, 0] - r * np.cos(th), p1[:, 1] - r * np.sin(th))
    P = np.stack([r * np.cos(th), r * np.sin(th), p0[:, 2] + dz * a / (a + b)], axis=1)
    L = np.where(contact, length(th), np.linalg.norm(p1 - p0, axis=1))
    return contact, P, L


def ref_sphere(p0, p1, r):
    """(contact, P (n, 3), length) by brute force over the whole sphere (azimuth, polar)."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    contact = (
        (np.linalg.norm(p0, axis=1) > r) & (np.linalg.norm(p1, axis=1) > r) & ~_cuts(p0, p1, r)
    )

    def length(P):
        return np.linalg.norm(P - p0[:, None], axis=-1) + np.linalg.norm(P - p1[:, None], axis=-1)

    # a dense grid of directions, then a local 2-parameter minimisation about the best one
    g = np.random.default_rng(0).normal(size=(20000, 3))
    g = r * g / np.linalg.norm(g, axis=1, keepdims=True)
    best = g[np.argmin(length(np.broadcast_to(g, (len(p0),) + g.shape)), axis=1)] / r
    P = np.zeros_like(p0)
    for i in range(len(p0)):
        c = best[i]
        e1 = np.cross(c, [1.0, 0, 0] if abs(c[0]) < 0.9 else [0, 1.0, 0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(c, e1)

        def pt(x, c=c, e1=e1, e2=e2):
            v = c + x[0] * e1 + x[1] * e2
            return r * v / np.linalg.norm(v)

        def f(x, i=i, pt=pt):
            y = pt(x)
            return np.linalg.norm(y - p0[i]) + np.linalg.norm(y - p1[i])

        res = scipy.optimize.minimize(
            f, np.zeros(2), method="Nelder-Mead", options=dict(xatol=1e-12, fatol=1e-15)
        )
        P[i] = pt(res.x)
    L = np.where(contact, length(P[:, None])[:, 0], np.linalg.norm(p1 - p0, axis=1))
    return contact, P, L


def random_points(rng, n, z=True):
    """End points in a box around the circle/sphere of radius R (many touch, many do not)."""
    p = rng.uniform(-1.6, 1.6, (2, n, 3))
    if not z:
        p[..., 2] *= 0.3
    return p[0], p[1]


# --------------------------------------------------------------------------- MuJoCo models


KINDS = ("cylinder", "sphere")  # tendon t wraps inside geom KINDS[t]


def mjcf() -> str:
    """A cylinder and a sphere on a body with a ball joint (so they move), each with its sidesite
    inside it, two end sites on bodies with three slides each, and one tendon per geom."""
    slides = "".join(
        f'<joint name="{{b}}{a}" type="slide" axis="{v}"/>'
        for a, v in (("x", "1 0 0"), ("y", "0 1 0"), ("z", "0 0 1"))
    )
    inertial = '<inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/>'
    tendons = "".join(
        f'<spatial name="t_{k}"><site site="s0"/><geom geom="w_{k}" sidesite="side_{k}"/>'
        '<site site="s1"/></spatial>'
        for k in KINDS
    )
    return f"""<mujoco><compiler angle="radian"/><worldbody>
  <body name="g" pos="0.1 -0.2 0.3" quat="0.9 0.1 0.3 -0.2">
    <joint name="ball" type="ball" pos="0.2 0.1 -0.1"/>{inertial}
    <geom name="w_cylinder" type="cylinder" size="{R} 3" pos="0.05 0 -0.05"
          quat="0.8 0.2 -0.1 0.3" contype="0" conaffinity="0"/>
    <site name="side_cylinder" pos="0.1 0.05 -0.1"/>
    <geom name="w_sphere" type="sphere" size="{R}" pos="-0.1 0.15 0.1" contype="0"
          conaffinity="0"/>
    <site name="side_sphere" pos="0.0 0.2 0.2"/>
  </body>
  <body name="a" pos="0.1 -0.2 0.3">{slides.format(b="a")}{inertial}<site name="s0"/></body>
  <body name="b" pos="0.1 -0.2 0.3">{slides.format(b="b")}{inertial}<site name="s1"/></body>
</worldbody><tendon>{tendons}</tendon></mujoco>"""


def mujoco_eval(m, Q):
    """ten_length (T, nten), dense ten_J (T, nten, nv), wrapnum (T, nten), the contact point
    (T, nten, 3) in the wrap geom's frame (NaN where straight)."""
    d = mujoco.MjData(m)
    nt = m.ntendon
    L, J = np.zeros((len(Q), nt)), np.zeros((len(Q), nt, m.nv))
    num, P = np.zeros((len(Q), nt), int), np.full((len(Q), nt, 3), np.nan)
    for k, q in enumerate(Q):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_tendon(m, d)
        L[k] = d.ten_length
        num[k] = d.ten_wrapnum
        for t in range(nt):  # ten_J is sparse (CSR) in mujoco 4
            adr, nnz = m.ten_J_rowadr[t], m.ten_J_rownnz[t]
            J[k, t, m.ten_J_colind[adr : adr + nnz]] = d.ten_J[adr : adr + nnz]
            if num[k, t] == 4:
                adr = d.ten_wrapadr[t]
                w = d.wrap_xpos.reshape(-1, 3)[adr : adr + 4]
                assert np.array_equal(w[1], w[2])  # the two tangent points coincide
                g = d.wrap_obj.reshape(-1)[adr + 1]
                assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) == f"w_{KINDS[t]}"
                P[k, t] = d.geom_xmat[g].reshape(3, 3).T @ (w[1] - d.geom_xpos[g])
    return L, J, num, P


def random_q(rng, n):
    quat = rng.normal(size=(n, 4)) * [1, 0.3, 0.3, 0.3] + [3, 0, 0, 0]
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    return np.concatenate([quat, rng.uniform(-1.4, 1.4, (n, 6))], axis=1)


@pytest.fixture(scope="module")
def setup():
    src = mjcf()
    m = mujoco.MjModel.from_xml_string(src)
    model = wj.load_mjcf(src)
    Q = random_q(np.random.default_rng(11), 1200)
    return m, model, Q, mujoco_eval(m, Q)


@pytest.mark.slow
def test_matches_mujoco(setup):
    m, model, Q, (L_mj, J_mj, num, P_mj) = setup
    assert model.wrap_inside == (True, True)
    assert [model.wrap_type[w.surface] for w in model.wrap_segments] == list(KINDS)
    kin = jax.jit(jax.vmap(lambda q: tendon_kinematics(model, q)))(jnp.asarray(Q))
    contact = np.asarray(kin.state.side) != 0
    np.testing.assert_array_equal(contact, num == 4)
    for t in range(2):  # both cases well represented on both surfaces
        assert min(contact[:, t].sum(), (~contact[:, t]).sum()) > 200
    np.testing.assert_allclose(np.asarray(kin.lengths.length), L_mj, rtol=1e-9)
    np.testing.assert_allclose(np.asarray(kin.jacobian), J_mj, rtol=0, atol=1e-9)
    assert np.asarray(kin.lengths.valid).all()
    # the contact point, from the kernel on the local end points
    geom = jax.vmap(lambda q: wrap_geometry(model, q))(jnp.asarray(Q))
    for t, k in enumerate((CYL, SPH)):
        st = k.memoryless_state(geom.p0[:, t], geom.p1[:, t], R, geom.sidesite[:, t])
        wp = k.path(geom.p0[:, t], geom.p1[:, t], R, st)
        on = contact[:, t]
        np.testing.assert_allclose(np.asarray(wp.tangent0)[on], P_mj[on, t], atol=1e-9)
        np.testing.assert_array_equal(np.asarray(wp.tangent0)[on], np.asarray(wp.tangent1)[on])
        assert np.all(np.asarray(wp.angle) == 0)


@pytest.mark.slow
def test_rollout_and_save_round_trip(setup, tmp_path):
    m, model, Q, (L_mj, J_mj, num, _) = setup
    # a smooth trajectory through contact and release: the rollout equals the memoryless
    # evaluation (nothing is carried) and stays valid
    s = np.linspace(0, 1, 200)[:, None]
    i = int(np.argmax(num.min(axis=1) == 4))
    for j in np.flatnonzero(num.max(axis=1) == 2):  # from a contact to a straight sample
        Qt = np.concatenate([Q[i, :4] + 0 * s, (1 - s) * Q[i, 4:] + s * Q[j, 4:]], axis=1)
        Lt, Jt, numt, _ = mujoco_eval(m, Qt)
        if (numt[-1] == 2).all():
            break
    assert (numt[0] == 4).all() and (numt[-1] == 2).all()
    _, out = jax.jit(tendon_rollout)(model, jnp.asarray(Qt), tendon_state(model, Qt[0]))
    np.testing.assert_allclose(np.asarray(out.length), Lt, rtol=1e-9)
    np.testing.assert_allclose(np.asarray(out.jacobian), Jt, atol=1e-9)
    np.testing.assert_array_equal(np.asarray(out.side) != 0, numt == 4)
    assert np.asarray(out.valid).all()
    # save_mjcf writes the inside sidesites back; MuJoCo reproduces the same tendons
    m2 = mujoco.MjModel.from_xml_path(str(save_mjcf(model, tmp_path / "m.xml")))
    L2, J2, num2, _ = mujoco_eval(m2, Q[:200])
    np.testing.assert_array_equal(num2, num[:200])
    np.testing.assert_allclose(L2, L_mj[:200], rtol=1e-12)
    np.testing.assert_allclose(J2, J_mj[:200], atol=1e-12)


def test_transitions_are_memoryless_on_a_crossing_trajectory():
    rng = np.random.default_rng(5)
    p0, p1 = random_points(rng, 400)
    prev = initial_state((400,), jnp.float64)
    for k in (CYL, SPH):
        st = k.memoryless_state(p0, p1, R)
        tr = k.transition(prev, p0, p1, R, 0.1)
        for a, b in zip(tr.state, st, strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        assert not np.asarray(tr.ambiguous).any()
        # a history already untrustworthy stays so
        tr = k.transition(prev._replace(ok=jnp.zeros(400, bool)), p0, p1, R, 0.1)
        assert not np.asarray(tr.state.ok).any()
    # a sidesite that is not inside: ok False (the segment is not an inside wrap)
    st = SPH.memoryless_state(p0, p1, R, np.array([0.0, 0.0, 0.6]))
    assert not np.asarray(st.ok).any()
    st = CYL.memoryless_state(p0, p1, R, np.array([0.1, 0.0, 0.45]))  # 3D norm < R: inside
    assert np.asarray(st.ok).all()
    st = CYL.memoryless_state(p0, p1, R, np.array([0.1, 0.0, 0.6]))  # inside in xy only
    assert not np.asarray(st.ok).any()


# --------------------------------------------------------------------------- NumPy brute force


@pytest.mark.parametrize("kind", ["cylinder", "sphere"])
def test_against_brute_force(kind):
    rng = np.random.default_rng(21)
    n = 400 if kind == "cylinder" else 100
    p0, p1 = random_points(rng, n)
    k, ref = (CYL, ref_cylinder) if kind == "cylinder" else (SPH, ref_sphere)
    contact, P, L = ref(p0, p1, R)
    st = k.memoryless_state(p0, p1, R)
    wp = k.path(p0, p1, R, st)
    got = np.asarray(st.side) != 0
    np.testing.assert_array_equal(got, contact)
    assert 0.2 * n < contact.sum() < 0.9 * n
    np.testing.assert_allclose(np.asarray(wp.length), L, rtol=1e-11)
    np.testing.assert_allclose(np.asarray(wp.tangent0)[contact], P[contact], atol=2e-6 * R)
    # the contact path is longer than the straight one and its point is on the surface
    straight = np.linalg.norm(p1 - p0, axis=1)
    assert np.all(L[contact] >= straight[contact] - 1e-15)
    T = np.asarray(wp.tangent0)[contact]
    rad = np.hypot(T[:, 0], T[:, 1]) if kind == "cylinder" else np.linalg.norm(T, axis=1)
    np.testing.assert_allclose(rad, R, rtol=1e-14)
    assert np.asarray(wp.valid).all()


@pytest.mark.slow
def test_limits_are_exact_and_finite():
    """End points on one ray (MuJoCo's exact branch), coincident, on the circle, at the centre,
    and a grazing segment: exact values where the maths gives them, finite gradients always."""
    u = np.array([0.6, 0.8, 0.0])
    names = ["ray", "coincident", "on_circle", "centre", "grazing", "ray_z"]
    a = np.array([2.0 * u, 1.5 * u, [R, 0, 0], np.zeros(3), [-1.0, R * (1 + 1e-9), 0], 2.0 * u])
    b = np.array([1.2 * u, 1.5 * u, [0.2, 1.5, 0.1], [1, 1, 0], [1, R * (1 + 1e-9), 0], 1.2 * u])
    b[5, 2] = 0.3  # on the cylinder: on a ray in xy, 0.3 higher
    straight = np.linalg.norm(b - a, axis=1)
    for k in (CYL, SPH):
        st = k.memoryless_state(a, b, R)
        wp = k.path(a, b, R, st)

        def f(a, b, r, st=st, k=k):
            w = k.path(a, b, r, st)
            return jnp.sum(w.length + jnp.sum(w.tangent0, axis=-1))

        g = jax.jit(jax.grad(f, argnums=(0, 1, 2)))(a, b, jnp.asarray(R))
        assert all(np.isfinite(np.asarray(x)).all() for x in g), g
        L, T, side = np.asarray(wp.length), np.asarray(wp.tangent0), np.asarray(st.side)
        assert np.isfinite(L).all() and np.isfinite(T).all()
        c = dict(zip(names, range(6), strict=True))
        np.testing.assert_array_equal(side, [1, 1, 0, 0, 1, 1])
        # straight in to the nearest point and back out
        np.testing.assert_allclose(L[c["ray"]], (2.0 - R) + (1.2 - R), rtol=1e-14)
        np.testing.assert_allclose(T[c["ray"]], R * u, atol=1e-15)
        np.testing.assert_allclose(L[c["coincident"]], 2 * (1.5 - R), rtol=1e-14)
        for n in ("on_circle", "centre"):  # straight (MuJoCo: no wrap)
            np.testing.assert_allclose(L[c[n]], straight[c[n]], rtol=1e-15)
        # grazing: contact, the length tends to the straight one
        assert bool(wp.valid[c["grazing"]])
        np.testing.assert_allclose(L[c["grazing"]], straight[c["grazing"]], rtol=1e-8)
        if k is CYL:  # unrolled: xy legs 1.5 and 0.7, height 0.3
            np.testing.assert_allclose(L[c["ray_z"]], math.hypot(1.5 + 0.7, 0.3), rtol=1e-14)
            np.testing.assert_allclose(T[c["ray_z"]], [0.3, 0.4, 0.3 * 1.5 / 2.2], atol=1e-15)


# --------------------------------------------------------------------------- derivatives, batching


@pytest.mark.slow
@pytest.mark.parametrize("k", [CYL, SPH], ids=["cylinder", "sphere"])
def test_gradients_match_finite_differences(k):
    rng = np.random.default_rng(31)
    p0, p1 = random_points(rng, 64)
    on = np.asarray(k.memoryless_state(p0, p1, R).side) != 0
    p0, p1 = p0[on][:24], p1[on][:24]
    st = k.memoryless_state(p0, p1, R)

    def L(a, b, r):
        return k.path(a, b, r, st).length

    # elementwise: one forward-mode derivative per input direction covers the whole batch
    dL = jax.jit(lambda x, t: jax.jvp(L, x, t)[1])
    h = 1e-6
    zero = (np.zeros_like(p0), np.zeros_like(p1), np.zeros(()))
    for arg in range(3):
        for c in range(3 if arg < 2 else 1):
            t = [x.copy() for x in zero]
            if arg < 2:
                t[arg][:, c] = 1.0
            else:
                t[2] = np.ones(())
            x = (p0, p1, np.asarray(R))
            plus = [xi + h * ti for xi, ti in zip(x, t, strict=True)]
            minus = [xi - h * ti for xi, ti in zip(x, t, strict=True)]
            fd = (np.asarray(L(*plus)) - np.asarray(L(*minus))) / (2 * h)
            np.testing.assert_allclose(np.asarray(dL(x, tuple(t))), fd, rtol=1e-6, atol=1e-8)
    # the length's gradient w.r.t. an end point is the unit vector towards it from P (to the
    # error of MuJoCo's stopped Newton iterate, which moves P by ~1e-7 at most)
    gL = jax.jit(jax.grad(lambda a: jnp.sum(L(a, p1, R))))(jnp.asarray(p0))
    T = np.asarray(k.path(p0, p1, R, st).tangent0)
    e = (p0 - T) / np.linalg.norm(p0 - T, axis=1, keepdims=True)
    np.testing.assert_allclose(np.asarray(gL), e, atol=1e-6)


@pytest.mark.slow
def test_contact_point_derivative_is_the_implicit_one():
    """The 2D contact point's derivative (implicit-function theorem) against central finite
    differences of the reflection point solved to rounding (tol 1e-13), and, at MuJoCo's own
    tolerance, the point within the iterate's error of it."""
    rng = np.random.default_rng(51)
    e = rng.uniform(-1.6, 1.6, (4, 200))
    fine = jax.jit(lambda *a: ins.inside_contact_2d(*a, tol=1e-13))
    c = fine(*e, R)
    on = np.asarray(c.contact & c.exact)
    assert on.sum() > 60
    e = e[:, on]

    def P(*a):
        out = ins.inside_contact_2d(*a, tol=1e-13)
        return jnp.stack([out.px, out.py])

    J = jax.jit(jax.jacfwd(P, argnums=(0, 1, 2, 3, 4)))
    D = J(*[jnp.asarray(x) for x in e], jnp.asarray(R))
    n = e.shape[1]
    h = 1e-6
    for arg in range(5):
        plus = [x.copy() for x in e] + [np.array(R)]
        minus = [x.copy() for x in e] + [np.array(R)]
        plus[arg] = plus[arg] + h
        minus[arg] = minus[arg] - h
        fd = (np.asarray(jax.jit(P)(*plus)) - np.asarray(jax.jit(P)(*minus))) / (2 * h)
        d = np.asarray(D[arg])
        d = d[:, np.arange(n), np.arange(n)] if arg < 4 else d
        np.testing.assert_allclose(d, fd, rtol=1e-6, atol=1e-8)
    mj = ins.inside_contact_2d(*e, R)
    np.testing.assert_allclose(np.asarray(mj.px), np.asarray(fine(*e, R).px), atol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("k", [CYL, SPH], ids=["cylinder", "sphere"])
def test_vmap_equals_loop_and_float32(k):
    rng = np.random.default_rng(41)
    p0, p1 = random_points(rng, 48)
    batch = jax.jit(jax.vmap(lambda a, b: k.path(a, b, R, k.memoryless_state(a, b, R))))(p0, p1)
    one = jax.jit(lambda a, b: k.path(a, b, R, k.memoryless_state(a, b, R)))
    for i in range(len(p0)):
        w = one(p0[i], p1[i])
        for x, y in zip(w, batch, strict=True):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y)[i])
    # float32: the same contacts away from the switch, lengths and points to float32 accuracy
    p0, p1 = random_points(rng, 2000)
    st64 = k.memoryless_state(p0, p1, R)
    w64 = k.path(p0, p1, R, st64)
    a32, b32 = jnp.asarray(p0, jnp.float32), jnp.asarray(p1, jnp.float32)
    st32 = k.memoryless_state(a32, b32, np.float32(R))
    w32 = k.path(a32, b32, np.float32(R), st32)
    assert w32.length.dtype == jnp.float32 and w32.tangent0.dtype == jnp.float32
    same = np.asarray(st32.side) == np.asarray(st64.side)
    assert same.mean() > 0.998
    on = same & (np.asarray(st64.side) != 0)
    np.testing.assert_allclose(
        np.asarray(w32.length)[same], np.asarray(w64.length)[same], rtol=2e-6
    )
    np.testing.assert_allclose(
        np.asarray(w32.tangent0)[on], np.asarray(w64.tangent0)[on], atol=2e-4
    )
    assert np.asarray(w32.valid)[on].mean() > 0.999


# --------------------------------------------------------------------------- myo-sim arm + torso

MYO_MODELS = os.path.join(os.path.dirname(__import__("myo_sim").__file__), "models")


@pytest.mark.slow
def test_myo_arm_inside_wrap_tendons_match_mujoco(tmp_path):
    """The right arm on the torso (myo-sim 0.2.3, assembled as in test_tendon_analysis.py) has 14
    tendons with inside wraps; two of them (DELT2: a sphere inside wrap and a cylinder wrap; PQ:
    a cylinder inside wrap) in the full body tree, against MuJoCo at random joint angles. (The
    14 tendons together take minutes to compile: not tested here.)"""
    inc = lambda *p: f'<include file="{os.path.join(MYO_MODELS, *p)}"/>'  # noqa: E731
    (tmp_path / "arm.xml").write_text(
        '<mujoco model="myoarm_torso">'
        + inc("head", "assets", "myohead_simple_assets.xml")
        + inc("torso", "assets", "myotorso_assets.xml")
        + inc("arm", "assets", "myoarm_r_assets.xml")
        + f'<compiler meshdir="{MYO_MODELS}" texturedir="{MYO_MODELS}"/><worldbody>'
        + inc("torso", "assets", "myotorso_chain.xml")
        + inc("arm", "assets", "myoarm_r_chain.xml")
        + "</worldbody>"
        + inc("torso", "assets", "myotorso_tendon.xml")
        + inc("arm", "assets", "myoarm_r_tendon.xml")
        + "</mujoco>"
    )
    spec = mujoco.MjSpec.from_file(str(tmp_path / "arm.xml"))
    keep = ("DELT2_tendon", "PQ_tendon")
    for t in list(spec.tendons):
        if t.name not in keep:
            spec.delete(t)
    m = spec.compile()
    model = wj.load_mjcf(m)
    assert model.tendon_names == keep
    inside = np.asarray(model.wrap_inside)
    kinds = [model.wrap_type[w.surface] for w in model.wrap_segments]
    assert inside.tolist() == [False, True, True] and kinds == ["cylinder", "sphere", "cylinder"]
    rng = np.random.default_rng(61)
    Q = np.tile(m.qpos0, (6, 1))
    for j in range(m.njnt):
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE and m.jnt_limited[j]:
            Q[:, m.jnt_qposadr[j]] = rng.uniform(*m.jnt_range[j], 6)
    d = mujoco.MjData(m)
    L_mj, J_mj, num = np.zeros((6, 2)), np.zeros((6, 2, m.nv)), np.zeros((6, 2), int)
    for k, q in enumerate(Q):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_tendon(m, d)
        L_mj[k], num[k] = d.ten_length, d.ten_wrapnum
        for t in range(2):
            adr, nnz = m.ten_J_rowadr[t], m.ten_J_rownnz[t]
            J_mj[k, t, m.ten_J_colind[adr : adr + nnz]] = d.ten_J[adr : adr + nnz]
    kin = jax.jit(jax.vmap(lambda q: tendon_kinematics(model, q)))(jnp.asarray(Q))
    np.testing.assert_allclose(np.asarray(kin.lengths.length), L_mj, rtol=1e-9)
    np.testing.assert_allclose(np.asarray(kin.jacobian), J_mj, rtol=0, atol=1e-9)
    # PQ has one wrap: MuJoCo's point count says whether it touches
    np.testing.assert_array_equal(np.asarray(kin.state.side[:, 2]) != 0, num[:, 1] == 4)
    # both inside wraps touch at some of the samples (2 and 4 of 6 with this seed)
    assert (np.asarray(kin.state.side)[:, 1:] != 0).any(axis=0).all()
