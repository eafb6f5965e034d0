"""`save_mjcf`: write a `Model` as MuJoCo MJCF (issue 9, item 4).

The file holds what the `Model` holds: the body tree (``pos``, ``quat``), the joints (type, anchor
``pos``, ``axis``, ``ref`` = qpos0 of hinges and slides, ``range`` where limited), the sites
(``pos``, ``quat``), the wrap surfaces as cylinder / sphere geoms (``size``, ``pos``, ``quat``; no
contacts) and the tendons (spatial: sites, wrap geoms with their sidesites, spools with ``turns`` =
`Model.spool_angle` / 2 pi (MuJoCo compiles it back to the same winding angle), pulleys with their
divisors, nonzero `Model.path_capstan` as ``capstan``; fixed: ``<fixed>`` with each joint's
``coef``), in the model's order, with ``<compiler angle="radian"/>``; mocap bodies
(`Model.body_mocap`) with ``mocap="true"`` at their ``pos`` / ``quat`` (MuJoCo's default mocap
pose). MuJoCo compiles it to the same kinematics and the same ten_length / ten_J as the `Model`
where MuJoCo's memoryless wrap is the carried one (tests/test_save_mjcf.py), so a wrapjax model can
be simulated and viewed in MuJoCo.

What a `Model` does not hold is written as nominal values, documented here: every body other
than the world gets an ``<inertial>`` of mass `NOMINAL_MASS` and diagonal inertia
`NOMINAL_INERTIA` (a `Model` has no inertia; MuJoCo needs one for moving bodies); a cylinder's
half-length (MuJoCo's wrap treats the cylinder as infinite, like the kernel) is chosen to cover
the sites of the cylinder's own body (at least twice the radius); site sizes and tendon widths
scale with the model; a tendon with capstan friction gets ``stiffness`` `NOMINAL_STIFFNESS`
(MuJoCo compiles capstan friction only on a tendon with a stiffness or an actuator; a `Model`
has no tendon dynamics, and the stiffness changes no length or ten_J). MuJoCo's reference
configuration of a ball joint is the identity and that of a free joint its body's pose; a
`Model`'s `qpos0` entries of those joints (which the kinematics never uses) are not written.

Refused with a ValueError naming the body / joint / tendon: a body order that is not MuJoCo's
(depth first, children in order: MuJoCo would renumber bodies, joints and qpos); a free joint on
a body that is not a child of the world (MuJoCo: "free joint can only be used on top level"); a
limited ball joint whose range does not start at 0 (MuJoCo requires it). A sidesite inside its
wrap surface is written like any other: MuJoCo then wraps inside, as the `Model` does
(`Model.wrap_inside`, the same test on the same numbers). A model with traced arrays (inside
`jit`) is a TypeError.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np

from wrapjax._src.tree.model import Model

__all__ = ["NOMINAL_INERTIA", "NOMINAL_MASS", "NOMINAL_STIFFNESS", "mjcf_xml", "save_mjcf"]

NOMINAL_MASS = 1.0
NOMINAL_INERTIA = 1e-3
NOMINAL_STIFFNESS = 1.0


def _num(x: Any) -> str:
    """Shortest text that reads back as the same float64."""
    v = float(x)
    if v == 0.0:
        return "0"
    return repr(v)


def _vec(v: Any) -> str:
    return " ".join(_num(c) for c in np.asarray(v, dtype=float).reshape(-1))


def _unique_names(names: tuple[str, ...], prefix: str) -> list[str]:
    """The model's names where they are non-empty and unique, else `prefix{i}` (1-based)."""
    seen: dict[str, int] = {}
    for n in names:
        seen[n] = seen.get(n, 0) + 1
    out: list[str] = []
    used: set[str] = set()
    for i, n in enumerate(names):
        name = n if n and seen[n] == 1 else ""
        if not name:
            k = i + 1
            name = f"{prefix}{k}"
            while name in used or name in seen:
                k += len(names)
                name = f"{prefix}{k}"
        used.add(name)
        out.append(name)
    return out


def _concrete(model: Model) -> dict[str, np.ndarray]:
    import jax

    arrays = {}
    for k in (
        "body_pos body_quat jnt_axis jnt_pos jnt_range qpos0 site_pos site_quat wrap_pos "
        "wrap_quat wrap_radius pulley_divisor path_capstan fixed_coef spool_angle"
    ).split():
        v = getattr(model, k)
        if isinstance(v, jax.core.Tracer):
            raise TypeError(
                f"model.{k}: save_mjcf needs concrete arrays (call it outside jit/grad/vmap)"
            )
        arrays[k] = np.asarray(v, dtype=np.float64)
    return arrays


def _quat_mat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z],
        ]
    )


def _children(model: Model) -> list[list[int]]:
    kids: list[list[int]] = [[] for _ in range(model.nbody)]
    for b in range(1, model.nbody):
        kids[model.body_parent[b]].append(b)
    return kids


def _check(model: Model, arr: dict[str, np.ndarray]) -> None:
    kids = _children(model)
    order: list[int] = []
    stack = [0]
    while stack:
        b = stack.pop()
        order.append(b)
        stack.extend(reversed(kids[b]))
    for i, b in enumerate(order):
        if b != i:
            raise ValueError(
                f"body {i + 1} ({model.body_names[i]!r}): the model's bodies are not in MuJoCo's "
                f"order (depth first, children in index order; body {b + 1} "
                f"({model.body_names[b]!r}) comes at position {i + 1}); MuJoCo would renumber "
                "bodies, joints and qpos: reorder the model's bodies"
            )
    for j, t in enumerate(model.jnt_type):
        label = f"joint {j + 1} ({model.jnt_names[j]!r})"
        b = model.jnt_body[j]
        if t == "free" and model.body_parent[b] != 0:
            raise ValueError(
                f"{label}: a free joint on body {model.body_names[b]!r}, which is not a child of "
                "the world: MuJoCo allows free joints only at the top level"
            )
        if t == "ball" and model.jnt_limited[j] and arr["jnt_range"][j, 0] != 0.0:
            raise ValueError(
                f"{label}: a limited ball joint's range must start at 0 in MuJoCo, got "
                f"{arr['jnt_range'][j].tolist()}"
            )


def mjcf_xml(model: Model, *, name: str = "wrapjax") -> str:
    """The MJCF text of a `Model` (see the module doc for what is written).

    Args:
        model: the model (concrete arrays).
        name: the ``<mujoco model=...>`` name.

    Returns:
        The XML text (UTF-8 safe, names escaped).

    Raises:
        TypeError: if `model` is not a `Model` or holds traced arrays.
        ValueError: for features MuJoCo cannot express the same way (module doc), naming the
            body, joint or tendon.
    """
    if not isinstance(model, Model):
        raise TypeError(f"model: expected a wrapjax.Model, got {type(model).__name__}")
    arr = _concrete(model)
    _check(model, arr)
    body_n = _unique_names(model.body_names, "body")
    body_n[0] = "world"
    jnt_n = _unique_names(model.jnt_names, "joint")
    site_n = _unique_names(model.site_names, "site")
    wrap_n = _unique_names(model.wrap_names, "wrap")
    ten_n = _unique_names(model.tendon_names, "tendon")

    pts = [arr["body_pos"], arr["site_pos"], arr["wrap_pos"], arr["wrap_radius"][:, None]]
    scale = max([float(np.max(np.abs(p))) for p in pts if p.size] + [1e-3])
    site_size = 0.01 * scale
    qadr = model.jnt_qposadr
    kids = _children(model)
    joints_of: list[list[int]] = [[] for _ in range(model.nbody)]
    for j, b in enumerate(model.jnt_body):
        joints_of[b].append(j)
    sites_of: list[list[int]] = [[] for _ in range(model.nbody)]
    for s, b in enumerate(model.site_body):
        sites_of[b].append(s)
    wraps_of: list[list[int]] = [[] for _ in range(model.nbody)]
    for g, b in enumerate(model.wrap_body):
        wraps_of[b].append(g)

    def joint_xml(j: int) -> str:
        t = model.jnt_type[j]
        nm = quoteattr(jnt_n[j])
        if t == "free":
            return f"<freejoint name={nm}/>"
        attrs = [f'type="{t}"', f'pos="{_vec(arr["jnt_pos"][j])}"']
        if t in ("hinge", "slide"):
            attrs.append(f'axis="{_vec(arr["jnt_axis"][j])}"')
            attrs.append(f'ref="{_num(arr["qpos0"][qadr[j]])}"')
        if model.jnt_limited[j]:
            attrs.append(f'limited="true" range="{_vec(arr["jnt_range"][j])}"')
        else:
            attrs.append('limited="false"')
        return f"<joint name={nm} " + " ".join(attrs) + "/>"

    def geom_xml(g: int) -> str:
        r = float(arr["wrap_radius"][g])
        if model.wrap_type[g] == "sphere":
            size = _num(r)
        else:
            Rg = _quat_mat(arr["wrap_quat"][g])
            b = model.wrap_body[g]
            z = [
                abs(float((Rg.T @ (arr["site_pos"][s] - arr["wrap_pos"][g]))[2]))
                for s in sites_of[b]
            ]
            half = max(z + [0.0]) + r
            size = f"{_num(r)} {_num(max(half, 2.0 * r))}"
        return (
            f'<geom name={quoteattr(wrap_n[g])} type="{model.wrap_type[g]}" size="{size}" '
            f'pos="{_vec(arr["wrap_pos"][g])}" quat="{_vec(arr["wrap_quat"][g])}" '
            'contype="0" conaffinity="0" group="1" rgba="0.6 0.6 0.8 0.5"/>'
        )

    def site_xml(s: int) -> str:
        return (
            f'<site name={quoteattr(site_n[s])} pos="{_vec(arr["site_pos"][s])}" '
            f'quat="{_vec(arr["site_quat"][s])}" size="{_num(site_size)}"/>'
        )

    lines: list[str] = []

    def emit_contents(b: int, ind: str) -> None:
        for g in wraps_of[b]:
            lines.append(ind + geom_xml(g))
        for s in sites_of[b]:
            lines.append(ind + site_xml(s))
        for c in kids[b]:
            emit_body(c, ind)

    def emit_body(b: int, ind: str) -> None:
        mocap = ' mocap="true"' if model.body_mocap[b] else ""
        lines.append(
            f'{ind}<body name={quoteattr(body_n[b])} pos="{_vec(arr["body_pos"][b])}" '
            f'quat="{_vec(arr["body_quat"][b])}"{mocap}>'
        )
        inner = ind + "  "
        i3 = _num(NOMINAL_INERTIA)
        lines.append(
            f'{inner}<inertial pos="0 0 0" mass="{_num(NOMINAL_MASS)}" '
            f'diaginertia="{i3} {i3} {i3}"/>'
        )
        for j in joints_of[b]:
            lines.append(inner + joint_xml(j))
        emit_contents(b, inner)
        lines.append(f"{ind}</body>")

    out = [
        f"<mujoco model={quoteattr(name)}>",
        '  <compiler angle="radian" autolimits="false"/>',
        "  <worldbody>",
    ]
    emit_contents(0, "    ")
    out += lines
    out.append("  </worldbody>")
    if model.ntendon:
        out.append("  <tendon>")
        width = _num(0.003 * scale)
        adr = 0
        fixed = iter(model.fixed_elements)  # the joint elements, in path order
        spools = iter(model.spool_segments)  # the spools, in path order
        for t, path in enumerate(model.tendons):
            cap = arr["path_capstan"][adr : adr + len(path)]
            adr += len(path)
            if model.tendon_type[t] == "fixed":
                out.append(f"    <fixed name={quoteattr(ten_n[t])}>")
                for e in path:
                    c = _num(arr["fixed_coef"][next(fixed).coef])
                    out.append(f'      <joint joint={quoteattr(jnt_n[e.index])} coef="{c}"/>')
                out.append("    </fixed>")
                continue
            stiff = f' stiffness="{_num(NOMINAL_STIFFNESS)}"' if np.any(cap) else ""
            out.append(f'    <spatial name={quoteattr(ten_n[t])} width="{width}"{stiff}>')
            for e, c in zip(path, cap, strict=True):
                mu = f' capstan="{_num(c)}"' if c else ""
                if e.kind == "site":
                    out.append(f"      <site site={quoteattr(site_n[e.index])}{mu}/>")
                elif e.kind == "wrap":
                    side = f" sidesite={quoteattr(site_n[e.sidesite])}" if e.sidesite >= 0 else ""
                    out.append(f"      <geom geom={quoteattr(wrap_n[e.index])}{side}{mu}/>")
                elif e.kind == "spool":
                    turns = _num(arr["spool_angle"][next(spools).spool] / (2.0 * np.pi))
                    out.append(f'      <geom geom={quoteattr(wrap_n[e.index])} turns="{turns}"/>')
                else:
                    d = _num(arr["pulley_divisor"][e.index])
                    out.append(f'      <pulley divisor="{d}"/>')
            out.append("    </spatial>")
        out.append("  </tendon>")
    out.append("</mujoco>")
    return "\n".join(out) + "\n"


def save_mjcf(model: Model, path: Any, *, name: str = "wrapjax") -> Path:
    """Writes `model` as an MJCF file that MuJoCo loads (see the module doc).

    Args:
        model: the model (concrete arrays).
        path: the file to write (created or replaced; its folder must exist).
        name: the ``<mujoco model=...>`` name.

    Returns:
        The path written.

    Raises:
        TypeError: for a `path` that is not a str / PathLike, or a model that is not a concrete
            `Model`.
        IsADirectoryError: if `path` is a folder.
        FileNotFoundError: if the folder of `path` does not exist.
        ValueError: for features MuJoCo cannot express the same way (module doc).
    """
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path: expected a file path (str or PathLike), got {type(path).__name__}")
    p = Path(path)
    if p.is_dir():
        raise IsADirectoryError(f"{p}: is a folder; save_mjcf needs a file path")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise FileNotFoundError(f"{p}: its folder {parent} does not exist")
    text = mjcf_xml(model, name=name)
    p.write_text(text, encoding="utf-8")
    return p
