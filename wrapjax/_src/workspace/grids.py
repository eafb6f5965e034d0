"""Orientation grids: product grids of three angles (ZYX Euler or tilt/azimuth/spin), their
rotations and their SO(3) volume density."""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from wrapjax._src.rotations import euler_zyx_deg, rot_y, rot_z

__all__ = ["OrientationGrid", "euler_grid", "tilt_grid", "grid_rotations"]

_KINDS = {"zyx": ("yaw", "pitch", "roll"), "tilt": ("azimuth", "tilt", "spin")}


class OrientationGrid(NamedTuple):
    """A product grid of three angles in degrees (frozen).

    Attributes:
        kind: "zyx" (R = Rz(yaw) Ry(pitch) Rx(roll); axes yaw, pitch, roll) or "tilt"
            (R = Rz(azimuth) Ry(tilt) Rz(spin): the link axis tilted by `tilt` from world Z
            towards azimuth `azimuth`, spun by `spin` about itself; axes azimuth, tilt,
            spin).
        axes: three 1-D float64 arrays of strictly increasing angles, deg.
    """

    kind: str
    axes: tuple

    @property
    def names(self) -> tuple[str, str, str]:
        """The axis names."""
        return _KINDS[self.kind]

    @property
    def shape(self) -> tuple[int, int, int]:
        """(N0, N1, N2) grid shape."""
        return tuple(len(a) for a in self.axes)

    @property
    def size(self) -> int:
        """Number of poses."""
        return int(np.prod(self.shape))

    def to_dict(self) -> dict:
        """JSON-friendly description (kind, and each axis as first/last/count)."""
        d: dict[str, Any] = {"kind": self.kind}
        for name, ax in zip(self.names, self.axes, strict=True):
            d[name] = {"first_deg": float(ax[0]), "last_deg": float(ax[-1]), "count": len(ax)}
        return d


def _axis(name: str, values: Any, lo: float, hi: float) -> np.ndarray:
    try:
        arr = np.atleast_1d(np.asarray(values, dtype=np.float64))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"grid.{name}: expected angles in degrees, got {values!r}") from exc
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"grid.{name}: expected a non-empty 1-D list of angles, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"grid.{name}: angles must be finite")
    if arr.size > 1 and np.any(np.diff(arr) <= 0):
        raise ValueError(f"grid.{name}: angles must be strictly increasing")
    if arr[0] < lo or arr[-1] > hi:
        raise ValueError(
            f"grid.{name}: angles must lie in [{lo:g}, {hi:g}] deg, got [{arr[0]:g}, {arr[-1]:g}]"
        )
    return arr


def euler_grid(yaw: Any, pitch: Any, roll: Any = 0.0) -> OrientationGrid:
    """ZYX Euler grid, R = Rz(yaw) Ry(pitch) Rx(roll), angles in deg (each scalar or 1-D).

    Raises:
        ValueError: naming the axis (`grid.yaw` ...) for empty, non-finite, unsorted or
            out-of-range values (|yaw|, |roll| <= 720, |pitch| <= 90).
    """
    return OrientationGrid(
        "zyx",
        (
            _axis("yaw", yaw, -720, 720),
            _axis("pitch", pitch, -90, 90),
            _axis("roll", roll, -720, 720),
        ),
    )


def tilt_grid(azimuth: Any, tilt: Any, spin: Any = 0.0) -> OrientationGrid:
    """Tilt/azimuth/spin grid of the link axis, R = Rz(azimuth) Ry(tilt) Rz(spin), deg.

    Raises:
        ValueError: naming the axis (`grid.tilt` ...) for empty, non-finite, unsorted or
            out-of-range values (0 <= tilt <= 180, |azimuth|, |spin| <= 720).
    """
    return OrientationGrid(
        "tilt",
        (
            _axis("azimuth", azimuth, -720, 720),
            _axis("tilt", tilt, 0, 180),
            _axis("spin", spin, -720, 720),
        ),
    )


def _rot(kind: str, a0, a1, a2) -> jax.Array:
    """Rotations (..., 3, 3) from the three grid angles (deg, broadcasting)."""
    a0, a1, a2 = jnp.broadcast_arrays(jnp.asarray(a0), jnp.asarray(a1), jnp.asarray(a2))
    if kind == "zyx":
        return euler_zyx_deg(jnp.stack([a0, a1, a2], axis=-1))
    r = jnp.deg2rad
    return rot_z(r(a0)) @ rot_y(r(a1)) @ rot_z(r(a2))


def grid_rotations(grid: OrientationGrid, dtype: Any = None) -> jax.Array:
    """All rotations of a (small) grid, (N0, N1, N2, 3, 3)."""
    _check_grid(grid)
    dt = jnp.asarray(0.0).dtype if dtype is None else dtype
    a0, a1, a2 = (jnp.asarray(a, dt) for a in grid.axes)
    return _rot(grid.kind, a0[:, None, None], a1[None, :, None], a2[None, None, :])


def _haar_weights(grid: OrientationGrid) -> np.ndarray:
    """Per-pose SO(3) volume density of the grid parametrisation, (N0, N1, N2)."""
    a1 = np.deg2rad(grid.axes[1])
    w1 = np.abs(np.cos(a1)) if grid.kind == "zyx" else np.abs(np.sin(a1))
    return np.broadcast_to(w1[None, :, None], grid.shape)


def _check_grid(grid: Any) -> None:
    if not isinstance(grid, OrientationGrid):
        raise TypeError(
            f"grid: expected a wrapjax.OrientationGrid (euler_grid / tilt_grid), "
            f"got {type(grid).__name__}"
        )
    if grid.kind not in _KINDS:
        raise ValueError(f"grid.kind: expected 'zyx' or 'tilt', got {grid.kind!r}")
    if len(grid.axes) != 3:
        raise ValueError(f"grid.axes: expected three axes, got {len(grid.axes)}")
    lims = {"pitch": (-90, 90), "tilt": (0, 180)}
    for name, ax in zip(grid.names, grid.axes, strict=True):
        _axis(name, ax, *lims.get(name, (-720, 720)))
