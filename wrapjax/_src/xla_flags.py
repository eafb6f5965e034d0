"""A workaround for a miscompilation in XLA:CPU (jaxlib 0.10), applied before JAX starts.

jaxlib 0.10's CPU compiler hands some float32 fusions of the form ``c + sum(A * x, axis=-1)``
(a broadcast multiply, a small reduction and an add: a 3x3 matrix times a batch of vectors) to
YNNPACK ("ynn_fusion"), and that fusion returns wrong values for batch rows from about 780 on
(measured with jaxlib 0.10.2: errors of order 1 in body positions of a 14-body model vmapped over
1000 poses; rows below 780 and float64 are exact; `tests/test_xla_flags.py` reproduces it).
wrapjax therefore removes YNNPACK's reduce fusions from XLA's defaults, by adding
``--xla_cpu_experimental_ynn_fusion_type=-reduce`` to ``XLA_FLAGS`` when this module is
imported, which must happen before JAX creates its CPU backend (the first computation). It does
nothing when the user's ``XLA_FLAGS`` already mention the option, or for a jaxlib that predates
the option (an unknown XLA flag aborts the process). If JAX's backend already exists when
wrapjax is imported, the flag cannot take effect and `check` warns.

Importing this module calls `apply` (wrapjax/__init__.py imports it first of all).

Functions:
    apply(): adds the flag to ``os.environ["XLA_FLAGS"]`` where it applies (idempotent).
    check(): warns (`XlaWorkaroundWarning`) if the flag was added after the backend started.
    active(): whether XLA compiles with the flag in this process (memory estimates use it:
        without YNNPACK's reduce fusions XLA's buffers are smaller).
"""

from __future__ import annotations

import importlib.metadata
import os
import sys
import warnings

__all__ = ["YNN_FLAG", "XlaWorkaroundWarning", "active", "apply", "check"]

YNN_FLAG = "--xla_cpu_experimental_ynn_fusion_type=-reduce"
_OPTION = "xla_cpu_experimental_ynn_fusion_type"
# The first jaxlib with the option and the faulty fusion, as measured (0.10.2).
_FIRST_JAXLIB = (0, 10)

_state = {"added": False}


class XlaWorkaroundWarning(UserWarning):
    """JAX's CPU backend started before wrapjax could set its XLA workaround flag."""


def _jaxlib_version() -> tuple[int, ...] | None:
    try:
        text = importlib.metadata.version("jaxlib")
    except importlib.metadata.PackageNotFoundError:
        return None
    parts = []
    for p in text.split(".")[:2]:
        digits = "".join(ch for ch in p if ch.isdigit())
        parts.append(int(digits) if digits else 0)
    return tuple(parts)


def apply() -> bool:
    """Adds `YNN_FLAG` to ``XLA_FLAGS`` (jaxlib >= 0.10, option not set by the user).

    Returns:
        True when the flag is (now) part of ``XLA_FLAGS`` by wrapjax's doing.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if _OPTION in flags:
        return _state["added"]
    version = _jaxlib_version()
    if version is None or version < _FIRST_JAXLIB:
        return False
    os.environ["XLA_FLAGS"] = (flags + " " + YNN_FLAG).strip()
    _state["added"] = True
    _state["backend_existed"] = _backend_started()
    return True


def _backend_started() -> bool:
    """Whether JAX has already created a backend in this process (then XLA_FLAGS are read)."""
    xb = sys.modules.get("jax._src.xla_bridge")
    return bool(getattr(xb, "_backends", None)) if xb is not None else False


def active() -> bool:
    """Whether the flag is in force: in ``XLA_FLAGS`` and not added after JAX's backend started."""
    return YNN_FLAG in os.environ.get("XLA_FLAGS", "") and not _state.get("backend_existed", False)


def check() -> None:
    """Warns when wrapjax added the flag only after JAX's backend had started."""
    if _state.get("added") and _state.get("backend_existed"):
        warnings.warn(
            "JAX's CPU backend was started before wrapjax was imported, so wrapjax could not "
            f"set {YNN_FLAG} (a workaround for wrong float32 results of XLA:CPU's YNNPACK "
            "reduce fusions on large batches in jaxlib 0.10). Import wrapjax before running "
            "any JAX computation, or set XLA_FLAGS yourself before starting Python.",
            XlaWorkaroundWarning,
            stacklevel=3,
        )


apply()
