"""The sphere wrap kernel (work in progress: signatures only)."""

from __future__ import annotations

from wrapjax._src.kernels.surface import SegmentTransition, WrapSegmentPath, WrapSegmentState

__all__ = ["memoryless_state", "transition", "path"]


def memoryless_state(p0, p1, radius, sidesite=None) -> WrapSegmentState:
    raise NotImplementedError


def transition(prev, p0, p1, radius, max_step_rad) -> SegmentTransition:
    raise NotImplementedError


def path(p0, p1, radius, state) -> WrapSegmentPath:
    raise NotImplementedError
