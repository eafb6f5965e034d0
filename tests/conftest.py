"""Shared pytest configuration: float64, two tiers, and compile accounting.

Tiers. The default tier (`python -m pytest`) runs in minutes and checks every capability
against its reference on at least one small case. Tests marked `slow` (large models, oracle
sweeps, CLI subprocesses, notebooks, the model corpus) form the full tier: `python -m pytest
-m slow` runs them alone, `python -m pytest -m ""` runs everything. CI runs both tiers.

Compile accounting. Every XLA compilation is counted (JAX's monitoring event for backend
compiles). A default-tier test that compiles more than its budget fails: the budget is
`DEFAULT_COMPILE_BUDGET` or the test's `@pytest.mark.compile_budget(n)`. The terminal summary
lists the tests that spent the most time compiling. Compiling a public function once per module
at fixed shapes, and calling it (not an eager op-by-op path) keeps a test within budget.

Compiled programs are released only when the process's memory map nears Linux's
`vm.max_map_count` (each CPU executable maps its code in many small regions; with the whole
suite's programs alive at once XLA's compiler crashed with SIGSEGV mid-suite). Releasing them
after every module, as before, recompiled the programs modules share.
"""

from __future__ import annotations

import gc
import time

import jax
import pytest

import wrapjax  # noqa: F401  (first: its XLA workaround flag must precede JAX's backend)

jax.config.update("jax_enable_x64", True)

# A default-tier test may compile at most this many XLA programs (jit entry points and the
# one-operation programs of eager code) unless it says otherwise with compile_budget(n).
DEFAULT_COMPILE_BUDGET = 40

_BACKEND_COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"
_compiles = {"n": 0, "secs": 0.0}
_per_test: list[tuple[float, int, str]] = []  # (compile seconds, compiles, test id)


def _on_duration(event: str, duration: float, **_kw) -> None:
    if event == _BACKEND_COMPILE_EVENT:
        _compiles["n"] += 1
        _compiles["secs"] += duration


jax.monitoring.register_event_duration_secs_listener(_on_duration)


def _max_map_count() -> int:
    try:
        with open("/proc/sys/vm/max_map_count") as f:
            return int(f.read())
    except (OSError, ValueError):
        return 65530


def _map_count() -> int:
    try:
        with open("/proc/self/maps") as f:
            return sum(1 for _ in f)
    except OSError:
        return 0


_MAP_LIMIT = _max_map_count() // 2


def pytest_configure(config):
    config.addinivalue_line(
        "markers",
        "compile_budget(n): the test may compile up to n XLA programs (default "
        f"{DEFAULT_COMPILE_BUDGET}; checked in the default tier)",
    )


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    yield
    if _map_count() > _MAP_LIMIT:
        jax.clear_caches()
        gc.collect()


@pytest.fixture(autouse=True)
def _compile_budget(request):
    n0, s0, t0 = _compiles["n"], _compiles["secs"], time.perf_counter()
    yield
    n, secs = _compiles["n"] - n0, _compiles["secs"] - s0
    _per_test.append((secs, n, request.node.nodeid))
    request.node.user_properties.append(("compiles", n))
    request.node.user_properties.append(("compile_s", round(secs, 3)))
    request.node.user_properties.append(("wall_s", round(time.perf_counter() - t0, 3)))
    if request.node.get_closest_marker("slow") is not None:
        return
    marker = request.node.get_closest_marker("compile_budget")
    budget = int(marker.args[0]) if marker is not None else DEFAULT_COMPILE_BUDGET
    if n > budget:
        pytest.fail(
            f"compiled {n} XLA programs ({secs:.1f} s), over this test's budget of {budget}: "
            f"jit the computation once (module-level or a module-scoped fixture) instead of "
            f"eager op-by-op code or a fresh jax.jit per call, or mark the test slow",
            pytrace=False,
        )


def pytest_terminal_summary(terminalreporter):
    if not _per_test:
        return
    total_n = sum(n for _, n, _ in _per_test)
    total_s = sum(s for s, _, _ in _per_test)
    tr = terminalreporter
    tr.write_sep("-", f"XLA compiles: {total_n} programs, {total_s:.1f} s compiling")
    for secs, n, nodeid in sorted(_per_test, reverse=True)[:10]:
        tr.write_line(f"{secs:7.1f} s {n:5d} compiles  {nodeid}")
