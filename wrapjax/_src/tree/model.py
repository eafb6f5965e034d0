"""`Model`: a kinematic tree with sites, wrap surfaces and spatial tendons, as a JAX pytree.

The model follows MuJoCo's conventions (mjModel's fields of the same names):

* body 0 is the world; every other body `i` has a parent `body_parent[i] < i` and a fixed
  offset from it, `body_pos[i]` (parent frame, length unit) and `body_quat[i]` (w, x, y, z);
* joints belong to bodies (`jnt_body`, non-decreasing: a body's joints are consecutive and
  composed in order); `jnt_type` in {"free", "ball", "slide", "hinge"}; `jnt_axis` (child body
  frame, unit); `jnt_pos` the joint's anchor in the child body frame; `qpos0` the reference
  configuration (hinge/slide angle/offset measured from it, as in MuJoCo);
* qpos: hinge angle (rad), slide offset (length), ball unit quaternion (w, x, y, z), free
  position (world) then unit quaternion; qvel: one entry per hinge/slide, the angular velocity
  in the child (local) frame for a ball, and for a free joint the world linear velocity then
  the local angular velocity;
* sites: `site_body`, `site_pos`, `site_quat` in the body frame;
* wrap surfaces: geoms of type "cylinder" (axis = local z) or "sphere": `wrap_body`,
  `wrap_pos`, `wrap_quat` (geom frame in the body frame), `wrap_radius`;
* tendons: each an ordered path of `PathElement`s, as MuJoCo's spatial tendons: sites, wrap
  surfaces between two sites (optionally with a sidesite, on any body), and pulleys that start a
  new branch whose lengths are divided by the pulley's divisor (`pulley_divisor`; a path may
  start with a pulley: its first branch is divided by it, as MuJoCo's mj_tendon does); or, as
  MuJoCo's fixed tendons, a path of "joint" elements only (hinge / slide joints), of length
  ``sum_k fixed_coef[k] * qpos[jnt_qposadr[joint_k]]`` (raw qpos: MuJoCo does not subtract
  qpos0) and constant ten_J, the coefficients at the joints' dofs. Spatial and fixed tendons
  mix in one model, in MuJoCo's tendon order; `fixed_coef` holds one coefficient per "joint"
  element, in tendon then path order (`Model.fixed_elements`). A spatial tendon may hold
  spools (MuJoCo's ``mjWRAP_SPOOL``): a "spool" element between two sites, the anchor (on the
  cylinder's body) and the fairlead (on a body the drum's hinge does not move), on a cylinder
  whose body's last joint is a hinge parallel to its axis; the tendon winds around it by any
  number of turns, counted from the hinge angle (`spool_angle`, `Model.spool_segments`, the
  formula in tendon/paths.py `_spool_path`); no carried state. `path_capstan` holds MuJoCo's
  capstan friction coefficient of each path element (data only: friction does not change the
  kinematics);
* mocap bodies (`body_mocap`): children of the world without joints whose pose is model data
  (MuJoCo's mocap_pos / mocap_quat), not a function of q: the `Model` holds them as fixed
  bodies at `body_pos` / `body_quat` (MuJoCo's default mocap pose, world frame). Whatever is
  attached below one (sites, surfaces, child bodies, tendons) follows that pose; to move it,
  change those leaves.

Arrays are the pytree's leaves (differentiable: body offsets, joint axes and anchors, site
positions, radii, ...); the structure (parents, joint types and addresses, tendon paths, names)
is static auxiliary data. All validation happens in the constructor; the pytree's unflatten
bypasses it so that JAX transformations can rebuild the model with tracers.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "JOINT_TYPES",
    "WRAP_TYPES",
    "FixedElement",
    "Model",
    "PathElement",
    "SpoolSegment",
    "StraightSegment",
    "WrapSegment",
]

JOINT_TYPES = ("free", "ball", "slide", "hinge")
WRAP_TYPES = ("cylinder", "sphere")
_NQ = {"free": 7, "ball": 4, "slide": 1, "hinge": 1}
_NV = {"free": 6, "ball": 3, "slide": 1, "hinge": 1}
# Unit quaternions and axes must be unit to this tolerance (MuJoCo's compiler normalises them).
_UNIT_TOL = 1e-9


class PathElement(NamedTuple):
    """One element of a tendon's path.

    Attributes:
        kind: "site", "wrap", "spool" or "pulley" (spatial tendons), or "joint" (fixed
            tendons: every element of a fixed tendon is a joint).
        index: site index ("site"), wrap-surface index ("wrap", and "spool": a cylinder the
            tendon winds around, MuJoCo's mjWRAP_SPOOL), pulley index into
            `Model.pulley_divisor` ("pulley") or joint index ("joint", a hinge or slide; its
            coefficient is the element's entry of `Model.fixed_coef`, see `fixed_elements`).
        sidesite: site index of the wrap's sidesite, -1 for none (only for "wrap").
    """

    kind: str
    index: int
    sidesite: int = -1


class StraightSegment(NamedTuple):
    """A straight piece of a tendon between two consecutive sites (static plan)."""

    tendon: int
    site0: int
    site1: int
    pulley: int  # index into pulley_divisor of the branch, -1 for divisor 1


class FixedElement(NamedTuple):
    """One "joint" element of a fixed tendon (static plan; `Model.fixed_elements`, the order
    of `Model.fixed_coef`)."""

    tendon: int
    joint: int
    coef: int  # index into fixed_coef


class SpoolSegment(NamedTuple):
    """An anchor -> spool -> fairlead piece of a tendon (static plan; `Model.spool_segments`,
    tendon then path order, the order of `Model.spool_angle`)."""

    tendon: int
    site0: int  # the anchor, on the drum's body
    surface: int  # the drum: a cylinder
    site1: int  # the fairlead
    joint: int  # the drum's hinge: the last joint of the cylinder's body
    spool: int  # index into spool_angle
    pulley: int


class WrapSegment(NamedTuple):
    """A site -> surface -> site piece of a tendon (static plan); the model's wraps are
    numbered in tendon, then path order (`Model.wrap_segments`)."""

    tendon: int
    site0: int
    surface: int
    site1: int
    sidesite: int
    pulley: int


_LEAVES = (
    "body_pos",
    "body_quat",
    "jnt_axis",
    "jnt_pos",
    "jnt_range",
    "qpos0",
    "site_pos",
    "site_quat",
    "wrap_pos",
    "wrap_quat",
    "wrap_radius",
    "pulley_divisor",
    "path_capstan",
    "fixed_coef",
    "spool_angle",
)
_STATIC = (
    "body_parent",
    "body_mocap",
    "jnt_type",
    "jnt_body",
    "jnt_limited",
    "site_body",
    "wrap_body",
    "wrap_type",
    "tendons",
    "wrap_inside",
    "body_names",
    "jnt_names",
    "site_names",
    "wrap_names",
    "tendon_names",
)


def _arr(x: Any, shape: tuple, name: str) -> jax.Array:
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as e:
        raise TypeError(f"{name}: expected a float array of shape {shape}, got {x!r}") from e
    if a.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))[0]
        raise ValueError(f"{name}: non-finite value at index {tuple(int(i) for i in bad)}")
    return jnp.asarray(a)


def _ints(x: Any, n: int, name: str, lo: int, hi: int) -> tuple[int, ...]:
    try:
        t = tuple(int(v) for v in x)
    except (TypeError, ValueError) as e:
        raise TypeError(f"{name}: expected {n} integers, got {x!r}") from e
    if len(t) != n:
        raise ValueError(f"{name}: expected {n} entries, got {len(t)}")
    for i, v in enumerate(t):
        if not lo <= v < hi:
            raise ValueError(f"{name}[{i}] = {v}: expected an index in [{lo}, {hi})")
    return t


def _names(x: Any, n: int, name: str, prefix: str) -> tuple[str, ...]:
    if x is None:
        return tuple(f"{prefix} {i + 1}" for i in range(n))
    t = tuple(str(v) for v in x)
    if len(t) != n:
        raise ValueError(f"{name}: expected {n} names, got {len(t)}")
    return t


def _check_unit(a: np.ndarray, name: str) -> None:
    if a.size == 0:
        return
    # Checked in float64 against a tolerance for the array's own precision: a unit quaternion
    # stored in float32 is unit only to ~1e-7.
    tol = max(_UNIT_TOL, 64 * float(np.finfo(a.dtype).eps)) if a.dtype.kind == "f" else _UNIT_TOL
    err = np.abs(np.linalg.norm(np.asarray(a, np.float64), axis=-1) - 1.0)
    i = int(np.argmax(err))
    if err[i] > tol:
        raise ValueError(f"{name}[{i}]: expected a unit vector, got norm {1.0 - err[i]:.12g}")


@dataclasses.dataclass(frozen=True, eq=False)
class Model:
    """A kinematic tree with sites, wrap surfaces and spatial tendons (see the module doc).

    Shapes: nbody bodies (body 0 = world), njnt joints, nq / nv generalised coordinates /
    velocities, nsite sites, nsurf wrap surfaces, npulley pulleys. Lengths in the model's unit,
    angles in rad, quaternions (w, x, y, z) unit.

    Attributes:
        body_pos: (nbody, 3) body offset in the parent frame (row 0 unused).
        body_quat: (nbody, 4) body orientation in the parent frame.
        jnt_axis: (njnt, 3) unit joint axes, child body frame (unused for ball/free).
        jnt_pos: (njnt, 3) joint anchors, child body frame.
        jnt_range: (njnt, 2) joint range (rad or length), meaningful where `jnt_limited`.
        qpos0: (nq,) reference configuration.
        site_pos, site_quat: (nsite, 3), (nsite, 4) site frames in their bodies.
        wrap_pos, wrap_quat: (nsurf, 3), (nsurf, 4) wrap-surface frames in their bodies.
        wrap_radius: (nsurf,) radii.
        pulley_divisor: (npulley,) divisors (> 0).
        path_capstan: (npath,) MuJoCo's capstan friction coefficient (``wrap_capstan``, >= 0)
            of every path element, tendon by tendon in path order (npath = the total path
            length; MuJoCo's "wraps" are path elements). Data only, not used by the
            kinematics: 0 on pulleys, on a tendon's first and last element and in tendons
            with pulleys (MuJoCo's rules).
        fixed_coef: (nfixed,) coefficients of the fixed tendons' joint elements (finite), in
            tendon then path order (`fixed_elements`); empty without fixed tendons.
        spool_angle: (nspool,) per spool (`spool_segments` order), MuJoCo's ``wrap_prm`` of
            it: the winding angle at qpos0 (rad, about the drum's hinge axis, from the fairlead
            to the anchor; ``turns`` = angle / 2 pi). At q the winding angle is the one
            congruent mod 2 pi to the geometric angle that lies within half a turn of
            ``spool_angle + (q_hinge - qpos0_hinge)`` (MuJoCo's rule); changing the anchor or
            fairlead leaves moves it continuously, as MuJoCo's mj_setConst does.
        body_parent: parent of each body (-1 for the world).
        body_mocap: per body, whether it is a mocap body (a child of the world without
            joints, fixed at its `body_pos` / `body_quat`; see the module doc).
        jnt_type, jnt_body, jnt_limited: per-joint type, body and whether limited.
        site_body, wrap_body, wrap_type: per-site body; per-surface body and type.
        tendons: per tendon, its path as a tuple of `PathElement` (spatial: sites, wraps,
            pulleys; fixed: joints only).
        wrap_inside: per wrap segment (`wrap_segments` order), whether it is one of MuJoCo's
            inside wraps: its sidesite is on the surface's body and inside the surface, ``|s| <
            radius`` with ``s`` the sidesite in the surface frame (kernels/inside.py). Derived by
            the constructor from the arrays (static: a transformed model keeps it). A sidesite
            on another body than its surface (MuJoCo's arm26 keeps them in the world body for
            cylinders on the moving arm) is read at each pose in the surface frame, as MuJoCo
            does, and always takes the outside rule: MuJoCo decides inside-ness per pose, and
            at a pose where such a sidesite lies inside the surface (MuJoCo then wraps inside)
            the memoryless state's ``ok`` is False there (the kernels' `check_sidesite`
            raises a ValueError instead where they run on concrete, untraced inputs).
            `load_mjcf` refuses one that is inside at qpos0.
        body_names, jnt_names, site_names, wrap_names, tendon_names: names for messages.
    """

    body_pos: jax.Array
    body_quat: jax.Array
    jnt_axis: jax.Array
    jnt_pos: jax.Array
    jnt_range: jax.Array
    qpos0: jax.Array
    site_pos: jax.Array
    site_quat: jax.Array
    wrap_pos: jax.Array
    wrap_quat: jax.Array
    wrap_radius: jax.Array
    pulley_divisor: jax.Array
    path_capstan: jax.Array
    fixed_coef: jax.Array
    spool_angle: jax.Array
    body_parent: tuple[int, ...]
    body_mocap: tuple[bool, ...]
    jnt_type: tuple[str, ...]
    jnt_body: tuple[int, ...]
    jnt_limited: tuple[bool, ...]
    site_body: tuple[int, ...]
    wrap_body: tuple[int, ...]
    wrap_type: tuple[str, ...]
    tendons: tuple[tuple[PathElement, ...], ...]
    wrap_inside: tuple[bool, ...]
    body_names: tuple[str, ...]
    jnt_names: tuple[str, ...]
    site_names: tuple[str, ...]
    wrap_names: tuple[str, ...]
    tendon_names: tuple[str, ...]

    def __init__(
        self,
        *,
        body_parent,
        body_pos,
        body_quat,
        body_mocap=None,
        jnt_type=(),
        jnt_body=(),
        jnt_axis=None,
        jnt_pos=None,
        jnt_range=None,
        jnt_limited=None,
        qpos0=None,
        site_body=(),
        site_pos=None,
        site_quat=None,
        wrap_type=(),
        wrap_body=(),
        wrap_pos=None,
        wrap_quat=None,
        wrap_radius=None,
        pulley_divisor=(),
        tendons=(),
        path_capstan=None,
        fixed_coef=(),
        spool_angle=(),
        body_names=None,
        jnt_names=None,
        site_names=None,
        wrap_names=None,
        tendon_names=None,
    ):
        """Validates and stores the model (fields as in the class docstring)."""
        s = object.__setattr__
        parent = tuple(int(p) for p in body_parent)
        nbody = len(parent)
        if nbody < 1 or parent[0] != -1:
            raise ValueError("body_parent: body 0 must be the world, with parent -1")
        for i in range(1, nbody):
            if not 0 <= parent[i] < i:
                raise ValueError(
                    f"body_parent[{i}] = {parent[i]}: expected a body before it, in [0, {i})"
                )
        s(self, "body_parent", parent)
        s(self, "body_names", _names(body_names, nbody, "body_names", "body"))
        s(self, "body_pos", _arr(body_pos, (nbody, 3), "body_pos"))
        s(self, "body_quat", _arr(body_quat, (nbody, 4), "body_quat"))
        _check_unit(np.asarray(self.body_quat), "body_quat")

        jt = tuple(str(t) for t in jnt_type)
        njnt = len(jt)
        for i, t in enumerate(jt):
            if t not in JOINT_TYPES:
                raise ValueError(f"jnt_type[{i}] = {t!r}: expected one of {JOINT_TYPES}")
        s(self, "jnt_type", jt)
        s(self, "jnt_names", _names(jnt_names, njnt, "jnt_names", "joint"))
        jb = _ints(jnt_body, njnt, "jnt_body", 1, max(nbody, 1))
        for i in range(1, njnt):
            if jb[i] < jb[i - 1]:
                raise ValueError(
                    f"jnt_body: joints must be grouped by body in body order "
                    f"(joint {self.jnt_names[i]!r} on body {jb[i]} after body {jb[i - 1]})"
                )
        for i, t in enumerate(jt):
            if t == "free":
                if sum(b == jb[i] for b in jb) != 1:
                    raise ValueError(
                        f"joint {self.jnt_names[i]!r}: a free joint must be its body's only joint"
                    )
        s(self, "jnt_body", jb)
        mocap = (False,) * nbody if body_mocap is None else tuple(bool(v) for v in body_mocap)
        if len(mocap) != nbody:
            raise ValueError(f"body_mocap: expected {nbody} entries, got {len(mocap)}")
        for i, is_mocap in enumerate(mocap):
            if not is_mocap:
                continue
            name = self.body_names[i]
            if i == 0 or parent[i] != 0:
                raise ValueError(
                    f"body_mocap[{i}] (body {name!r}): a mocap body must be a child of the world"
                )
            if i in jb:
                raise ValueError(
                    f"body_mocap[{i}] (body {name!r}): a mocap body cannot have joints"
                )
        s(self, "body_mocap", mocap)
        nq = sum(_NQ[t] for t in jt)
        z3 = np.zeros((njnt, 3))
        axis = _arr(
            np.tile([0.0, 0.0, 1.0], (njnt, 1)) if jnt_axis is None else jnt_axis,
            (njnt, 3),
            "jnt_axis",
        )
        for i, t in enumerate(jt):
            if t in ("hinge", "slide"):
                _check_unit(np.asarray(axis)[i : i + 1], f"jnt_axis (joint {self.jnt_names[i]!r})")
        s(self, "jnt_axis", axis)
        s(self, "jnt_pos", _arr(z3 if jnt_pos is None else jnt_pos, (njnt, 3), "jnt_pos"))
        rng = _arr(np.zeros((njnt, 2)) if jnt_range is None else jnt_range, (njnt, 2), "jnt_range")
        lim = (False,) * njnt if jnt_limited is None else tuple(bool(v) for v in jnt_limited)
        if len(lim) != njnt:
            raise ValueError(f"jnt_limited: expected {njnt} entries, got {len(lim)}")
        for i in range(njnt):
            if lim[i] and not float(rng[i, 0]) <= float(rng[i, 1]):
                raise ValueError(f"jnt_range (joint {self.jnt_names[i]!r}): lower > upper")
        s(self, "jnt_range", rng)
        s(self, "jnt_limited", lim)
        if qpos0 is None:
            q0 = []
            for t in jt:
                q0 += {"free": [0, 0, 0, 1, 0, 0, 0], "ball": [1, 0, 0, 0]}.get(t, [0])
            qpos0 = q0
        s(self, "qpos0", _arr(qpos0, (nq,), "qpos0"))

        nsite = len(tuple(site_body))
        s(self, "site_body", _ints(site_body, nsite, "site_body", 0, nbody))
        s(self, "site_names", _names(site_names, nsite, "site_names", "site"))
        s(
            self,
            "site_pos",
            _arr(np.zeros((nsite, 3)) if site_pos is None else site_pos, (nsite, 3), "site_pos"),
        )
        unit4 = np.tile([1.0, 0.0, 0.0, 0.0], (nsite, 1))
        s(
            self,
            "site_quat",
            _arr(unit4 if site_quat is None else site_quat, (nsite, 4), "site_quat"),
        )
        _check_unit(np.asarray(self.site_quat), "site_quat")

        wt = tuple(str(t) for t in wrap_type)
        nsurf = len(wt)
        s(self, "wrap_names", _names(wrap_names, nsurf, "wrap_names", "surface"))
        for i, t in enumerate(wt):
            if t not in WRAP_TYPES:
                raise ValueError(
                    f"wrap_type[{i}] = {t!r} (surface {self.wrap_names[i]!r}): expected one of "
                    f"{WRAP_TYPES}"
                )
        s(self, "wrap_type", wt)
        s(self, "wrap_body", _ints(wrap_body, nsurf, "wrap_body", 0, nbody))
        s(
            self,
            "wrap_pos",
            _arr(np.zeros((nsurf, 3)) if wrap_pos is None else wrap_pos, (nsurf, 3), "wrap_pos"),
        )
        unit4 = np.tile([1.0, 0.0, 0.0, 0.0], (nsurf, 1))
        s(
            self,
            "wrap_quat",
            _arr(unit4 if wrap_quat is None else wrap_quat, (nsurf, 4), "wrap_quat"),
        )
        _check_unit(np.asarray(self.wrap_quat), "wrap_quat")
        rad = _arr(wrap_radius if wrap_radius is not None else np.zeros(0), (nsurf,), "wrap_radius")
        for i in range(nsurf):
            if not float(rad[i]) > 0:
                raise ValueError(
                    f"wrap_radius[{i}] (surface {self.wrap_names[i]!r}) = {float(rad[i])}: "
                    f"expected > 0"
                )
        s(self, "wrap_radius", rad)
        npul = len(tuple(np.asarray(pulley_divisor, dtype=float).reshape(-1)))
        div = _arr(np.asarray(pulley_divisor, dtype=float).reshape(-1), (npul,), "pulley_divisor")
        for i in range(npul):
            if not float(div[i]) > 0:
                raise ValueError(f"pulley_divisor[{i}] = {float(div[i])}: expected > 0")
        s(self, "pulley_divisor", div)

        paths = tuple(tuple(PathElement(*e) for e in path) for path in tendons)
        s(self, "tendon_names", _names(tendon_names, len(paths), "tendon_names", "tendon"))
        for t, path in enumerate(paths):
            _check_path(self, t, path, nsite, nsurf, npul)
        s(self, "tendons", paths)
        s(self, "path_capstan", _capstan(self, path_capstan))
        s(self, "fixed_coef", _fixed_coef(self, fixed_coef))
        s(self, "spool_angle", _spool_angle(self, spool_angle))
        s(self, "wrap_inside", _wrap_inside(self))

    # ----- sizes -----------------------------------------------------------------------
    @property
    def nbody(self) -> int:
        return len(self.body_parent)

    @property
    def njnt(self) -> int:
        return len(self.jnt_type)

    @property
    def nq(self) -> int:
        return sum(_NQ[t] for t in self.jnt_type)

    @property
    def nv(self) -> int:
        return sum(_NV[t] for t in self.jnt_type)

    @property
    def nsite(self) -> int:
        return len(self.site_body)

    @property
    def ntendon(self) -> int:
        return len(self.tendons)

    @property
    def nwrap(self) -> int:
        """Number of wrap segments (site -> surface -> site pieces) over all tendons."""
        return len(self.wrap_segments)

    @property
    def jnt_qposadr(self) -> tuple[int, ...]:
        return tuple(int(v) for v in np.cumsum([0] + [_NQ[t] for t in self.jnt_type])[:-1])

    @property
    def jnt_dofadr(self) -> tuple[int, ...]:
        return tuple(int(v) for v in np.cumsum([0] + [_NV[t] for t in self.jnt_type])[:-1])

    @property
    def straight_segments(self) -> tuple[StraightSegment, ...]:
        return _plan(self)[0]

    @property
    def wrap_segments(self) -> tuple[WrapSegment, ...]:
        return _plan(self)[1]

    @property
    def spool_segments(self) -> tuple[SpoolSegment, ...]:
        return _plan(self)[2]

    @property
    def fixed_elements(self) -> tuple[FixedElement, ...]:
        """The joint elements of the fixed tendons, tendon then path order (`fixed_coef`'s)."""
        out = []
        for t, path in enumerate(self.tendons):
            for e in path:
                if e.kind == "joint":
                    out.append(FixedElement(t, int(e.index), len(out)))
        return tuple(out)

    @property
    def tendon_type(self) -> tuple[str, ...]:
        """Per tendon, "fixed" (a path of joints) or "spatial"."""
        return tuple(
            "fixed" if path and path[0].kind == "joint" else "spatial" for path in self.tendons
        )

    def tendon_label(self, t: int) -> str:
        """User-facing name of tendon `t` (0-based in, 1-based out when unnamed)."""
        name = self.tendon_names[t]
        return f"tendon {t + 1}" + (f" ({name!r})" if name and name != f"tendon {t + 1}" else "")

    def __repr__(self) -> str:
        """A few lines of counts (never the arrays): name (if any), bodies, joints by type,
        nq / nv, sites, tendons (spatial / fixed: a tendon whose path has a "joint" element is
        fixed), wrap segments by surface type (and MuJoCo's inside wraps), pulleys, and the
        leaves' dtype. Reads only static data and dtypes, so it also works on a traced model."""
        name = getattr(self, "name", None)
        title = "Model" + (f" {name!r}" if name else "")
        dtypes = sorted({str(getattr(x, "dtype", type(x).__name__)) for x in _flatten(self)[0]})

        def counts(items, order) -> str:
            items = list(items)
            keys = [k for k in order if k in items] + sorted(set(items) - set(order))
            return ", ".join(f"{k} {items.count(k)}" for k in keys)

        fixed = sum(any(e.kind == "joint" for e in path) for path in self.tendons)
        ws = self.wrap_segments
        kinds = [self.wrap_type[w.surface] for w in ws]
        inside = sum(bool(v) for v in self.wrap_inside)
        pulleys = sum(e.kind == "pulley" for path in self.tendons for e in path)
        spools = len(self.spool_segments)
        lines = [
            f"{title} ({'/'.join(dtypes)})",
            f"  bodies: {self.nbody} (world included), sites: {self.nsite}",
            f"  joints: {self.njnt}"
            + (f" ({counts(self.jnt_type, JOINT_TYPES)})" if self.njnt else "")
            + f", nq {self.nq}, nv {self.nv}",
            f"  tendons: {self.ntendon} (spatial {self.ntendon - fixed}, fixed {fixed})",
            f"  wraps: {len(ws)}"
            + (f" ({counts(kinds, WRAP_TYPES)}; inside {inside})" if ws else "")
            + f" on {len(self.wrap_type)} surfaces, pulleys: {pulleys}"
            + (f", spools: {spools}" if spools else ""),
        ]
        return "\n".join(lines)

    __str__ = __repr__


def _check_fixed_path(model: Model, t: int, path) -> None:
    label = model.tendon_label(t)
    if not path:
        raise ValueError(f"{label}: a fixed tendon needs at least one joint")
    for k, e in enumerate(path):
        where = f"{label}, element {k + 1}"
        if e.kind != "joint":
            raise ValueError(
                f"{where}: kind {e.kind!r} in a fixed tendon (a tendon whose path starts with a "
                "joint): every element of a fixed tendon must be a joint"
            )
        j = int(e.index)
        if not 0 <= j < model.njnt:
            raise ValueError(f"{where}: joint index {j} outside [0, {model.njnt})")
        if model.jnt_type[j] not in ("hinge", "slide"):
            raise ValueError(
                f"{where}: joint {model.jnt_names[j]!r} is a {model.jnt_type[j]} joint; a fixed "
                "tendon's joints must be hinge or slide joints"
            )
        if int(e.sidesite) != -1:
            raise ValueError(f"{where}: a joint element has no sidesite, got {e.sidesite}")


def _fixed_coef(model: Model, coef) -> jax.Array:
    """The validated (nfixed,) coefficients of the fixed tendons' joint elements."""
    fe = model.fixed_elements
    try:
        a = np.asarray(coef, dtype=float).reshape(-1)
    except (TypeError, ValueError) as e:
        raise TypeError(f"fixed_coef: expected {len(fe)} floats, got {coef!r}") from e
    if a.size != len(fe):
        raise ValueError(
            f"fixed_coef: expected {len(fe)} coefficients (one per joint element of the fixed "
            f"tendons), got {a.size}"
        )
    k_in: dict[int, int] = {}
    for f in fe:
        k_in[f.tendon] = k_in.get(f.tendon, 0) + 1
        if not np.isfinite(a[f.coef]):
            raise ValueError(
                f"{model.tendon_label(f.tendon)}, element {k_in[f.tendon]} (joint "
                f"{model.jnt_names[f.joint]!r}): non-finite coefficient {float(a[f.coef])}"
            )
    return jnp.asarray(a)


def _check_path(model: Model, t: int, path, nsite: int, nsurf: int, npul: int) -> None:
    if path and path[0].kind == "joint":
        _check_fixed_path(model, t, path)
        return
    label = model.tendon_label(t)
    if len(path) < 2:
        raise ValueError(f"{label}: a spatial tendon needs at least two path elements")
    for k, e in enumerate(path):
        where = f"{label}, element {k + 1}"
        if e.kind not in ("site", "wrap", "spool", "pulley"):
            hint = (
                " (a joint belongs to a fixed tendon, whose elements are all joints)"
                if e.kind == "joint"
                else ""
            )
            raise ValueError(
                f"{where}: kind {e.kind!r} not in ('site', 'wrap', 'spool', 'pulley'){hint}"
            )
        hi = {"site": nsite, "wrap": nsurf, "spool": nsurf, "pulley": npul}[e.kind]
        if not 0 <= int(e.index) < hi:
            raise ValueError(f"{where}: {e.kind} index {e.index} outside [0, {hi})")
        if e.kind == "wrap":
            if not -1 <= int(e.sidesite) < nsite:
                raise ValueError(f"{where}: sidesite {e.sidesite} outside [-1, {nsite})")
            prev = path[k - 1].kind if k > 0 else None
            nxt = path[k + 1].kind if k + 1 < len(path) else None
            if prev != "site" or nxt != "site":
                raise ValueError(f"{where}: a wrap surface must sit between two sites")
        if e.kind == "spool":
            _check_spool(model, where, path, k)
        if e.kind == "pulley":
            # MuJoCo accepts a pulley first: it divides the first branch (mj_tendon).
            if k == len(path) - 1:
                raise ValueError(f"{where}: a pulley cannot end a tendon")
            if path[k + 1].kind != "site" or (k > 0 and path[k - 1].kind != "site"):
                raise ValueError(f"{where}: a pulley must sit between two sites")
            if k == 0 and len(path) < 3:
                raise ValueError(f"{where}: a pulley must be followed by two sites")
    first = path[1] if path[0].kind == "pulley" else path[0]
    if first.kind != "site" or path[-1].kind != "site":
        raise ValueError(f"{label}: a spatial tendon must start and end with a site")


def _drum_joint(model: Model, body: int) -> int:
    """The last joint of `body` (-1 for none): a spool's hinge."""
    js = [j for j, b in enumerate(model.jnt_body) if b == body]
    return js[-1] if js else -1


def _moves_with(model: Model, b: int, top: int) -> bool:
    """Body b is `top` or below it (moved by top's joints)."""
    while b > 0:
        if b == top:
            return True
        b = model.body_parent[b]
    return b == top


def _check_spool(model: Model, where: str, path, k: int) -> None:
    """MuJoCo's requirements on a spool (mjWRAP_SPOOL) without idlers: anchor site, spool,
    fairlead site; a cylinder whose body's last joint is a hinge parallel to its axis; the
    anchor on that body, off the axis; the fairlead on a body the hinge does not move."""
    prev = path[k - 1] if k > 0 else None
    nxt = path[k + 1] if k + 1 < len(path) else None
    if prev is None or prev.kind != "site" or nxt is None or nxt.kind != "site":
        raise ValueError(
            f"{where}: a spool must sit between two sites, the anchor and the fairlead (a "
            "spool followed by idlers, MuJoCo's spool wrapping chain, is not supported)"
        )
    if int(prev.index) >= model.nsite or int(nxt.index) >= model.nsite:
        return  # the site indices are refused by the caller
    if int(path[k].sidesite) != -1:
        raise ValueError(f"{where}: a spool has no sidesite, got {path[k].sidesite}")
    g = int(path[k].index)
    gname = model.wrap_names[g]
    if model.wrap_type[g] != "cylinder":
        raise ValueError(
            f"{where}: spool surface {gname!r} is a {model.wrap_type[g]}, not a cylinder"
        )
    body = model.wrap_body[g]
    j = _drum_joint(model, body)
    if j < 0 or model.jnt_type[j] != "hinge":
        raise ValueError(
            f"{where}: spool {gname!r}: the last joint of its body {model.body_names[body]!r} "
            "must be a hinge (the drum's)"
        )
    Rg = _quat_mat(np.asarray(model.wrap_quat[g], np.float64))
    axis = np.asarray(model.jnt_axis[j], np.float64)
    if np.linalg.norm(np.cross(axis, Rg[:, 2])) > 1e-6:
        raise ValueError(
            f"{where}: spool {gname!r}: the hinge {model.jnt_names[j]!r} is not parallel to "
            "the cylinder's axis"
        )
    a = int(prev.index)
    if model.site_body[a] != body:
        raise ValueError(
            f"{where}: spool {gname!r}: the anchor {model.site_names[a]!r} must be on the "
            f"drum's body {model.body_names[body]!r}"
        )
    rel = Rg.T @ (
        np.asarray(model.site_pos[a], np.float64) - np.asarray(model.wrap_pos[g], np.float64)
    )
    if not np.hypot(rel[0], rel[1]) > 0:
        raise ValueError(
            f"{where}: spool {gname!r}: the anchor {model.site_names[a]!r} lies on the "
            "cylinder's axis"
        )
    f = int(nxt.index)
    if _moves_with(model, model.site_body[f], body):
        raise ValueError(
            f"{where}: spool {gname!r}: the fairlead {model.site_names[f]!r} is on body "
            f"{model.body_names[model.site_body[f]]!r}, which the drum's hinge moves"
        )


def _spool_angle(model: Model, x) -> jax.Array:
    """The validated (nspool,) winding angles of the spools at qpos0 (finite)."""
    n = len(model.spool_segments)
    try:
        a = np.asarray(x, dtype=float).reshape(-1)
    except (TypeError, ValueError) as e:
        raise TypeError(f"spool_angle: expected {n} floats, got {x!r}") from e
    if a.size != n:
        raise ValueError(f"spool_angle: expected {n} angles (one per spool), got {a.size}")
    for sp in model.spool_segments:
        if not np.isfinite(a[sp.spool]):
            raise ValueError(
                f"spool_angle[{sp.spool}] ({model.tendon_label(sp.tendon)}, spool "
                f"{model.wrap_names[sp.surface]!r}): non-finite value {float(a[sp.spool])}"
            )
    return jnp.asarray(a)


def _plan(model: Model):
    """Static segment plan of all tendons, following MuJoCo's mj_tendon traversal."""
    straight: list[StraightSegment] = []
    wraps: list[WrapSegment] = []
    spools: list[SpoolSegment] = []
    for t, path in enumerate(model.tendons):
        if path and path[0].kind == "joint":  # a fixed tendon: no segments
            continue
        pulley = -1
        j = 0
        while j < len(path) - 1:
            e0, e1 = path[j], path[j + 1]
            if e0.kind == "pulley" or e1.kind == "pulley":
                if e0.kind == "pulley":
                    pulley = e0.index
                j += 1
                continue
            if e1.kind == "wrap":
                wraps.append(
                    WrapSegment(t, e0.index, e1.index, path[j + 2].index, e1.sidesite, pulley)
                )
                j += 2
            elif e1.kind == "spool":
                g = int(e1.index)
                joint = _drum_joint(model, model.wrap_body[g])
                spools.append(
                    SpoolSegment(t, e0.index, g, path[j + 2].index, joint, len(spools), pulley)
                )
                j += 2
            else:
                straight.append(StraightSegment(t, e0.index, e1.index, pulley))
                j += 1
    return tuple(straight), tuple(wraps), tuple(spools)


def _capstan(model: Model, x) -> jax.Array:
    """Validated `path_capstan` (zeros when None): finite, >= 0, and 0 where MuJoCo allows no
    capstan friction (pulleys, a tendon's end elements, tendons with pulleys, fixed tendons)."""
    n = sum(len(p) for p in model.tendons)
    c = _arr(np.zeros(n) if x is None else np.asarray(x, dtype=float).reshape(-1), (n,),
             "path_capstan")  # fmt: skip
    vals = np.asarray(c, np.float64)
    k = 0
    for t, path in enumerate(model.tendons):
        has_pulley = any(e.kind == "pulley" for e in path)
        for j, e in enumerate(path):
            v = float(vals[k + j])
            where = f"path_capstan[{k + j}] ({model.tendon_label(t)}, element {j + 1})"
            if v < 0:
                raise ValueError(f"{where} = {v}: expected >= 0")
            bad = e.kind in ("pulley", "joint", "spool") or j in (0, len(path) - 1)
            if v and (bad or has_pulley):
                raise ValueError(
                    f"{where} = {v}: MuJoCo allows capstan friction only on the interior sites "
                    "and wrap surfaces (not spools) of a spatial tendon without pulleys"
                )
        k += len(path)
    return c


def _quat_mat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of the quaternion q = (w, x, y, z), normalised (NumPy, float64)."""
    w, x, y, z = (float(v) for v in np.asarray(q, np.float64) / np.linalg.norm(q))
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _wrap_inside(model: Model) -> tuple[bool, ...]:
    """Per wrap segment: its sidesite is on the surface's body and inside the surface (MuJoCo's
    test in mju_wrap: the 3D distance of the sidesite from the surface's centre, in the surface
    frame, below the radius; for a cylinder too)."""
    out = []
    for w in _plan(model)[1]:
        inside = False
        if w.sidesite >= 0 and model.site_body[w.sidesite] == model.wrap_body[w.surface]:
            g = w.surface
            R = _quat_mat(np.asarray(model.wrap_quat[g], np.float64))
            rel = R.T @ (
                np.asarray(model.site_pos[w.sidesite], np.float64)
                - np.asarray(model.wrap_pos[g], np.float64)
            )
            inside = bool(np.linalg.norm(rel) < float(model.wrap_radius[g]))
        out.append(inside)
    return tuple(out)


def _flatten(m: Model):
    return tuple(getattr(m, k) for k in _LEAVES), tuple(getattr(m, k) for k in _STATIC)


def _unflatten(aux, leaves) -> Model:
    m = object.__new__(Model)
    for k, v in zip(_LEAVES, leaves, strict=True):
        object.__setattr__(m, k, v)
    for k, v in zip(_STATIC, aux, strict=True):
        object.__setattr__(m, k, v)
    return m


jax.tree_util.register_pytree_node(Model, _flatten, _unflatten)
