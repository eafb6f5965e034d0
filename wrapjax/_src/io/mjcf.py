"""`load_mjcf`: a `Model` from a MuJoCo MJCF file, XML string or compiled `mujoco.MjModel`.

MuJoCo's compiler does the parsing (defaults, includes, frames, angle units); the `Model` is read
from the compiled mjModel's arrays. Supported: bodies (mocap bodies as fixed bodies at their
default mocap pose, `Model.body_mocap`), hinge/slide/ball/free joints, sites, spatial tendons
whose paths hold sites, sphere and cylinder geoms (optionally with a sidesite; on the geom's own
body and inside the surface it selects MuJoCo's inside wrapping, `Model.wrap_inside`,
kernels/inside.py; on another body it is read at each pose in the geom frame, as MuJoCo does,
and must be outside the surface at qpos0) and pulleys (a path may start with one), and fixed
tendons (joint elements with their coefficients, `Model.fixed_coef`), and MuJoCo 4.2's spools
followed by a site (anchor site, spool, fairlead site: a "spool" element, its winding angle at
qpos0 ``wrap_prm`` in `Model.spool_angle`). MuJoCo's capstan friction coefficients
(``wrap_capstan``) are kept as data (`Model.path_capstan`). Anything else that changes tendon
kinematics (a spool followed by idlers, wrapping chains, other wrap geoms, a sidesite on another
body inside the surface at qpos0) is refused with a ValueError naming the file, the
tendon (1-based, and its name), the path element (1-based), its kind and geom / site / joint,
the reason and what to do instead; the message counts the model's other refused path elements
by kind and names their tendons.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from wrapjax._src.tree.model import JOINT_TYPES, Model, PathElement

__all__ = ["load_mjcf"]


def _compile(source: Any):
    import mujoco

    if isinstance(source, mujoco.MjModel):
        return source, "MjModel"
    if isinstance(source, str) and source.lstrip().startswith("<"):
        try:
            return mujoco.MjModel.from_xml_string(source), "XML string"
        except ValueError as e:
            raise ValueError(f"MJCF XML string: MuJoCo could not compile it: {e}") from e
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no such MJCF file")
        try:
            return mujoco.MjModel.from_xml_path(str(path)), str(path)
        except ValueError as e:
            if "mujocoinclude" in str(e):
                raise ValueError(
                    f"{path}: MuJoCo could not compile it: an include fragment "
                    f"(<mujocoinclude>), not a model: load the MJCF file that includes it ({e})"
                ) from e
            raise ValueError(f"{path}: MuJoCo could not compile it: {e}") from e
    raise TypeError(
        f"load_mjcf: expected a file path, an XML string or a mujoco.MjModel, got "
        f"{type(source).__name__}"
    )


def _name(m, obj, i: int) -> str:
    import mujoco

    return mujoco.mj_id2name(m, obj, i) or ""


def _label(kind: str, name: str, i: int) -> str:
    return f"{kind} {i + 1}" + (f" ({name!r})" if name else "")


def load_mjcf(source: Any) -> Model:
    """Builds a `Model` from MJCF.

    Args:
        source: path to an MJCF file, an MJCF XML string (starting with '<'), or a compiled
            `mujoco.MjModel`.

    Returns:
        The `Model`: all bodies, joints and sites; the sphere/cylinder geoms used by tendons as
        wrap surfaces (in order of first use); every tendon, spatial and fixed, in MuJoCo's
        order.

    Mocap bodies: a mocap body's pose is model data in MuJoCo (``mocap_pos`` / ``mocap_quat``),
    not a function of q; it is loaded as a fixed body at its default mocap pose (the compiled
    ``body_pos`` / ``body_quat``, world frame), listed in `Model.body_mocap`. A tendon attached
    below one follows that pose; to move the body, change the model's `body_pos` / `body_quat`
    rows of it (leaves, differentiable).

    Raises:
        ValueError: naming the file and the tendon (name or 1-based index), the path element
            (1-based), its kind and what to do instead, for what is not supported (a spool
            followed by idlers, wrapping chains, other wrap geoms, a sidesite on another body
            inside its surface at qpos0), or the joint of an unknown joint type.
    """
    import mujoco

    m, where = _compile(source)
    OBJ = mujoco.mjtObj

    def fail(msg: str):
        raise ValueError(f"{where}: {msg}")

    body_names = [_name(m, OBJ.mjOBJ_BODY, i) for i in range(m.nbody)]
    # Mocap bodies (children of the world, no joints): their pose is model data (mocap_pos,
    # mocap_quat), whose defaults are the compiled body_pos / body_quat (world frame): the
    # Model holds them as fixed bodies there (`Model.body_mocap`).
    body_mocap = [bool(m.body_mocapid[i] >= 0) for i in range(m.nbody)]
    jnt_names = [_name(m, OBJ.mjOBJ_JOINT, i) for i in range(m.njnt)]
    jnt_type = []
    for j in range(m.njnt):
        t = int(m.jnt_type[j])
        if not 0 <= t < len(JOINT_TYPES):
            fail(
                f"{_label('joint', jnt_names[j], j)}: joint type {t} is not supported: use "
                "hinge, slide, ball or free joints"
            )
        jnt_type.append(JOINT_TYPES[t])  # mjtJoint: FREE=0, BALL=1, SLIDE=2, HINGE=3

    geom_names = [_name(m, OBJ.mjOBJ_GEOM, i) for i in range(m.ngeom)]
    site_names = [_name(m, OBJ.mjOBJ_SITE, i) for i in range(m.nsite)]
    W = mujoco.mjtWrap
    G = mujoco.mjtGeom
    spool = int(getattr(W, "mjWRAP_SPOOL", -100))  # MuJoCo >= 4.2
    geomlike = {int(W.mjWRAP_SPHERE), int(W.mjWRAP_CYLINDER), spool}
    # MuJoCo >= 4.2: capstan friction per path element (older versions have none)
    wrap_capstan = getattr(m, "wrap_capstan", np.zeros(m.nwrap))
    surf_of: dict[int, int] = {}
    spool_angle: list[float] = []  # the spools' winding angles at qpos0 (wrap_prm), path order
    pulleys: list[float] = []
    coefs: list[float] = []  # the fixed tendons' joint coefficients (wrap_prm), path order
    tendons = []
    capstan: list[float] = []
    cross: list[tuple[int, int, int, str]] = []  # (sidesite, geom, tendon, element label)
    tendon_names = [_name(m, OBJ.mjOBJ_TENDON, i) for i in range(m.ntendon)]
    refused: list[tuple[int, str, str]] = []  # (tendon, kind, message) of every refusal
    for t in range(m.ntendon):
        tl = _label("tendon", tendon_names[t], t)
        adr, num = int(m.tendon_adr[t]), int(m.tendon_num[t])
        path = []
        for k in range(adr, adr + num):
            el = f"{tl}, path element {k - adr + 1}"
            wt, obj, prm = int(m.wrap_type[k]), int(m.wrap_objid[k]), float(m.wrap_prm[k])
            prev_geom = k > adr and int(m.wrap_type[k - 1]) in geomlike
            next_geom = k + 1 < adr + num and int(m.wrap_type[k + 1]) in geomlike
            if wt == W.mjWRAP_JOINT:  # a fixed tendon (MuJoCo: hinge / slide joints only)
                path.append(PathElement("joint", obj))
                coefs.append(prm)
            elif wt == W.mjWRAP_SITE:
                path.append(PathElement("site", obj))
            elif wt == W.mjWRAP_PULLEY:
                path.append(PathElement("pulley", len(pulleys)))
                pulleys.append(prm)
            elif wt == spool and next_geom:
                gl = _label("geom", geom_names[obj], obj)
                nxt = int(m.wrap_objid[k + 1])
                msg = (
                    f"spool with idlers: {gl} is a spool (MuJoCo's mjWRAP_SPOOL, the geom's "
                    f"`turns`) followed by {_label('geom', geom_names[nxt], nxt)} with no site "
                    "between them (the idlers of a spool's wrapping chain), which is not "
                    "supported: put the fairlead site directly after the spool (a spool followed "
                    "by a site is supported) and route the tendon from it past the idlers "
                    "through sites, or wrap each idler between two sites"
                )
                refused.append((t, "spool with idlers", f"{el}: {msg}"))
            elif wt == spool:  # anchor site, spool, fairlead site (MuJoCo checked the rest)
                if obj not in surf_of:
                    surf_of[obj] = len(surf_of)
                path.append(PathElement("spool", surf_of[obj]))
                spool_angle.append(prm)
            elif wt in (W.mjWRAP_SPHERE, W.mjWRAP_CYLINDER):
                gl = _label("geom", geom_names[obj], obj)
                if prev_geom:
                    continue  # a later geom of a wrapping chain (or a spool's idler): refused
                if next_geom:
                    nxt = int(m.wrap_objid[k + 1])
                    msg = (
                        f"wrapping chain: {gl} is followed by "
                        f"{_label('geom', geom_names[nxt], nxt)} with no site between them "
                        "(MuJoCo's wrapping chain of idlers), which is not supported: put a "
                        "site between consecutive wrap geoms (the tendon then passes through "
                        "it), or use one wrap geom per site-to-site segment"
                    )
                    refused.append((t, "wrapping chain", f"{el}: {msg}"))
                    continue
                gt = int(m.geom_type[obj])
                if gt not in (G.mjGEOM_SPHERE, G.mjGEOM_CYLINDER):
                    kind = G(gt).name.removeprefix("mjGEOM_").lower()
                    msg = (
                        f"{kind} wrap geom: {gl} is a {kind}, not a sphere or cylinder: use a "
                        "sphere or cylinder geom as the wrap surface"
                    )
                    refused.append((t, f"{kind} wrap geom", f"{el}: {msg}"))
                    continue
                side = int(round(prm))
                if side >= 0 and m.site_bodyid[side] != m.geom_bodyid[obj]:
                    # A sidesite on another body is read at each pose in the geom frame (as
                    # MuJoCo does); MuJoCo's inside rule is decided per pose, so one inside
                    # the surface at qpos0 is refused below.
                    cross.append((side, obj, t, el))
                # A sidesite inside the surface on the geom's own body (a fixed point in the
                # geom frame) selects MuJoCo's inside wrapping: the Model derives it
                # (`Model.wrap_inside`) from the same arrays.
                if obj not in surf_of:
                    surf_of[obj] = len(surf_of)
                path.append(PathElement("wrap", surf_of[obj], side))
            else:
                msg = (
                    f"wrap type {wt}: not a site, pulley, sphere or cylinder, which is not "
                    "supported: route the tendon through sites and sphere or cylinder geoms"
                )
                refused.append((t, f"wrap type {wt}", f"{el}: {msg}"))
        tendons.append(tuple(path))
        capstan += [float(c) for c in wrap_capstan[adr : adr + num]]
    refused += _inside_at_qpos0(m, cross, site_names, geom_names, body_names)
    if refused:
        refused.sort(key=lambda r: r[0])
        fail(refused[0][2] + _more(refused[1:], tendon_names))

    geoms = list(surf_of)
    gtype = {int(G.mjGEOM_SPHERE): "sphere", int(G.mjGEOM_CYLINDER): "cylinder"}
    try:
        return Model(
            body_parent=[-1] + [int(p) for p in m.body_parentid[1:]],
            body_pos=m.body_pos,
            body_quat=m.body_quat,
            body_mocap=body_mocap,
            jnt_type=jnt_type,
            jnt_body=m.jnt_bodyid,
            jnt_axis=m.jnt_axis,
            jnt_pos=m.jnt_pos,
            jnt_range=m.jnt_range,
            jnt_limited=m.jnt_limited.astype(bool),
            qpos0=m.qpos0,
            site_body=m.site_bodyid,
            site_pos=m.site_pos,
            site_quat=m.site_quat,
            wrap_type=[gtype[int(m.geom_type[g])] for g in geoms],
            wrap_body=[int(m.geom_bodyid[g]) for g in geoms],
            wrap_pos=np.reshape([m.geom_pos[g] for g in geoms], (-1, 3)),
            wrap_quat=np.reshape([m.geom_quat[g] for g in geoms], (-1, 4)),
            wrap_radius=[float(m.geom_size[g, 0]) for g in geoms],
            pulley_divisor=pulleys,
            tendons=tendons,
            path_capstan=capstan,
            fixed_coef=coefs,
            spool_angle=spool_angle,
            body_names=body_names,
            jnt_names=jnt_names,
            site_names=site_names,
            wrap_names=[geom_names[g] for g in geoms],
            tendon_names=tendon_names,
        )
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from e


def _inside_at_qpos0(m, cross, site_names, geom_names, body_names):
    """Refusals of the sidesites on another body than their wrap geom that lie inside the
    surface at qpos0 (MuJoCo's test in mju_wrap: |s| < radius, s the sidesite in the geom
    frame): MuJoCo wraps inside at the poses where such a sidesite is inside, which a `Model`
    (`wrap_inside`, static) cannot follow."""
    if not cross:
        return []
    import mujoco

    d = mujoco.MjData(m)  # qpos = qpos0, mocap bodies at their default pose
    mujoco.mj_kinematics(m, d)
    out = []
    for side, g, t, el in cross:
        s = d.geom_xmat[g].reshape(3, 3).T @ (d.site_xpos[side] - d.geom_xpos[g])
        r = float(m.geom_size[g, 0])
        if np.linalg.norm(s) < r:
            sb, gb = int(m.site_bodyid[side]), int(m.geom_bodyid[g])
            msg = (
                f"sidesite inside its wrap geom on another body: "
                f"{_label('sidesite', site_names[side], side)} (body {body_names[sb]!r}) is "
                f"inside {_label('geom', geom_names[g], g)} (body {body_names[gb]!r}) at qpos0 "
                f"(|s| = {np.linalg.norm(s):.6g} < radius {r:.6g}): MuJoCo's inside wrapping is "
                "decided per pose for such a sidesite, which is not supported: move the "
                "sidesite onto the geom's body (a fixed inside wrap) or outside the surface"
            )
            out.append((t, "sidesite inside on another body", f"{el}: {msg}"))
    return out


def _more(rest: list[tuple[int, str, str]], tendon_names: list[str]) -> str:
    """The other refusals of a model, counted by kind, with the tendons they are in."""
    if not rest:
        return ""
    kinds: dict[str, int] = {}
    for _, kind, _ in rest:
        kinds[kind] = kinds.get(kind, 0) + 1
    ts = sorted({t for t, _, _ in rest})
    names = ", ".join(_label("tendon", tendon_names[t], t) for t in ts[:5])
    names += f" and {len(ts) - 5} more" if len(ts) > 5 else ""
    by_kind = ", ".join(f"{n} {k}" for k, n in kinds.items())
    return f" (and {len(rest)} more refused path elements: {by_kind}; in {names})"
