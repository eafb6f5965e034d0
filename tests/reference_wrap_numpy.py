"""Plain-NumPy references for one wrap segment p0 -> surface -> p1 (cylinder, sphere).

Written from the geometry, one case at a time with angles (not from the JAX kernels, which are
algebraic and vectorised):

* cylinder (axis z, centre at 0): in the cross-section the tangent point seen from a point at
  polar angle theta and distance rho is at angle theta +- acos(r / rho); the path of side s goes
  from the first tangent point (theta0 + s gamma0) round the axis in the direction s to the
  second (theta1 - s gamma1), plus `turns` full revolutions, and unrolls to a straight line;
* sphere (centre 0): the same in the plane spanned by p0 and p1 (Gram-Schmidt basis), side +1 =
  from p0 towards p1.

Each reference also returns the path as a dense polyline (straight part, arc or helix sampled
point by point, straight part), whose summed length is an independent check of the closed form.

`mujoco_segments` evaluates the same segments with MuJoCo (one spatial tendon per case).
"""

from __future__ import annotations

import numpy as np

TWO_PI = 2.0 * np.pi


def cylinder_reference(p0, p1, r, side, turns=0, n_arc=0):
    """Path of side `side` (+1/-1) with `turns` extra revolutions around the cylinder.

    Returns a dict: length, angle (xy arc, rad), T0, T1 (3,), and polyline (n, 3) when n_arc > 0.
    """
    p0 = np.asarray(p0, float)
    p1 = np.asarray(p1, float)
    th0 = np.arctan2(p0[1], p0[0])
    th1 = np.arctan2(p1[1], p1[0])
    rho0 = np.hypot(p0[0], p0[1])
    rho1 = np.hypot(p1[0], p1[1])
    g0 = np.arccos(min(r / rho0, 1.0))
    g1 = np.arccos(min(r / rho1, 1.0))
    a_t0 = th0 + side * g0
    a_t1 = th1 - side * g1
    angle = np.mod(side * (a_t1 - a_t0), TWO_PI) + TWO_PI * turns
    l0 = np.sqrt(max(rho0**2 - r**2, 0.0))
    l1 = np.sqrt(max(rho1**2 - r**2, 0.0))
    lxy = l0 + r * angle + l1
    dz = p1[2] - p0[2]
    length = np.hypot(lxy, dz)
    z_t0 = p0[2] + dz * l0 / lxy
    z_t1 = p0[2] + dz * (l0 + r * angle) / lxy
    T0 = np.array([r * np.cos(a_t0), r * np.sin(a_t0), z_t0])
    T1 = np.array([r * np.cos(a_t1), r * np.sin(a_t1), z_t1])
    out = {"length": length, "angle": angle, "T0": T0, "T1": T1}
    if n_arc:
        u = np.linspace(0.0, 1.0, n_arc)
        ang = a_t0 + side * angle * u
        helix = np.stack([r * np.cos(ang), r * np.sin(ang), z_t0 + (z_t1 - z_t0) * u], -1)
        out["polyline"] = np.vstack([p0, helix, p1])
    return out


def cylinder_segment_cuts(p0, p1, r):
    """Whether the xy projection of the straight segment meets the open disc of radius r."""
    d0 = np.asarray(p0, float)[:2]
    d1 = np.asarray(p1, float)[:2]
    dif = d1 - d0
    dd = dif @ dif
    a = 0.0 if dd == 0 else np.clip(-(dif @ d0) / dd, 0.0, 1.0)
    return np.linalg.norm(d0 + a * dif) < r


def sphere_reference(p0, p1, r, side, n_arc=0):
    """Path of side `side` (+1: from p0 towards p1 in their plane) over the sphere.

    Returns a dict: length, angle (great-circle arc, rad), T0, T1 (3,), and polyline.
    """
    p0 = np.asarray(p0, float)
    p1 = np.asarray(p1, float)
    e1 = p0 / np.linalg.norm(p0)
    w = p1 - (p1 @ e1) * e1
    e2 = w / np.linalg.norm(w)
    rho0 = np.linalg.norm(p0)
    rho1 = np.linalg.norm(p1)
    delta = np.arccos(np.clip((p0 @ p1) / (rho0 * rho1), -1.0, 1.0))
    g0 = np.arccos(min(r / rho0, 1.0))
    g1 = np.arccos(min(r / rho1, 1.0))
    a_t0 = side * g0
    a_t1 = delta - side * g1
    angle = np.mod(side * (a_t1 - a_t0), TWO_PI)
    length = np.sqrt(max(rho0**2 - r**2, 0.0)) + r * angle + np.sqrt(max(rho1**2 - r**2, 0.0))

    def pt(a):
        return r * (np.cos(a) * e1 + np.sin(a) * e2)

    out = {"length": length, "angle": angle, "T0": pt(a_t0), "T1": pt(a_t1)}
    if n_arc:
        u = np.linspace(0.0, 1.0, n_arc)
        arc = np.array([pt(a_t0 + side * angle * ui) for ui in u])
        out["polyline"] = np.vstack([p0, arc, p1])
    return out


def sphere_segment_cuts(p0, p1, r):
    """Whether the straight segment meets the open ball of radius r."""
    p0 = np.asarray(p0, float)
    dif = np.asarray(p1, float) - p0
    dd = dif @ dif
    a = 0.0 if dd == 0 else np.clip(-(dif @ p0) / dd, 0.0, 1.0)
    return np.linalg.norm(p0 + a * dif) < r


def polyline_length(pts):
    """Summed length of a polyline (n, 3)."""
    return float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))


def mujoco_segments(kind, p0, p1, radius, sidesite=None):
    """MuJoCo's tendon length and wrap points of N segments p0[i] -> geom -> p1[i].

    One model with a fixed `kind` ("cylinder" or "sphere") geom at the origin (identity
    orientation, so world = surface frame), sites p0 on one body, p1 on another, optional
    sidesites on a third, and one spatial tendon site-geom(-sidesite)-site per case.

    Returns:
        (length (N,), wraps (N,) bool, wrap_points (N, 2, 3), zero where not wrapped).
    """
    import mujoco

    p0 = np.asarray(p0, float)
    p1 = np.asarray(p1, float)
    n = len(p0)
    size = f"{radius!r} 1000" if kind == "cylinder" else f"{radius!r}"
    with_side = sidesite is not None

    def sites(prefix):
        # a non-zero compiled position, so that the site is not "same frame" as its body (whose
        # position MuJoCo would then copy, ignoring the site_pos set below)
        return "\n".join(f'<site name="{prefix}{i}" pos="0.1 0.2 0.3"/>' for i in range(n))

    side_attr = (lambda i: f' sidesite="s{i}"') if with_side else (lambda i: "")
    tendons = "\n".join(
        f'<spatial name="t{i}"><site site="a{i}"/><geom geom="g"{side_attr(i)}/>'
        f'<site site="b{i}"/></spatial>'
        for i in range(n)
    )
    xml = f"""<mujoco><worldbody>
<geom name="g" type="{kind}" size="{size}" contype="0" conaffinity="0"/>
<body name="body0">{sites("a")}</body>
<body name="body1">{sites("b")}</body>
<body name="bodys">{sites("s") if with_side else ""}</body>
</worldbody><tendon>{tendons}</tendon></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    m.site_pos[:n] = p0
    m.site_pos[n : 2 * n] = p1
    if with_side:
        m.site_pos[2 * n : 3 * n] = np.asarray(sidesite, float)
    mujoco.mj_kinematics(m, d)
    mujoco.mj_tendon(m, d)
    wraps = d.ten_wrapnum == 4
    pts = np.zeros((n, 2, 3))
    xpos = d.wrap_xpos.reshape(-1, 3)
    for i in np.nonzero(wraps)[0]:
        adr = d.ten_wrapadr[i]
        pts[i] = xpos[adr + 1 : adr + 3]
    return d.ten_length.copy(), wraps, pts


def sphere_transition_reference(
    prev_side, prev_angle, p0, p1, r, max_step, prev_p0=None, prev_p1=None
):
    """The sphere continuity rule for one case, from the geometry (taut frictionless cable).

    The path turns positively about the oriented normal N = side * (p0 x p1) / |p0 x p1|; its
    great-circle arc is delta - g0 - g1 the shorter way (side +1) and 2 pi - delta - g0 - g1 the
    longer way (side -1), delta = the angle between p0 and p1 in [0, pi], g = acos(r / |p|).
    The side is kept relative to p0 x p1, or (previous points given) chosen so that N is nearest
    the previous N; a shorter-way wrap is released when its arc is negative, a longer-way wrap
    slips to the shortest path when its arc exceeds pi; a straight segment wraps the shorter way
    where its arc is positive (it cuts the sphere). A point inside the sphere makes the segment
    straight (MuJoCo's no-wrap), not ambiguous; a wrap entered just after a previous point
    inside is not flagged for its entry angle. Not for points collinear with the centre.

    Returns:
        (side, angle, ambiguous, reasons): reasons is a set of strings among "jump", "entry",
        "slip", "plane" (each makes the step ambiguous) and "inside" (which does not).
    """
    p0 = np.asarray(p0, float)
    p1 = np.asarray(p1, float)
    rho0, rho1 = np.linalg.norm(p0), np.linalg.norm(p1)
    if rho0 < r or rho1 < r:
        return 0, 0.0, False, {"inside"}
    prev_inside = prev_p0 is not None and min(np.linalg.norm(prev_p0), np.linalg.norm(prev_p1)) < r
    delta = np.arccos(np.clip(p0 @ p1 / (rho0 * rho1), -1.0, 1.0))
    big_g = np.arccos(r / rho0) + np.arccos(r / rho1)
    arc = {1: delta - big_g, -1: 2.0 * np.pi - delta - big_g}
    c = np.cross(p0, p1)
    n = c / np.linalg.norm(c)
    side_c = prev_side
    reasons = set()
    if prev_p0 is not None:
        q0 = np.asarray(prev_p0, float)
        q1 = np.asarray(prev_p1, float)
        cq = np.cross(q0, q1)
        nq = cq / np.linalg.norm(cq)
        if n @ nq < 0:  # the orientation nearest the previous oriented normal
            side_c = -prev_side
        sin_new = np.linalg.norm(c) / (rho0 * rho1)
        sin_prev = np.linalg.norm(cq) / (np.linalg.norm(q0) * np.linalg.norm(q1))
        sigma = np.linalg.norm(p0 - q0) / min(rho0, np.linalg.norm(q0)) + np.linalg.norm(
            p1 - q1
        ) / min(rho1, np.linalg.norm(q1))
        turn = np.arccos(np.clip(n @ nq, -1.0, 1.0))
        if min(sin_new, sin_prev) <= 2.0 * sigma and turn > np.pi / 4:
            reasons.add("plane")
    if prev_side != 0 and side_c == -1 and arc[-1] > np.pi:
        reasons.add("slip")
        side, angle = (1, arc[1]) if arc[1] > 0 else (0, 0.0)
    elif prev_side != 0 and arc[side_c] >= 0:
        side, angle = side_c, arc[side_c]
        if abs(angle - prev_angle) > max_step:
            reasons.add("jump")
    else:
        if prev_side != 0 and abs(arc[side_c] - prev_angle) > max_step:
            reasons.add("jump")
        side, angle = (1, arc[1]) if arc[1] > 0 else (0, 0.0)
        if prev_side == 0 and side == 1 and angle > max_step and not prev_inside:
            reasons.add("entry")
    if "plane" in reasons and prev_side == 0 and side == 0:
        reasons.discard("plane")
    return side, angle, bool(reasons), reasons
