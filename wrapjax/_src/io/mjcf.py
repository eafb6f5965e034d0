"""`load_mjcf`: a `Model` from a MuJoCo MJCF file, XML string or compiled `mujoco.MjModel`.

MuJoCo's compiler does the parsing (defaults, includes, frames, angle units); the `Model` is read
from the compiled mjModel's arrays. Supported: bodies, hinge/slide/ball/free joints, sites, and
spatial tendons whose paths hold sites, sphere and cylinder geoms (optionally with a sidesite on
the geom's own body: outside the surface it picks the side; inside it, MuJoCo's inside wrapping,
`Model.wrap_inside`, kernels/inside.py) and pulleys, and fixed tendons (joint elements with
their coefficients, `Model.fixed_coef`). Anything else that changes tendon
kinematics is refused with a ValueError naming the file, the tendon (1-based, and its name),
the path element (1-based) and the geom / site / joint, with the reason; the message counts
the model's other refused path elements by kind and names their tendons.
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

    Raises:
        ValueError: naming the file and the tendon (name or 1-based index) / joint / body and
            the element that is not supported (other wrap geoms, sidesites on another body,
            mocap bodies, unknown joint types).
    """
    import mujoco

    m, where = _compile(source)
    OBJ = mujoco.mjtObj

    def fail(msg: str):
        raise ValueError(f"{where}: {msg}")

    body_names = [_name(m, OBJ.mjOBJ_BODY, i) for i in range(m.nbody)]
    for i in range(m.nbody):
        if m.body_mocapid[i] >= 0:
            fail(f"{_label('body', body_names[i], i)}: mocap bodies are not supported")
    jnt_names = [_name(m, OBJ.mjOBJ_JOINT, i) for i in range(m.njnt)]
    jnt_type = []
    for j in range(m.njnt):
        t = int(m.jnt_type[j])
        if not 0 <= t < len(JOINT_TYPES):
            fail(f"{_label('joint', jnt_names[j], j)}: joint type {t} is not supported")
        jnt_type.append(JOINT_TYPES[t])  # mjtJoint: FREE=0, BALL=1, SLIDE=2, HINGE=3

    geom_names = [_name(m, OBJ.mjOBJ_GEOM, i) for i in range(m.ngeom)]
    site_names = [_name(m, OBJ.mjOBJ_SITE, i) for i in range(m.nsite)]
    W = mujoco.mjtWrap
    G = mujoco.mjtGeom
    surf_of: dict[int, int] = {}
    pulleys: list[float] = []
    coefs: list[float] = []  # the fixed tendons' joint coefficients (wrap_prm), path order
    tendons = []
    tendon_names = [_name(m, OBJ.mjOBJ_TENDON, i) for i in range(m.ntendon)]
    refused: list[tuple[int, str, str]] = []  # (tendon, kind, message) of every refusal
    for t in range(m.ntendon):
        tl = _label("tendon", tendon_names[t], t)
        adr, num = int(m.tendon_adr[t]), int(m.tendon_num[t])
        path = []
        for k in range(adr, adr + num):
            el = f"{tl}, path element {k - adr + 1}"
            wt, obj, prm = int(m.wrap_type[k]), int(m.wrap_objid[k]), float(m.wrap_prm[k])
            if wt == W.mjWRAP_JOINT:  # a fixed tendon (MuJoCo: hinge / slide joints only)
                path.append(PathElement("joint", obj))
                coefs.append(prm)
            elif wt == W.mjWRAP_SITE:
                path.append(PathElement("site", obj))
            elif wt == W.mjWRAP_PULLEY:
                path.append(PathElement("pulley", len(pulleys)))
                pulleys.append(prm)
            elif wt in (W.mjWRAP_SPHERE, W.mjWRAP_CYLINDER):
                gl = _label("geom", geom_names[obj], obj)
                gt = int(m.geom_type[obj])
                if gt not in (G.mjGEOM_SPHERE, G.mjGEOM_CYLINDER):
                    kind = G(gt).name.removeprefix("mjGEOM_").lower()
                    msg = f"wrap {gl} is a {kind}, not a sphere or cylinder"
                    refused.append((t, f"{kind} wrap geom", f"{el}: {msg}"))
                    continue
                side = int(round(prm))
                if side >= 0:
                    sl = _label("sidesite", site_names[side], side)
                    if m.site_bodyid[side] != m.geom_bodyid[obj]:
                        msg = (
                            f"{sl} is not on the body of its wrap {gl}: sidesites on another "
                            f"body are not supported"
                        )
                        refused.append((t, "sidesite on another body", f"{el}: {msg}"))
                        continue
                    # A sidesite inside the surface (a fixed point in the geom frame, same
                    # body) selects MuJoCo's inside wrapping: the Model derives it
                    # (`Model.wrap_inside`) from the same arrays.
                if obj not in surf_of:
                    surf_of[obj] = len(surf_of)
                path.append(PathElement("wrap", surf_of[obj], side))
            else:
                refused.append((t, f"wrap type {wt}", f"{el}: wrap type {wt} is not supported"))
        tendons.append(tuple(path))
    if refused:
        fail(refused[0][2] + _more(refused[1:], tendon_names))

    geoms = list(surf_of)
    gtype = {int(G.mjGEOM_SPHERE): "sphere", int(G.mjGEOM_CYLINDER): "cylinder"}
    try:
        return Model(
            body_parent=[-1] + [int(p) for p in m.body_parentid[1:]],
            body_pos=m.body_pos,
            body_quat=m.body_quat,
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
            fixed_coef=coefs,
            body_names=body_names,
            jnt_names=jnt_names,
            site_names=site_names,
            wrap_names=[geom_names[g] for g in geoms],
            tendon_names=tendon_names,
        )
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from e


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
