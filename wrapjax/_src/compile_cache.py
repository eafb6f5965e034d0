"""JAX's persistent compilation cache, switched on for wrapjax's programs (issue 25).

A fresh process compiles every program it runs (a model's batch kinematics, its rollout):
seconds for a large model. JAX can keep the compiled executables on disk and load them in a
later process instead of compiling again (keyed on the program, the XLA flags, the jaxlib
version and the machine). By default it caches only programs that took at least 1 s to
compile; `enable_compile_cache` lowers both thresholds, so that the small programs of a small
model are cached too.

Library users::

    import wrapjax as wj

    wj.enable_compile_cache("~/.cache/wrapjax")  # before the first computation
    # ... every jit compile from here on is read from / written to that folder

or, without wrapjax, the same three settings::

    jax.config.update("jax_compilation_cache_dir", "/path/to/cache")
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)

The CLI takes ``--compile-cache DIR`` (or the ``WRAPJAX_COMPILE_CACHE`` environment variable).

The cache folder is trusted code: do not share it with users you do not trust (anyone who can
write to it can make your process run arbitrary code). Its entries are never evicted by
default; delete the folder to clear it.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["COMPILE_CACHE_ENV", "compile_cache_from_env", "enable_compile_cache"]

# The environment variable the CLI reads when --compile-cache is not given.
COMPILE_CACHE_ENV = "WRAPJAX_COMPILE_CACHE"


def enable_compile_cache(directory: str | os.PathLike) -> Path:
    """Switches JAX's persistent compilation cache on, in `directory` (created if needed),
    for every program: also those that compile in under a second or are small (JAX's defaults
    skip them). Best called before the first computation; a later call takes effect for the
    programs compiled after it. Returns the folder (absolute, ``~`` expanded).

    Equivalent to ``jax.config.update`` of ``jax_compilation_cache_dir`` (the folder),
    ``jax_persistent_cache_min_compile_time_secs`` (0) and
    ``jax_persistent_cache_min_entry_size_bytes`` (-1: no size limit).
    """
    import jax
    from jax.experimental.compilation_cache import compilation_cache as cc

    path = Path(directory).expanduser().resolve()
    if path.exists() and not path.is_dir():
        raise ValueError(f"compile cache: {path} is not a folder")
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    # JAX decides once per process whether it uses the cache (at the first compile): start
    # that decision afresh, so that a call after a first computation takes effect too.
    cc.reset_cache()
    return path


def compile_cache_from_env() -> Path | None:
    """`enable_compile_cache` in the folder named by ``WRAPJAX_COMPILE_CACHE``, if set and not
    empty (returns it), else nothing (None)."""
    value = os.environ.get(COMPILE_CACHE_ENV, "").strip()
    return enable_compile_cache(value) if value else None
