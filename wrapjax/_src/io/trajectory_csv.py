"""Reading trajectories (one link orientation a row) from CSV files.

Format: comma-separated, UTF-8 (a byte-order mark is ignored), `#` starts a comment to the
end of the line, blank lines are skipped. The first non-blank line is a header when none of
its cells is a number; a first line where some cells are numbers and some are not is an
error (a typo), never a header. Header names are matched case-insensitively, in any order:

* ZYX Euler angles `yaw`, `pitch`, `roll` (degrees; also `yaw_deg`, ... or `yaw_rad`, ...):
  `R = Rz(yaw) Ry(pitch) Rx(roll)`;
* a quaternion `qw`, `qx`, `qy`, `qz` (scalar first; normalised, zero refused);
* a rotation matrix `r11`, `r12`, ..., `r33` (row-major, `r12` = row 1, column 2; checked
  orthonormal with det +1 to `TRAJECTORY_MATRIX_TOL`, then projected onto SO(3));
* optionally a time column `time` (or `t`, `time_s`), strictly increasing.

A file without a header has three columns yaw, pitch, roll (degrees), by position. Every
error names the file, the line (1-based, as an editor counts) and, where it applies, the
column (1-based, with its header name).
"""

from __future__ import annotations

import csv
import io
import math
import warnings
from pathlib import Path
from typing import NamedTuple

import numpy as np

from wrapjax._src.numerics import QUATERNION_MIN_NORM, TRAJECTORY_MATRIX_TOL

__all__ = ["Trajectory", "load_trajectory", "ACCEPTED_COLUMNS", "euler_zyx_deg_numpy"]

_EULER = ("yaw", "pitch", "roll")
_QUAT = ("qw", "qx", "qy", "qz")
_MATRIX = tuple(f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))
_KINDS = {"euler_zyx_deg": _EULER, "quaternion_wxyz": _QUAT, "matrix": _MATRIX}
_KIND_WORDS = {
    "euler_zyx_deg": "ZYX Euler angles",
    "quaternion_wxyz": "quaternion",
    "matrix": "rotation matrix",
}

# lower-case header name -> (canonical column name, base name, kind, factor to the base unit)
_NAMES: dict[str, tuple[str, str, str, float]] = {}
for _b in _EULER:
    _NAMES[_b] = (f"{_b}_deg", _b, "euler_zyx_deg", 1.0)
    _NAMES[f"{_b}_deg"] = (f"{_b}_deg", _b, "euler_zyx_deg", 1.0)
    _NAMES[f"{_b}_rad"] = (f"{_b}_rad", _b, "euler_zyx_deg", 180.0 / math.pi)
for _b in _QUAT:
    _NAMES[_b] = (_b, _b, "quaternion_wxyz", 1.0)
for _b in _MATRIX:
    _NAMES[_b] = (_b, _b, "matrix", 1.0)
for _b in ("time", "t", "time_s"):
    _NAMES[_b] = ("time", "time", "time", 1.0)

ACCEPTED_COLUMNS = tuple(_NAMES)


class Trajectory(NamedTuple):
    """A trajectory read from a file.

    Attributes:
        R: (T, 3, 3) float64 link-to-world rotations, one per sample.
        time: (T,) float64 times (the file's unit) or None when the file has no time column.
        columns: the file's columns, canonical names in file order (e.g. `("time",
            "roll_deg", "pitch_deg", "yaw_deg")`); headerless: `("yaw_deg", "pitch_deg",
            "roll_deg")`.
        kind: "euler_zyx_deg", "quaternion_wxyz" or "matrix".
        values: (T, k) the orientation numbers in canonical order: (yaw, pitch, roll) in
            degrees, (qw, qx, qy, qz) as written, or r11..r33 as written.
        header_line: True when the first non-blank line was read as a header.
        line: (T,) int 1-based file line of each sample.
        path: the file, as given.
    """

    R: np.ndarray
    time: np.ndarray | None
    columns: tuple[str, ...]
    kind: str
    values: np.ndarray
    header_line: bool
    line: np.ndarray
    path: str


def _cells(content: str) -> list[str]:
    """The stripped cells of one line (comment already removed), trailing empty cells dropped."""
    cells = [c.strip() for c in next(csv.reader([content]), [])]
    while cells and cells[-1] == "":
        cells.pop()
    return cells


def _is_number(c: str) -> bool:
    try:
        float(c)
    except ValueError:
        return False
    return True


def _content_lines(text: str, start: int = 0):
    """Yields (1-based line number, content without comment) of non-blank lines from `start`."""
    for k, raw in enumerate(io.StringIO(text)):
        if k < start:
            continue
        content = raw.split("#", 1)[0]
        if content.strip():
            yield k + 1, content


def _resolve_header(where: str, lineno: int, cells: list[str]):
    """Maps header cells to (columns, kind, orientation column order, scales, time index)."""
    columns, bases, kinds = [], {}, {}
    for j, c in enumerate(cells):
        key = c.strip().lower()
        if key not in _NAMES:
            raise ValueError(
                f"{where}: line {lineno}, column {j + 1}: unknown column {c!r}; accepted "
                f"(case-insensitive): {', '.join(ACCEPTED_COLUMNS)}"
            )
        canon, base, kind, _ = _NAMES[key]
        if base in bases:
            raise ValueError(
                f"{where}: line {lineno}: column {base!r} given twice "
                f"(columns {bases[base] + 1} and {j + 1})"
            )
        bases[base] = j
        columns.append(canon)
        if kind != "time":
            kinds.setdefault(kind, base)
    if not kinds:
        raise ValueError(
            f"{where}: line {lineno}: no orientation columns; give yaw, pitch, roll or "
            "qw, qx, qy, qz or r11..r33"
        )
    if len(kinds) > 1:
        what = " and ".join(f"{_KIND_WORDS[k]} ({b})" for k, b in kinds.items())
        raise ValueError(f"{where}: line {lineno}: the header mixes {what} columns")
    (kind,) = kinds
    need = _KINDS[kind]
    missing = [b for b in need if b not in bases]
    if missing:
        raise ValueError(
            f"{where}: line {lineno}: missing column(s) {missing} for {_KIND_WORDS[kind]} "
            f"(have {', '.join(b for b in need if b in bases)})"
        )
    order = [bases[b] for b in need]
    scales = np.array([_NAMES[cells[j].strip().lower()][3] for j in order])
    return tuple(columns), kind, order, scales, bases.get("time")


def _parse_slow(where, text, start, names, headerless):
    """Cell-by-cell parse of the data lines (the reference; names every bad line and cell)."""
    ncol = len(names)
    rows, lines = [], []
    for lineno, content in _content_lines(text, start):
        cells = _cells(content)
        if len(cells) != ncol:
            if headerless:
                raise ValueError(
                    f"{where}: line {lineno}: expected 3 angles (yaw, pitch, roll in deg, "
                    f"a file without a header), got {len(cells)}; a header line naming the "
                    "columns allows quaternions (qw, qx, qy, qz), matrices (r11..r33) and a "
                    "time column"
                )
            raise ValueError(
                f"{where}: line {lineno}: expected {ncol} cells ({', '.join(names)}), "
                f"got {len(cells)}"
            )
        row = []
        for j, c in enumerate(cells):
            try:
                row.append(float(c))
            except ValueError:
                raise ValueError(
                    f"{where}: line {lineno}, column {j + 1} ({names[j]}): {c!r} is not a number"
                ) from None
        rows.append(row)
        lines.append(lineno)
    return np.asarray(rows, dtype=np.float64).reshape(-1, ncol), np.asarray(lines, dtype=np.int64)


def _parse_fast(text, start, ncol, n_lines):
    """Vectorised parse with `numpy.loadtxt`; None where it fails (the slow path then runs)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "input contained no data": reported below
            data = np.loadtxt(
                io.StringIO(text), delimiter=",", comments="#", skiprows=start, ndmin=2
            )
    except ValueError:
        return None
    if data.shape[1] != ncol and data.size:
        return None
    if len(data) == n_lines - start:  # no blank or comment lines: consecutive line numbers
        return data, np.arange(start + 1, n_lines + 1, dtype=np.int64)
    return None


def euler_zyx_deg_numpy(angles_deg: np.ndarray) -> np.ndarray:
    """`R = Rz(yaw) Ry(pitch) Rx(roll)` (T, 3, 3) from (T, 3) yaw, pitch, roll in degrees."""
    a = np.deg2rad(np.asarray(angles_deg, dtype=np.float64))
    cy, sy = np.cos(a[:, 0]), np.sin(a[:, 0])
    cp, sp = np.cos(a[:, 1]), np.sin(a[:, 1])
    cr, sr = np.cos(a[:, 2]), np.sin(a[:, 2])
    R = np.empty((len(a), 3, 3))
    R[:, 0, 0] = cy * cp
    R[:, 0, 1] = cy * sp * sr - sy * cr
    R[:, 0, 2] = cy * sp * cr + sy * sr
    R[:, 1, 0] = sy * cp
    R[:, 1, 1] = sy * sp * sr + cy * cr
    R[:, 1, 2] = sy * sp * cr - cy * sr
    R[:, 2, 0] = -sp
    R[:, 2, 1] = cp * sr
    R[:, 2, 2] = cp * cr
    return R


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    R = np.empty((len(q), 3, 3))
    R[:, 0, 0] = 1 - 2 * (y * y + z * z)
    R[:, 0, 1] = 2 * (x * y - w * z)
    R[:, 0, 2] = 2 * (x * z + w * y)
    R[:, 1, 0] = 2 * (x * y + w * z)
    R[:, 1, 1] = 1 - 2 * (x * x + z * z)
    R[:, 1, 2] = 2 * (y * z - w * x)
    R[:, 2, 0] = 2 * (x * z - w * y)
    R[:, 2, 1] = 2 * (y * z + w * x)
    R[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def _rotations(where, kind, values, lines):
    if kind == "euler_zyx_deg":
        return euler_zyx_deg_numpy(values)
    if kind == "quaternion_wxyz":
        norm = np.linalg.norm(values, axis=1)
        bad = np.nonzero(~(norm >= QUATERNION_MIN_NORM))[0]
        if bad.size:
            t = int(bad[0])
            raise ValueError(
                f"{where}: line {lines[t]}: zero quaternion (norm {norm[t]:.3g} < "
                f"{QUATERNION_MIN_NORM:g}), not a rotation"
            )
        return _quat_to_matrix(values / norm[:, None])
    R = values.reshape(-1, 3, 3)
    err = np.abs(np.einsum("tji,tjk->tik", R, R) - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(R)
    bad = np.nonzero(~((err <= TRAJECTORY_MATRIX_TOL) & (np.abs(det - 1) <= TRAJECTORY_MATRIX_TOL)))
    if bad[0].size:
        t = int(bad[0][0])
        raise ValueError(
            f"{where}: line {lines[t]}: r11..r33 is not a rotation (max |R^T R - I| = "
            f"{err[t]:.3g}, det = {det[t]:.6g}; tolerance {TRAJECTORY_MATRIX_TOL:g}; "
            "row-major: r12 is row 1, column 2)"
        )
    U, _, Vt = np.linalg.svd(R)  # nearest rotation (det > 0 checked above)
    return U @ Vt


def load_trajectory(path: str | Path) -> Trajectory:
    """Reads a trajectory CSV (format in the module docstring).

    Args:
        path: the file.

    Returns:
        A `Trajectory` (rotations (T, 3, 3), times or None, the columns, ...).

    Raises:
        FileNotFoundError: no such file.
        ValueError: a bad header, line or cell (the message names file, line and column).
        OSError: the path cannot be read (a folder, no permission, ...), from `open`.
    """
    path = Path(path)
    where = str(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise FileNotFoundError(f"{where}: no such trajectory file") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{where}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    text = text.replace("\r\n", "\n").replace("\r", "\n")
    first = next(_content_lines(text), None)
    if first is None:
        raise ValueError(f"{where}: no samples")
    lineno, content = first
    cells = _cells(content)
    numeric = [_is_number(c) for c in cells]
    header = not any(numeric)
    if header:
        columns, kind, order, scales, t_col = _resolve_header(where, lineno, cells)
        names = [c.strip() for c in cells]
        start = lineno
    else:
        if not all(numeric):
            j = numeric.index(False)
            name = f" ({_EULER[j]})" if len(cells) == 3 else ""
            raise ValueError(
                f"{where}: line {lineno}, column {j + 1}{name}: {cells[j]!r} is not a number "
                "(the line's other cells are numbers, so it is not read as a header)"
            )
        columns = ("yaw_deg", "pitch_deg", "roll_deg")
        kind, order, scales, t_col = "euler_zyx_deg", [0, 1, 2], np.ones(3), None
        names = list(_EULER)
        start = lineno - 1
    n_lines = text.count("\n") + (0 if text.endswith("\n") else 1)
    fast = None if not header and len(cells) != 3 else _parse_fast(text, start, len(names), n_lines)
    data, lines = fast if fast is not None else _parse_slow(where, text, start, names, not header)
    if len(data) == 0:
        raise ValueError(f"{where}: no samples")
    nonfinite = np.argwhere(~np.isfinite(data))
    if nonfinite.size:
        t, j = (int(v) for v in nonfinite[0])
        raise ValueError(
            f"{where}: line {lines[t]}, column {j + 1} ({names[j]}): not finite ({data[t, j]})"
        )
    values = data[:, order] * scales
    time = None
    if t_col is not None:
        time = data[:, t_col].copy()
        bad = np.nonzero(np.diff(time) <= 0)[0]
        if bad.size:
            t = int(bad[0]) + 1
            raise ValueError(
                f"{where}: line {lines[t]}, column {t_col + 1} ({names[t_col]}): time must "
                f"increase ({time[t]:g} after {time[t - 1]:g})"
            )
    R = _rotations(where, kind, values, lines)
    return Trajectory(R, time, columns, kind, values, header, lines, where)
