"""`WorkspaceResult`: a workspace map, its summary, and its `.npz` file (save / load)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from wrapjax._src.workspace.grids import OrientationGrid, _check_grid

__all__ = ["WorkspaceResult", "load_workspace"]

_FORMAT = "wrapjax.workspace"
# Version 2 adds the optional `cables_clear` map; files without it are still written as
# version 1 (readable by every release).
_VERSION = 2
# Per-pose maps: name -> (dtype kind, trailing shape is (m,)).
_MAPS = {
    "conventional": ("b", False),
    "wrapping": ("b", False),
    "recovered": ("b", False),
    "margin": ("f", False),
    "margin_conventional": ("f", False),
    "admissible": ("b", False),
    "interference_free": ("b", False),
    "lam": ("i", True),
    "n": ("i", True),
}


class WorkspaceResult(NamedTuple):
    """A workspace map over an orientation grid (arrays of the grid's shape (N0, N1, N2)).

    Attributes:
        grid: the `OrientationGrid`.
        mode: "continuation" or "enumerate" (`wrapjax.workspace`: which wrap state is
            assumed).
        conventional: bool, interference-free AND wrench closure with straight cables.
        wrapping: bool, admissible wrap-aware paths AND wrench closure.
        recovered: bool, wrapping AND NOT conventional.
        margin: closure margin of the wrap-aware model in [0, 1] (0 where inadmissible).
        margin_conventional: closure margin with straight cables (0 where interfering).
        admissible: bool, the wrap-aware paths are valid (all cables).
        interference_free: bool, no straight cable cuts the link.
        feasible: bool wrench-feasible (wrap-aware, admissible) under the tension bounds and
            the link weight, or None when no bounds were given.
        fractions: SO(3)-volume fractions {"conventional", "wrapping", "recovered"}, and
            "cables_clear" when that map is computed (grid points weighted by the Haar
            density: cos(pitch) or sin(tilt); plain counts when all weights vanish).
        count_fractions: the same as fractions of grid points.
        lam: int8 (N0, N1, N2, m) wrap direction of each cable at each pose: the carried
            state (continuation) or the best branch (enumerate).
        n: int16 (N0, N1, N2, m) revolution count, likewise.
        settings: JSON-friendly dict of how the map was made (mode, robot, state0 or n_max,
            step sizes, tolerances, tension bounds, weight, dtype, cable_diameter (m,) when
            given), or None.
        cables_clear: bool, wrapping AND no two cables interfere AND no wrapped cable's
            helix overlaps itself (`wrapjax.cable_interference` with the diameters
            `settings["cable_diameter"]`, on the wrap state of `lam`, `n` at the pose), or
            None when no cable diameter was given.
    """

    grid: OrientationGrid
    mode: str
    conventional: np.ndarray
    wrapping: np.ndarray
    recovered: np.ndarray
    margin: np.ndarray
    margin_conventional: np.ndarray
    admissible: np.ndarray
    interference_free: np.ndarray
    feasible: np.ndarray | None
    fractions: dict
    count_fractions: dict
    lam: np.ndarray
    n: np.ndarray
    settings: dict | None = None
    cables_clear: np.ndarray | None = None

    @property
    def poses(self) -> int:
        """Number of grid poses."""
        return self.grid.size

    @property
    def cable_diameter(self) -> list | None:
        """The (m,) cable diameters the `cables_clear` map was made with, or None."""
        if self.cables_clear is None or not self.settings:
            return None
        return self.settings.get("cable_diameter")

    def summary(self) -> dict:
        """JSON-friendly summary: poses, the volume fractions ("cables_clear" None when not
        computed), count fractions, grid, and "cable_diameter" ((m,) list, or None)."""
        d: dict[str, Any] = {"poses": self.poses, **self.fractions}
        d.setdefault("cables_clear", None)
        d["count_fractions"] = dict(self.count_fractions)
        d["cable_diameter"] = self.cable_diameter
        if self.feasible is not None:
            d["feasible"] = float(np.mean(self.feasible))
        d["mode"] = self.mode
        d["grid"] = self.grid.to_dict()
        return d

    def save(self, path: str | Path) -> Path:
        """Writes the map to a NumPy `.npz` file (no pickles); read it with
        `wrapjax.load_workspace`.

        The file holds the grid (kind, the three axes in deg), the mode, every per-pose array
        of this result with its dtype, `feasible` and `cables_clear` when computed, the
        fractions and the settings (JSON text), and a format tag and version (2 with
        `cables_clear`, else 1).

        Args:
            path: the file; ".npz" is appended when the name does not end with it.

        Returns:
            The written path.
        """
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz")
        path.parent.mkdir(parents=True, exist_ok=True)
        d: dict[str, Any] = {
            "format": np.array(_FORMAT),
            "version": np.array(_VERSION if self.cables_clear is not None else 1),
            "grid_kind": np.array(self.grid.kind),
            "mode": np.array(self.mode),
            "fractions_json": np.array(json.dumps(self.fractions)),
            "count_fractions_json": np.array(json.dumps(self.count_fractions)),
            "settings_json": np.array(json.dumps(self.settings)),
        }
        for k, ax in enumerate(self.grid.axes):
            d[f"axis{k}"] = np.asarray(ax, np.float64)
        for name in _MAPS:
            d[name] = np.asarray(getattr(self, name))
        if self.feasible is not None:
            d["feasible"] = np.asarray(self.feasible, bool)
        if self.cables_clear is not None:
            d["cables_clear"] = np.asarray(self.cables_clear, bool)
        with open(path, "wb") as f:
            np.savez_compressed(f, **d)
        return path


def _get(z, path: Path, key: str):
    if key not in z.files:
        raise ValueError(f"{path}: key {key!r} missing (a damaged or foreign workspace file)")
    return z[key]


def load_workspace(path: str | Path) -> WorkspaceResult:
    """Reads a map written by `WorkspaceResult.save`.

    Args:
        path: the `.npz` file.

    Returns:
        The `WorkspaceResult`, equal to the saved one (arrays, dtypes, fractions, settings).

    Raises:
        FileNotFoundError: no such file.
        ValueError: naming the file and the key, for a file that is not a wrapjax workspace,
            has a key missing, or has an array of the wrong shape or kind.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such workspace file")
    try:
        z = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: not a wrapjax workspace file ({exc})") from None
    with z:
        if "format" not in z.files or str(z["format"]) != _FORMAT:
            raise ValueError(f"{path}: not a wrapjax workspace file (no format = {_FORMAT!r})")
        version = int(_get(z, path, "version"))
        if version > _VERSION:
            raise ValueError(
                f"{path}: version: workspace file format {version} is newer than this "
                f"wrapjax reads ({_VERSION})"
            )
        grid = OrientationGrid(
            str(_get(z, path, "grid_kind")),
            tuple(np.asarray(_get(z, path, f"axis{k}"), np.float64) for k in range(3)),
        )
        try:
            _check_grid(grid)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None
        mode = str(_get(z, path, "mode"))
        if mode not in ("continuation", "enumerate"):
            raise ValueError(f"{path}: mode: expected 'continuation' or 'enumerate', got {mode!r}")
        arrays = {}
        m = None
        for name, (kind, per_cable) in _MAPS.items():
            a = _get(z, path, name)
            if per_cable:
                m = a.shape[-1] if (m is None and a.ndim == 4) else m
                want = grid.shape + (m,)
            else:
                want = grid.shape
            if a.shape != want:
                raise ValueError(f"{path}: {name!r} has shape {a.shape}, expected {want}")
            if a.dtype.kind != kind:
                raise ValueError(f"{path}: {name!r} has dtype {a.dtype}, expected kind {kind!r}")
            arrays[name] = a
        feasible = None
        if "feasible" in z.files:
            feasible = z["feasible"]
            if feasible.shape != grid.shape or feasible.dtype != bool:
                raise ValueError(
                    f"{path}: 'feasible' has shape {feasible.shape} and dtype {feasible.dtype},"
                    f" expected {grid.shape} bool"
                )
        cables_clear = None
        if "cables_clear" in z.files:
            cables_clear = z["cables_clear"]
            if cables_clear.shape != grid.shape or cables_clear.dtype != bool:
                raise ValueError(
                    f"{path}: 'cables_clear' has shape {cables_clear.shape} and dtype "
                    f"{cables_clear.dtype}, expected {grid.shape} bool"
                )
        texts = {}
        for key in ("fractions_json", "count_fractions_json", "settings_json"):
            try:
                texts[key] = json.loads(str(_get(z, path, key)))
            except json.JSONDecodeError as exc:
                raise ValueError(f"{path}: {key!r} is not JSON ({exc})") from None
    return WorkspaceResult(
        grid=grid,
        mode=mode,
        feasible=feasible,
        fractions=texts["fractions_json"],
        count_fractions=texts["count_fractions_json"],
        settings=texts["settings_json"],
        cables_clear=cables_clear,
        **arrays,
    )
