"""Reading and writing robots (and their initial wrap state) as TOML files.

Format (lengths in the file's unit, angles in rad unless the key ends in `_deg`)::

    [robot]
    name = "paper"        # optional
    units = "cm"          # optional, informational
    a = 1.0
    L = 100.0             # optional link length

    [[cable]]
    P = [39.0, 0.0, 0.0]
    rA = 0.0              # or rA_deg = 0.0
    h = 14.2
    lam = -1              # optional initial direction (default 0)
    n = 0                 # optional initial revolutions, or wrap_angle = 4.738 (rad)
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from wrapjax._src.robot import Robot

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["load_robot", "load_initial", "save_robot", "InitialSpec"]

_TOP_KEYS = {"robot", "cable"}
_ROBOT_KEYS = {"name", "units", "a", "L"}
_CABLE_KEYS = {"P", "rA", "rA_deg", "h", "lam", "n", "wrap_angle"}

InitialSpec = dict  # {"lam": (m,), "n": (m,) or None, "wrap_angle": (m,) or None}


def _read(path: str | Path) -> tuple[dict, list[dict], str]:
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
    if "robot" not in doc:
        raise ValueError(f"{where}: missing table [robot]")
    if "cable" not in doc or not isinstance(doc["cable"], list) or not doc["cable"]:
        raise ValueError(f"{where}: missing [[cable]] entries (at least one)")
    rob = doc["robot"]
    unknown = set(rob) - _ROBOT_KEYS
    if unknown:
        raise ValueError(
            f"{where}: [robot]: unknown key(s) {sorted(unknown)}; "
            f"expected some of {sorted(_ROBOT_KEYS)}"
        )
    if "a" not in rob:
        raise ValueError(f"{where}: [robot]: missing key 'a' (cylinder radius)")
    cables = doc["cable"]
    for i, c in enumerate(cables):
        unknown = set(c) - _CABLE_KEYS
        if unknown:
            raise ValueError(
                f"{where}: cable[{i}]: unknown key(s) {sorted(unknown)}; "
                f"expected some of {sorted(_CABLE_KEYS)}"
            )
        for key in ("P", "h"):
            if key not in c:
                raise ValueError(f"{where}: cable[{i}]: missing key '{key}'")
        if ("rA" in c) == ("rA_deg" in c):
            raise ValueError(f"{where}: cable[{i}]: give exactly one of 'rA' (rad) or 'rA_deg'")
        if "n" in c and "wrap_angle" in c:
            raise ValueError(f"{where}: cable[{i}]: give 'n' or 'wrap_angle', not both")
    return rob, cables, where


def load_robot(path: str | Path, dtype: Any = None) -> Robot:
    """Loads a `Robot` from a TOML file (format in this module's docstring).

    Raises:
        ValueError: unknown or missing keys (naming file, table and key), or any invalid
            parameter (see `Robot`).
    """
    rob, cables, where = _read(path)
    P = [c["P"] for c in cables]
    rA = [c["rA"] if "rA" in c else math.radians(c["rA_deg"]) for c in cables]
    h = [c["h"] for c in cables]
    try:
        return Robot(a=rob["a"], P=P, rA=rA, h=h, L=rob.get("L"), dtype=dtype)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from exc


def load_initial(path: str | Path) -> InitialSpec:
    """The initial wrap state given in a robot file: `{"lam", "n", "wrap_angle"}`.

    `lam` defaults to 0 per cable. If any cable gives `wrap_angle`, `wrap_angle` is an (m,)
    array (0 for free cables, and every wrapped cable must give it) and `n` is None;
    otherwise `n` is an (m,) array (default 0). Pass the result to `initial_state`.
    """
    _, cables, where = _read(path)
    lam = np.array([c.get("lam", 0) for c in cables])
    if any("wrap_angle" in c for c in cables):
        missing = [
            i for i, c in enumerate(cables) if c.get("lam", 0) != 0 and "wrap_angle" not in c
        ]
        if missing:
            raise ValueError(
                f"{where}: cable[{missing[0]}]: wrapped cable needs 'wrap_angle' "
                "when other cables give one"
            )
        return {
            "lam": lam,
            "n": None,
            "wrap_angle": np.array([float(c.get("wrap_angle", 0.0)) for c in cables]),
        }
    return {"lam": lam, "n": np.array([c.get("n", 0) for c in cables]), "wrap_angle": None}


def save_robot(
    robot: Robot,
    path: str | Path,
    *,
    lam: Any = None,
    n: Any = None,
    wrap_angle: Any = None,
    name: str | None = None,
    units: str | None = None,
) -> None:
    """Writes `robot` (and optionally an initial state) as a TOML file `load_robot` reads."""
    import tomli_w

    rob: dict[str, Any] = {}
    if name is not None:
        rob["name"] = name
    if units is not None:
        rob["units"] = units
    rob["a"] = float(np.asarray(robot.a))
    if robot.L is not None:
        rob["L"] = float(np.asarray(robot.L))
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
