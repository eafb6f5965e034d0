"""Helpers of the cold-start benchmarks (bench_corpus.py, bench_first_result.py, issue 25).

* `corpus`: tests/corpus_models.py (the MJCF corpus, `random_qpos`, `mujoco_tendons`: numpy and
  mujoco only), imported with tests/ on sys.path, as _mujoco_peer.py imports
  tests/mujoco_model.py;
* `CompileEvents`: JAX's monitoring durations of tracing (jaxpr), lowering (jaxpr -> MLIR) and
  XLA's backend compile, summed from when it is created;
* `run_child`: one measurement in a fresh Python process (cold: no compiled program, no trace
  cache), its JSON result read from the last line of its stdout, with a timeout;
* `machine` / `header`: the CPU model, load average, versions, for the results files.
"""

from __future__ import annotations

import datetime
import importlib
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"

TRACE_EVENT = "/jax/core/compile/jaxpr_trace_duration"
LOWER_EVENT = "/jax/core/compile/jaxpr_to_mlir_module_duration"
COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"
CACHE_HIT_EVENT = "/jax/compilation_cache/cache_hits"


def corpus():
    """The tests/corpus_models module."""
    tests = str(ROOT / "tests")
    if tests not in sys.path:
        sys.path.insert(0, tests)
    return importlib.import_module("corpus_models")


class CompileEvents:
    """Seconds spent tracing / lowering / compiling (and compiles, cache hits) since created
    or since `reset`."""

    def __init__(self):
        import jax

        self.reset()
        jax.monitoring.register_event_duration_secs_listener(self._on_duration)
        jax.monitoring.register_event_listener(self._on_event)

    def reset(self):
        self.trace = self.lower = self.compile = 0.0
        self.ncompile = self.nhit = 0

    def _on_duration(self, event: str, duration: float, **_kw):
        if event == TRACE_EVENT:
            self.trace += duration
        elif event == LOWER_EVENT:
            self.lower += duration
        elif event == COMPILE_EVENT:
            self.compile += duration
            self.ncompile += 1

    def _on_event(self, event: str, **_kw):
        if event == CACHE_HIT_EVENT:
            self.nhit += 1

    def split(self, wall: float) -> dict:
        """The split of a first call that took `wall` s: trace, lower, compile, the rest."""
        rest = wall - self.trace - self.lower - self.compile
        return {
            "wall_s": wall,
            "trace_s": self.trace,
            "lower_s": self.lower,
            "compile_s": self.compile,
            "run_and_rest_s": rest,
            "xla_compiles": self.ncompile,
            "cache_hits": self.nhit,
        }


def run_child(argv: list[str], timeout: float, env: dict | None = None) -> dict:
    """Runs ``python argv...`` in a fresh process; returns its last stdout line as JSON, plus
    the process wall time (``process_s``), or ``{"error": ...}`` (timeout, crash)."""
    t0 = time.perf_counter()
    full_env = {**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}
    try:
        proc = subprocess.run(
            [sys.executable, *argv],
            capture_output=True,
            text=True,
            timeout=timeout,
            cwd=ROOT,
            env=full_env,
        )
    except subprocess.TimeoutExpired:
        return {"error": f"timeout after {timeout:g} s", "process_s": time.perf_counter() - t0}
    wall = time.perf_counter() - t0
    lines = [x for x in proc.stdout.splitlines() if x.strip()]
    if proc.returncode != 0 or not lines:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
        return {"error": f"exit {proc.returncode}: " + " | ".join(tail), "process_s": wall}
    try:
        doc = json.loads(lines[-1])
    except json.JSONDecodeError:
        return {"error": "no JSON result: " + lines[-1][:200], "process_s": wall}
    doc["process_s"] = wall
    return doc


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo; else platform.processor(), else "unknown")."""
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def loadavg() -> str:
    try:
        return open("/proc/loadavg").read().strip()
    except OSError:
        return "n/a"


def machine() -> dict:
    from importlib.metadata import version

    vers = {}
    for pkg in ("jax", "jaxlib", "mujoco", "numpy", "myo-sim", "myosuite", "dm_control"):
        try:
            vers[pkg] = version(pkg)
        except Exception:  # noqa: BLE001  (not installed)
            vers[pkg] = None
    return {
        "date": datetime.datetime.now().isoformat(timespec="seconds"),
        "cpu": cpu_model(),
        "cpu_count": os.cpu_count(),
        "loadavg_start": loadavg(),
        "python": platform.python_version(),
        "versions": vers,
        "command": " ".join(["python", *sys.argv]),
    }


def header(title: str, info: dict, notes: list[str]) -> str:
    v = info["versions"]
    lines = [
        f"# {title}",
        "",
        f"* command: `{info['command']}`",
        f"* date: {info['date']}",
        f"* CPU: {info['cpu']} ({info['cpu_count']} cores, shared with other jobs)",
        f"* load average: {info['loadavg_start']} (start), {info.get('loadavg_end', 'n/a')} (end)",
        f"* jax {v['jax']}, jaxlib {v['jaxlib']}, mujoco {v['mujoco']}, myo-sim {v['myo-sim']}, "
        f"myosuite {v['myosuite']}, dm_control {v['dm_control']}, Python {info['python']}",
    ]
    lines += [f"* {n}" for n in notes]
    return "\n".join(lines) + "\n"
