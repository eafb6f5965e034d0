"""Shared pytest configuration: the whole test suite runs JAX in float64.

Compiled XLA programs are released after each test module. Each CPU executable maps its code
in many small memory regions; with the whole suite's programs alive at once one process passes
Linux's `vm.max_map_count` (65530 by default) and XLA's compiler crashes (SIGSEGV) mid-suite.
Releasing them per module keeps the process near a module's own needs (measured: a workspace
module's programs take ~900 regions, all returned by `jax.clear_caches()`).
"""

import gc

import jax
import pytest

import wrapjax  # noqa: F401  (first: its XLA workaround flag must precede JAX's backend)

jax.config.update("jax_enable_x64", True)


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    yield
    jax.clear_caches()
    gc.collect()
