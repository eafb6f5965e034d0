"""Reading and writing robots (and their initial wrap state) as TOML files.

Format (lengths in the file's `units`, angles in rad unless the key ends in `_deg`; cables are
numbered from 1 in the order of their `[[cable]]` tables, in every message)::

    [robot]
    name = "paper"        # optional label
    units = "cm"          # optional length unit (labels and files; nothing is converted)
    a = 1.0
    L = 100.0             # optional link length
    cable_diameter = 0.2  # optional diameter of the cables (interference test), > 0

    [[cable]]
    P = [39.0, 0.0, 0.0]  # base point, world frame (at R = I the link points along world +z)
    rA = 0.0              # or rA_deg = 0.0
    h = 14.2
    lam = -1              # optional initial direction (default 0)
    n = 0                 # optional initial revolutions, or wrap_angle = 4.738 (rad)

Every value is type-checked when read (numbers are TOML integers or floats, never booleans or
strings; `lam` and `n` are integers; `name` and `units` strings; `cable_diameter` a finite
number > 0), and the error names the file,
the table (`[robot]` or `cable i`) and the key. `rA` of more than 2 pi in magnitude is accepted
with a warning (probably degrees written in the radian key).
"""

from __future__ import annotations

import math
import sys
import warnings
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from wrapjax._src.robot import Robot, validate_cable_diameter
from wrapjax._src.state import WrapState, WrapStateError, initial_state

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["load", "load_robot", "load_initial", "save_robot", "InitialSpec", "LoadedRobot"]

_TOP_KEYS = {"robot", "cable"}
_ROBOT_KEYS = {"name", "units", "a", "L", "cable_diameter"}
_CABLE_KEYS = {"P", "rA", "rA_deg", "h", "lam", "n", "wrap_angle"}

InitialSpec = dict  # {"lam": (m,), "n": (m,) or None, "wrap_angle": (m,) or None}


class LoadedRobot(NamedTuple):
    """A robot file loaded in one call (`load`).

    Attributes:
        robot: the `Robot` (with the file's `name` and `units`).
        state: the file's initial `WrapState` at `R0` ((m,) fields).
        R0: (3, 3) float64 link-to-world rotation the state is built at (identity by default:
            the link along world +z).
        path: the file.
    """

    robot: Robot
    state: WrapState
    R0: np.ndarray
    path: Path


def _describe(value: Any) -> str:
    """A TOML value as a message names it ("the string '105'", "the boolean true", ...)."""
    if isinstance(value, bool):
        return f"the boolean {str(value).lower()}"
    if isinstance(value, str):
        return f"the string {value!r}"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return f"an array {value!r}"
    if isinstance(value, (int, float)):
        return repr(value)
    return f"{value!r} ({type(value).__name__})"


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _check_number(ctx: str, key: str, value: Any, *, nonneg: bool = False) -> None:
    if not _is_number(value):
        raise ValueError(f"{ctx}: key '{key}': expected a number, got {_describe(value)}")
    if not math.isfinite(value):
        raise ValueError(f"{ctx}: key '{key}': expected a finite number, got {value!r}")
    if nonneg and value < 0:
        raise ValueError(f"{ctx}: key '{key}': expected a number >= 0, got {value!r}")


def _check_point(ctx: str, key: str, value: Any) -> None:
    expect = f"{ctx}: key '{key}': expected 3 numbers [x, y, z]"
    if not isinstance(value, list):
        raise ValueError(f"{expect}, got {_describe(value)}")
    if len(value) != 3:
        raise ValueError(f"{expect}, got {len(value)} value(s) {value!r}")
    for k, v in enumerate(value):
        if not _is_number(v):
            kind = "a boolean" if isinstance(v, bool) else _describe(v)
            raise ValueError(f"{expect}, got {value!r} (element {k + 1} is {kind})")
        if not math.isfinite(v):
            raise ValueError(f"{expect}, got {value!r} (element {k + 1} is not finite)")


def _check_int(ctx: str, key: str, value: Any, allowed: str, ok) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not ok(value):
        raise ValueError(
            f"{ctx}: key '{key}': expected an integer {allowed}, got {_describe(value)}"
        )


def _check_string(ctx: str, key: str, value: Any) -> None:
    if not isinstance(value, str):
        raise ValueError(f"{ctx}: key '{key}': expected a string, got {_describe(value)}")
    if not value.strip():
        raise ValueError(f"{ctx}: key '{key}': expected a non-empty string, got {value!r}")


def _read(path: str | Path) -> tuple[dict, list[dict], str]:
    """The file's [robot] table and [[cable]] tables, with every key and value checked."""
    path = Path(path)
    where = str(path)
    try:
        with path.open("rb") as f:
            doc = tomllib.load(f)
    except FileNotFoundError:
        raise FileNotFoundError(f"{where}: no such robot file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{where}: not valid TOML ({exc})") from exc
    unknown = set(doc) - _TOP_KEYS
    if unknown:
        raise ValueError(
            f"{where}: unknown top-level key(s) {sorted(unknown)}; expected {sorted(_TOP_KEYS)}"
        )
    if "robot" not in doc or not isinstance(doc["robot"], dict):
        raise ValueError(f"{where}: missing table [robot]")
    cables = doc.get("cable")
    if not isinstance(cables, list) or not cables or not all(isinstance(c, dict) for c in cables):
        raise ValueError(f"{where}: missing [[cable]] tables (at least one)")
    rob = doc["robot"]
    ctx = f"{where}: [robot]"
    unknown = set(rob) - _ROBOT_KEYS
    if unknown:
        raise ValueError(
            f"{ctx}: unknown key(s) {sorted(unknown)}; expected some of {sorted(_ROBOT_KEYS)}"
        )
    if "a" not in rob:
        raise ValueError(f"{ctx}: missing key 'a' (cylinder radius)")
    _check_number(ctx, "a", rob["a"])
    if "L" in rob:
        _check_number(ctx, "L", rob["L"])
    if "cable_diameter" in rob:
        _check_number(ctx, "cable_diameter", rob["cable_diameter"])
        if not rob["cable_diameter"] > 0:
            raise ValueError(
                f"{ctx}: key 'cable_diameter': expected a diameter > 0, got "
                f"{rob['cable_diameter']!r}"
            )
    for key in ("name", "units"):
        if key in rob:
            _check_string(ctx, key, rob[key])
    for i, c in enumerate(cables):
        ctx = f"{where}: cable {i + 1}"
        unknown = set(c) - _CABLE_KEYS
        if unknown:
            raise ValueError(
                f"{ctx}: unknown key(s) {sorted(unknown)}; expected some of {sorted(_CABLE_KEYS)}"
            )
        for key in ("P", "h"):
            if key not in c:
                raise ValueError(f"{ctx}: missing key '{key}'")
        if ("rA" in c) == ("rA_deg" in c):
            raise ValueError(f"{ctx}: give exactly one of 'rA' (rad) or 'rA_deg'")
        if "n" in c and "wrap_angle" in c:
            raise ValueError(f"{ctx}: give 'n' or 'wrap_angle', not both")
        _check_point(ctx, "P", c["P"])
        for key in ("rA", "rA_deg", "h"):
            if key in c:
                _check_number(ctx, key, c[key])
        if "wrap_angle" in c:
            _check_number(ctx, "wrap_angle", c["wrap_angle"], nonneg=True)
        if "lam" in c:
            _check_int(ctx, "lam", c["lam"], "-1, 0 or 1", lambda v: v in (-1, 0, 1))
        if "n" in c:
            _check_int(ctx, "n", c["n"], ">= 0", lambda v: v >= 0)
    return rob, cables, where


def load_robot(path: str | Path, dtype: Any = None) -> Robot:
    """Loads a `Robot` (with its `name` and `units`) from a TOML file (format above).

    Warns (UserWarning) for an `rA` of more than 2 pi in magnitude: probably degrees in the
    radian key (use `rA_deg`).

    Raises:
        ValueError: unknown or missing keys, values of the wrong type (naming file, table or
            cable, and key), or any invalid parameter (see `Robot`).
    """
    rob, cables, where = _read(path)
    for i, c in enumerate(cables):
        if "rA" in c and abs(c["rA"]) > 2 * math.pi:
            warnings.warn(
                f"{where}: cable {i + 1}: rA = {c['rA']:g} rad is more than 2 pi in magnitude; "
                f"if it is in degrees, write rA_deg = {c['rA']:g}",
                UserWarning,
                stacklevel=2,
            )
    P = [[float(v) for v in c["P"]] for c in cables]
    rA = [float(c["rA"]) if "rA" in c else math.radians(c["rA_deg"]) for c in cables]
    h = [float(c["h"]) for c in cables]
    L = None if "L" not in rob else float(rob["L"])
    try:
        return Robot(
            a=float(rob["a"]),
            P=P,
            rA=rA,
            h=h,
            L=L,
            dtype=dtype,
            name=rob.get("name"),
            units=rob.get("units"),
            cable_diameter=None if "cable_diameter" not in rob else float(rob["cable_diameter"]),
        )
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from exc


def load_initial(path: str | Path) -> InitialSpec:
    """The initial wrap state given in a robot file: `{"lam", "n", "wrap_angle"}`.

    `lam` defaults to 0 per cable. If any cable gives `wrap_angle`, `wrap_angle` is an (m,)
    array (0 for free cables, and every wrapped cable must give it) and `n` is None;
    otherwise `n` is an (m,) array (default 0). Pass the result to `initial_state`, or use
    `load`, which does both and names the file and key in its errors.
    """
    _, cables, where = _read(path)
    lam = np.array([c.get("lam", 0) for c in cables], dtype=np.int64)
    if any("wrap_angle" in c for c in cables):
        missing = [
            i for i, c in enumerate(cables) if c.get("lam", 0) != 0 and "wrap_angle" not in c
        ]
        if missing:
            raise ValueError(
                f"{where}: cable {missing[0] + 1}: wrapped cable needs 'wrap_angle' "
                "when other cables give one"
            )
        return {
            "lam": lam,
            "n": None,
            "wrap_angle": np.array([float(c.get("wrap_angle", 0.0)) for c in cables]),
        }
    return {
        "lam": lam,
        "n": np.array([c.get("n", 0) for c in cables], dtype=np.int64),
        "wrap_angle": None,
    }


def load(path: str | Path, R0: Any = None, *, dtype: Any = None) -> LoadedRobot:
    """Loads a robot file and builds its initial wrap state, in one call.

    `load_robot`, `load_initial` and `initial_state` together, with every error naming the
    file, the cable (from 1) and the key to change. The file's state (`lam` and `n` or
    `wrap_angle` per cable) is taken to hold at `R0`.

    Args:
        path: the TOML robot file.
        R0: (3, 3) link-to-world rotation of the first pose (default identity: the link's
            axis along world +z; a file written for a y-up rig gives a different robot).
        dtype: float dtype of the robot and state (default: JAX's default float).

    Returns:
        `LoadedRobot(robot, state, R0, path)`; `robot, state = wrapjax.load(path)[:2]`.

    Raises:
        ValueError: see `load_robot`, `load_initial` and `initial_state`.
    """
    path = Path(path)
    where = str(path)
    robot = load_robot(path, dtype=dtype)
    spec = load_initial(path)
    R0a = np.eye(3) if R0 is None else np.asarray(R0, dtype=np.float64)
    try:
        state = initial_state(robot, R0a, spec["lam"], spec["n"], wrap_angle=spec["wrap_angle"])
    except WrapStateError as exc:
        if exc.key == "R0":
            raise ValueError(f"{where}: the R0 given to load: {exc}") from exc
        hint = ""
        if exc.cable is not None and exc.key in _CABLE_KEYS:
            hint = f" (change key '{exc.key}' of the [[cable]] table of cable {exc.cable + 1})"
        elif exc.key in _CABLE_KEYS:
            hint = f" (key '{exc.key}' of the [[cable]] tables)"
        raise ValueError(f"{where}: {exc}{hint}") from exc
    return LoadedRobot(robot=robot, state=state, R0=R0a, path=path)


def save_robot(
    robot: Robot,
    path: str | Path,
    *,
    lam: Any = None,
    n: Any = None,
    wrap_angle: Any = None,
    name: str | None = None,
    units: str | None = None,
    cable_diameter: float | None = None,
) -> None:
    """Writes `robot` (and optionally an initial state) as a TOML file `load_robot` reads.

    Args:
        robot: the robot; its `name` and `units` are written unless overridden.
        path: the file to write.
        lam, n, wrap_angle: optional (m,) initial state per cable (give `n` or `wrap_angle`).
        name, units: written instead of `robot.name` / `robot.units` when given.
        cable_diameter: written instead of `robot.cable_diameter` when given (checked: a
            finite number > 0).
    """
    import tomli_w

    name = robot.name if name is None else name
    units = robot.units if units is None else units
    if cable_diameter is None:
        cable_diameter = getattr(robot, "cable_diameter", None)
    else:
        cable_diameter = validate_cable_diameter(cable_diameter)
    rob: dict[str, Any] = {}
    if name is not None:
        rob["name"] = str(name)
    if units is not None:
        rob["units"] = str(units)
    rob["a"] = float(np.asarray(robot.a))
    if robot.L is not None:
        rob["L"] = float(np.asarray(robot.L))
    if cable_diameter is not None:
        rob["cable_diameter"] = float(cable_diameter)
    cables = []
    P, rA, h = (np.asarray(x, dtype=np.float64) for x in (robot.P, robot.rA, robot.h))
    for i in range(robot.m):
        c: dict[str, Any] = {"P": [float(v) for v in P[i]], "rA": float(rA[i]), "h": float(h[i])}
        if lam is not None:
            c["lam"] = int(np.asarray(lam)[i])
        if n is not None:
            c["n"] = int(np.asarray(n)[i])
        if wrap_angle is not None:
            c["wrap_angle"] = float(np.asarray(wrap_angle)[i])
        cables.append(c)
    Path(path).write_text(tomli_w.dumps({"robot": rob, "cable": cables}))
