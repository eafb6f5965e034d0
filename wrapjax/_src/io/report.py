"""Plain-data summaries of a rollout (used by the CLI and the notebooks)."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["summarize_rollout", "rollout_to_json", "format_summary"]


def summarize_rollout(x: Any, out) -> list[dict]:
    """Per cable: initial and final lam, n, wrap angle and length, and the state changes.

    Args:
        x: (T,) sample coordinate (e.g. theta_z in degrees).
        out: `RolloutOutput` of one trajectory.

    Returns:
        One dict per cable with keys `initial`, `final` (dicts of lam, n, wrap_angle_rad,
        length, valid) and `changes`: a list of `{"at": x, "from": [lam, n], "to": [lam, n]}`
        at the first sample of each new state.
    """
    x = np.asarray(x, dtype=np.float64)
    lam, n = np.asarray(out.lam), np.asarray(out.n)
    w = np.asarray(out.wrap_angle, dtype=np.float64)
    length = np.asarray(out.length, dtype=np.float64)
    valid = np.asarray(out.valid)
    cables = []
    for i in range(lam.shape[1]):

        def at(t, i=i):
            return {
                "lam": int(lam[t, i]),
                "n": int(n[t, i]),
                "wrap_angle_rad": float(w[t, i]),
                "length": float(length[t, i]),
                "valid": bool(valid[t, i]),
            }

        change = np.nonzero((np.diff(lam[:, i]) != 0) | (np.diff(n[:, i]) != 0))[0] + 1
        changes = [
            {
                "at": float(x[t]),
                "from": [int(lam[t - 1, i]), int(n[t - 1, i])],
                "to": [int(lam[t, i]), int(n[t, i])],
            }
            for t in change
        ]
        cables.append({"cable": i + 1, "initial": at(0), "final": at(-1), "changes": changes})
    return cables


def format_summary(cables: list[dict], xname: str = "theta_z", xunit: str = "deg") -> str:
    """A human-readable table of `summarize_rollout`'s result."""
    lines = [
        f"{'cable':>5} | {'':7} {'lam':>4} {'n':>3} {'wrap angle (rad)':>17} "
        f"{'length':>10} {'valid':>6}"
    ]
    for c in cables:
        for key in ("initial", "final"):
            s = c[key]
            lines.append(
                f"{c['cable']:>5} | {key:7} {s['lam']:>4} {s['n']:>3} "
                f"{s['wrap_angle_rad']:>17.4f} {s['length']:>10.4f} {str(s['valid']):>6}"
            )
        if c["changes"]:
            ch = ", ".join(
                f"(lam, n) {tuple(e['from'])} -> {tuple(e['to'])} at {xname} = {e['at']:g} {xunit}"
                for e in c["changes"]
            )
        else:
            ch = "none"
        lines.append(f"{'':>5} | changes: {ch}")
    return "\n".join(lines)


def rollout_to_json(x: Any, out, xname: str = "theta_z_deg") -> dict:
    """The whole trajectory as plain lists: `{xname: [...], "cables": [{lam, n, ...}, ...]}`."""
    lam, n = np.asarray(out.lam), np.asarray(out.n)
    w = np.asarray(out.wrap_angle, dtype=np.float64)
    length = np.asarray(out.length, dtype=np.float64)
    valid = np.asarray(out.valid)
    cables = [
        {
            "lam": lam[:, i].tolist(),
            "n": n[:, i].tolist(),
            "wrap_angle": w[:, i].tolist(),
            "length": length[:, i].tolist(),
            "valid": valid[:, i].tolist(),
        }
        for i in range(lam.shape[1])
    ]
    return {xname: np.asarray(x, dtype=np.float64).tolist(), "cables": cables}
