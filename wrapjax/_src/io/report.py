"""Plain-data summaries of a rollout (used by the CLI and the notebooks)."""

from __future__ import annotations

import json
from typing import IO, Any

import numpy as np

__all__ = [
    "summarize_rollout",
    "rollout_to_json",
    "format_summary",
    "CABLE_FIELDS",
    "EXTRA_FIELDS",
    "cable_columns",
    "format_csv_rows",
    "write_json_columns",
]

# Per-cable output columns, in this order for each cable i (1-based): `length_i` (robot
# units), `wrap_angle_i` (rad), `lam_i`, `n_i`, `valid_i` (0/1), then the requested extras.
CABLE_FIELDS = ("length", "wrap_angle", "lam", "n", "valid")
# RolloutOutput field -> CSV column stems: the helix pitch (length unit per rad), the leave
# point B_i (world frame) and d length_i / d omega (omega: world-frame angular velocity of
# the link, length unit per rad).
EXTRA_FIELDS = {
    "pitch": ("pitch",),
    "leave_point": ("leave_x", "leave_y", "leave_z"),
    "jacobian": ("jacobian_x", "jacobian_y", "jacobian_z"),
}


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
            "cable": i + 1,
            "lam": lam[:, i].tolist(),
            "n": n[:, i].tolist(),
            "wrap_angle": w[:, i].tolist(),
            "length": length[:, i].tolist(),
            "valid": valid[:, i].tolist(),
        }
        for i in range(lam.shape[1])
    ]
    return {xname: np.asarray(x, dtype=np.float64).tolist(), "cables": cables}


def cable_columns(out, extras: tuple[str, ...] = ()) -> tuple[list[str], list[np.ndarray]]:
    """The per-cable CSV columns of a rollout (or a chunk of one).

    Args:
        out: a `RolloutOutput` with (T, m) / (T, m, 3) fields (NumPy or JAX arrays).
        extras: names among `EXTRA_FIELDS` to add after each cable's `CABLE_FIELDS`.

    Returns:
        `(names, columns)`: names like `length_1`, `jacobian_x_2` (cables numbered from 1)
        and the matching (T,) NumPy arrays.
    """
    for e in extras:
        if e not in EXTRA_FIELDS:
            raise ValueError(f"extras: unknown field {e!r}; expected some of {list(EXTRA_FIELDS)}")
    arrays = {f: np.asarray(getattr(out, f)) for f in (*CABLE_FIELDS, *extras)}
    names: list[str] = []
    cols: list[np.ndarray] = []
    for i in range(arrays["length"].shape[1]):
        for f in CABLE_FIELDS:
            names.append(f"{f}_{i + 1}")
            cols.append(arrays[f][:, i])
        for f in extras:
            a = arrays[f][:, i]
            for k, stem in enumerate(EXTRA_FIELDS[f]):
                names.append(f"{stem}_{i + 1}")
                cols.append(a if a.ndim == 1 else a[:, k])
    return names, cols


def _cell_strings(col: np.ndarray) -> list[str]:
    """The text of each value: integers (and booleans as 0/1) as integers, floats as Python's
    shortest round-trip repr (via the C JSON encoder, one call per column)."""
    col = np.asarray(col)
    if col.dtype == bool or np.issubdtype(col.dtype, np.integer):
        col = col.astype(np.int64)
        if col.size:
            lo, hi = int(col.min()), int(col.max())
            if hi - lo < 4096:  # lam, n, valid: look the few texts up
                table = np.array([str(v) for v in range(lo, hi + 1)], dtype=object)
                return table[col - lo].tolist()
        values = col.tolist()
    else:
        values = col.astype(np.float64).tolist()
    if not values:
        return []
    return json.dumps(values)[1:-1].split(", ")


def format_csv_rows(columns: list[np.ndarray]) -> str:
    """CSV text (one line per sample, each ending with a newline) of equal-length columns.

    Vectorised: each column is converted to text in one call and the rows are joined in C;
    floats are written exactly (shortest repr that reads back to the same float64).
    """
    if not columns or len(columns[0]) == 0:
        return ""
    cells = [_cell_strings(c) for c in columns]
    return "\n".join(map(",".join, zip(*cells, strict=True))) + "\n"


def write_json_columns(f: IO[str], doc: dict) -> None:
    """Writes `doc` as `json.dump` would (default separators), converting NumPy arrays with
    `.tolist()` one value at a time, so that a large document is never built as one object.

    Values may be NumPy arrays, lists of dicts of arrays (the `cables`), or plain JSON values.
    Non-finite floats are refused (ValueError) rather than written as invalid JSON.
    """

    def dump(v) -> None:
        if isinstance(v, dict):
            f.write("{")
            for k, (key, val) in enumerate(v.items()):
                f.write(("" if k == 0 else ", ") + json.dumps(key) + ": ")
                dump(val)
            f.write("}")
        elif isinstance(v, list | tuple) and any(isinstance(e, dict) for e in v):
            f.write("[")
            for k, e in enumerate(v):
                if k:
                    f.write(", ")
                dump(e)
            f.write("]")
        elif isinstance(v, np.ndarray):
            a = v.astype(np.float64) if np.issubdtype(v.dtype, np.floating) else v
            f.write(json.dumps(a.tolist(), allow_nan=False))
        else:
            f.write(json.dumps(v, allow_nan=False))

    dump(doc)
