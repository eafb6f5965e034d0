"""Writes the stored reference maps of `tests/test_workspace_identical.py`.

The maps in tests/data/workspace_reference_*.npz were produced by this script on the code of
commit 00c5e14 (the workspace before the issue-11 speed-up: continuation through
`wrapjax.rollout` per line, enumerate through `pose_kinematics` per branch), float64, so
that the faster code is held to the same booleans and margins. Run from the repository root:

    python tests/make_workspace_reference.py

Cases: the paper robot (tilt grid, Table 4 state) and two random robots (4 cables with a
finite link, 5 cables: the interior-point closure), both modes, each plain and with tension
bounds, a link weight and a cable diameter together.
"""

from __future__ import annotations

import sys
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import wrapjax as wj  # noqa: E402

DATA = Path(__file__).parent / "data"
FIELDS = (
    "conventional",
    "wrapping",
    "recovered",
    "margin",
    "margin_conventional",
    "admissible",
    "interference_free",
    "feasible",
    "cables_clear",
    "lam",
    "n",
)


def random_robot(seed: int, m: int, finite: bool) -> wj.Robot:
    """m cables from a ring of base points to random attachments on a random radius."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(0.8, 1.5)
    ang = np.sort(rng.uniform(0, 2 * np.pi, m))
    rho = rng.uniform(20, 40, m)
    P = np.stack([rho * np.cos(ang), rho * np.sin(ang), rng.uniform(-5, 5, m)], 1)
    h = rng.uniform(10, 20, m)
    return wj.Robot(a=a, P=P, rA=rng.uniform(0, 2 * np.pi, m), h=h, L=25.0 if finite else None)


def cases():
    """(name, robot, grid, state0 or None) of every reference case."""
    paper = wj.paper_robot()
    return [
        (
            "paper",
            paper,
            wj.tilt_grid(np.linspace(-180, 180, 9), np.linspace(0, 75, 4), [-60.0, 0.0, 45.0]),
            wj.paper_initial_state(paper),
        ),
        (
            "rand4",
            random_robot(11, 4, True),
            wj.euler_grid(np.linspace(-150, 150, 7), np.linspace(-60, 60, 4), [-40.0, 0.0, 30.0]),
            None,
        ),
        (
            "rand5",
            random_robot(5, 5, False),
            wj.tilt_grid(np.linspace(-120, 160, 6), np.linspace(0, 50, 3), [-30.0, 20.0]),
            None,
        ),
    ]


def variants(m: int):
    """(name, extra workspace kwargs): plain, and bounds + weight + cable diameter."""
    full = dict(
        tension_bounds=(0.5, np.linspace(40.0, 60.0, m)),
        weight=wj.LinkWeight(mass=0.3, com=(0.0, 0.0, 12.0), gravity=(0.0, 0.0, -981.0)),
        cable_diameter=0.4,
    )
    return [("plain", {}), ("full", full)]


def compute(robot, grid, state0, mode, kw) -> dict:
    """The maps of one case as a dict of arrays (absent maps left out)."""
    extra = {} if mode == "enumerate" or state0 is None else dict(state0=state0)
    res = wj.workspace(robot, grid, mode=mode, progress=False, **extra, **kw)
    out = {}
    for f in FIELDS:
        v = getattr(res, f)
        if v is not None:
            out[f] = np.asarray(v)
    return out


def main() -> int:
    DATA.mkdir(exist_ok=True)
    for name, robot, grid, state0 in cases():
        for mode in ("continuation", "enumerate"):
            for vname, kw in variants(robot.m):
                maps = compute(robot, grid, state0, mode, kw)
                path = DATA / f"workspace_reference_{name}_{mode}_{vname}.npz"
                np.savez_compressed(path, **maps)
                print(path, {k: v.shape for k, v in maps.items()}, file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
