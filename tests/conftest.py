"""Shared pytest configuration: the whole test suite runs JAX in float64."""

import jax

jax.config.update("jax_enable_x64", True)
