"""`load_qpos_csv`: a joint trajectory (one MuJoCo qpos a row) from a CSV file, for a `Model`.

Format: comma-separated UTF-8 (a BOM is ignored), `#` comments and blank lines skipped, as
`load_trajectory` (wrapjax/_src/io/trajectory_csv.py). The first line is a header when none of
its cells is a number. Without a header every row holds nq numbers in MuJoCo's qpos order.
Every error names the file, the line (1-based) and, where it applies, the column (1-based,
with its header name).
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np

from wrapjax._src.io.trajectory_csv import _cells, _content_lines, _is_number
from wrapjax._src.tendon.analysis import QPOS_SUFFIX, JointTrajectory
from wrapjax._src.tree.model import Model

__all__ = ["QUAT_TOL", "QposRangeWarning", "load_qpos_csv"]

QUAT_TOL = 1e-3  # a quaternion in a trajectory file must be unit to this, then normalised


def _column_map(model):
    """lower-case header name -> (qpos index, factor to qpos units, joint index)."""
    cols: dict[str, tuple[int, float, int]] = {}
    for i in range(model.nq):
        cols[f"qpos{i}"] = (i, 1.0, -1)
        cols[f"qpos_{i}"] = (i, 1.0, -1)
    for j, t in enumerate(model.jnt_type):
        name, adr = model.jnt_names[j], model.jnt_qposadr[j]
        if not name or name == f"joint {j + 1}":
            continue
        if t in ("hinge", "slide"):
            cols[name.lower()] = (adr, 1.0, j)
            if t == "hinge":
                cols[f"{name}_rad".lower()] = (adr, 1.0, j)
                cols[f"{name}_deg".lower()] = (adr, math.pi / 180.0, j)
        else:
            for i, s in enumerate(QPOS_SUFFIX[t]):
                cols[f"{name}_{s}".lower()] = (adr + i, 1.0, j)
    return cols


class QposRangeWarning(UserWarning):
    """A limited joint's value in a trajectory file lies outside its `jnt_range`."""


def load_qpos_csv(path: str | Path, model: Model) -> JointTrajectory:
    """Reads a joint trajectory (one sample a row) for `model`.

    Format: comma-separated UTF-8 (a BOM is ignored), `#` comments and blank lines skipped.
    The first line is a header when none of its cells is a number. Without a header every row
    holds nq numbers in MuJoCo's qpos order. A header names the columns (any order, case
    ignored): a hinge or slide joint by its name (qpos units: rad or length unit; `JOINT_deg`
    in degrees), a ball joint's `JOINT_qw, JOINT_qx, JOINT_qy, JOINT_qz`, a free joint's
    `JOINT_x, JOINT_y, JOINT_z` and quaternion, `qpos<i>` for qpos index i (0-based), and an
    optional `time` (or `t`); joints not named keep their qpos0. Quaternions are normalised
    (they must be unit to 1e-3). Errors name the file, line (1-based) and column. A limited
    joint outside its range is kept, with a `QposRangeWarning` naming the joint and the line.

    Args:
        path: the CSV file.
        model: the `Model` whose qpos the rows hold.

    Returns:
        A `JointTrajectory` with one piece (B = 1): Q (1, T, nq), x the time column (or the
        sample index), xlabel "time" (or "sample"), time (T,) or None, path the file.
    """
    if not isinstance(model, Model):
        raise TypeError(f"model: expected a wrapjax.Model, got {type(model).__name__}")
    where = str(path)
    raw = Path(path).read_bytes()
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{where}: not UTF-8 text ({exc.reason} at byte {exc.start})") from exc
    lines = list(_content_lines(text))
    if not lines:
        raise ValueError(f"{where}: no samples (the file is empty or only comments)")
    first_no, first = lines[0]
    cells = _cells(first)
    header = not any(_is_number(c) for c in cells)
    q0 = np.asarray(model.qpos0, dtype=np.float64)
    time_col = None
    if header:
        cmap = _column_map(model)
        targets: list[tuple[int, float]] = []
        seen: dict[int, str] = {}
        joints_given: dict[int, set[int]] = {}
        for c, name in enumerate(cells):
            low = name.lower()
            if low in ("time", "t", "time_s"):
                if time_col is not None:
                    raise ValueError(f"{where}: line {first_no}, column {c + 1}: a second time")
                time_col = c
                targets.append((-1, 1.0))
                continue
            if low not in cmap:
                raise ValueError(
                    f"{where}: line {first_no}, column {c + 1} ({name!r}): not a joint of the "
                    f"model; expected hinge/slide joint names {_one_dof_names(model)}, JOINT_qw.. "
                    f"for ball/free joints, qpos0..qpos{model.nq - 1} or time"
                )
            i, f, j = cmap[low]
            if i in seen:
                raise ValueError(
                    f"{where}: line {first_no}, column {c + 1} ({name!r}): qpos {i} already "
                    f"given by column {seen[i]!r}"
                )
            seen[i] = name
            targets.append((i, f))
            jj = j if j >= 0 else _joint_of_qpos(model, i)
            joints_given.setdefault(jj, set()).add(i)
        for j, given in joints_given.items():
            t, adr = model.jnt_type[j], model.jnt_qposadr[j]
            if t in ("ball", "free"):
                quat = set(range(adr + (3 if t == "free" else 0), adr + (7 if t == "free" else 4)))
                if given & quat and not quat <= given:
                    raise ValueError(
                        f"{where}: line {first_no}: {t} joint {model.jnt_names[j]!r}: give all "
                        f"four quaternion columns (qw, qx, qy, qz) or none"
                    )
        data_lines = lines[1:]
        ncol = len(cells)
    else:
        targets = [(i, 1.0) for i in range(model.nq)]
        data_lines = lines
        ncol = model.nq
    if not data_lines:
        raise ValueError(f"{where}: no samples after the header")
    T = len(data_lines)
    vals = np.empty((T, ncol))
    line_of = np.empty(T, dtype=int)
    for r, (no, content) in enumerate(data_lines):
        row = _cells(content)
        if len(row) != ncol:
            what = "the header's" if header else f"nq = {model.nq} (qpos order, no header)"
            raise ValueError(f"{where}: line {no}: {len(row)} columns, expected {ncol} ({what})")
        for c, cell in enumerate(row):
            try:
                v = float(cell)
            except ValueError:
                col = f" ({cells[c]!r})" if header else ""
                raise ValueError(
                    f"{where}: line {no}, column {c + 1}{col}: {cell!r} is not a number"
                ) from None
            if not math.isfinite(v):
                raise ValueError(f"{where}: line {no}, column {c + 1}: non-finite value {cell!r}")
            vals[r, c] = v
        line_of[r] = no
    Q = np.repeat(q0[None], T, axis=0)
    for c, (i, f) in enumerate(targets):
        if i >= 0:
            Q[:, i] = vals[:, c] * f
    time = vals[:, time_col] if time_col is not None else None
    if time is not None and T > 1 and not np.all(np.diff(time) > 0):
        k = int(np.argmax(~(np.diff(time) > 0))) + 1
        raise ValueError(f"{where}: line {line_of[k]}: time is not strictly increasing")
    _normalise_quaternions(model, Q, where, line_of)
    _warn_out_of_range(model, Q, where, line_of)
    x = time if time is not None else np.arange(T, dtype=np.float64)
    return JointTrajectory(
        Q[None], np.array([-1]), x[None], ["time" if time is not None else "sample"], time, where
    )


def _one_dof_names(model) -> list[str]:
    return [
        n for n, t in zip(model.jnt_names, model.jnt_type, strict=True) if t in ("hinge", "slide")
    ]


def _joint_of_qpos(model, i: int) -> int:
    adr = model.jnt_qposadr
    return max(j for j in range(model.njnt) if adr[j] <= i)


def _normalise_quaternions(model, Q, where, line_of) -> None:
    for j, t in enumerate(model.jnt_type):
        if t not in ("ball", "free"):
            continue
        a = model.jnt_qposadr[j] + (3 if t == "free" else 0)
        n = np.linalg.norm(Q[:, a : a + 4], axis=1)
        bad = np.abs(n - 1.0) > QUAT_TOL
        if bad.any():
            r = int(np.argmax(bad))
            raise ValueError(
                f"{where}: line {line_of[r]}: joint {model.jnt_names[j]!r}: quaternion norm "
                f"{n[r]:.6g}, expected 1 (to {QUAT_TOL:g})"
            )
        Q[:, a : a + 4] /= n[:, None]


def _warn_out_of_range(model, Q, where, line_of) -> None:
    rng = np.asarray(model.jnt_range, dtype=np.float64)
    for j, t in enumerate(model.jnt_type):
        if t not in ("hinge", "slide") or not model.jnt_limited[j]:
            continue
        v = Q[:, model.jnt_qposadr[j]]
        out = (v < rng[j, 0] - 1e-12) | (v > rng[j, 1] + 1e-12)
        if out.any():
            r = int(np.argmax(out))
            warnings.warn(
                f"{where}: joint {model.jnt_names[j]!r} outside its range "
                f"[{rng[j, 0]:g}, {rng[j, 1]:g}] on {int(out.sum())} rows (first: line "
                f"{line_of[r]}, {v[r]:g})",
                QposRangeWarning,
                stacklevel=3,
            )
