"""JAX's persistent compilation cache, on by default for ``gpbppo`` and ``training.train``.

A fresh process compiles every program again (a ``gather-2obj`` training run: 124 programs,
about 20 s of XLA compiles on the loaded 2-core machine, whatever the run's length). With the
persistent cache, a compiled executable is written to disk and the next process that builds
the same program (same shapes, config, JAX version and device) loads it instead. Numbers do
not change: the executable is the one the compiler would have produced.

Where: ``$XDG_CACHE_HOME/gpbppo/jax`` (``~/.cache/gpbppo/jax`` on Linux; ``platformdirs``'
user cache directory where it is installed). It holds only compiled programs, is safe to
delete at any time (the next run compiles again), and grows by about 1-2 MB per distinct
training config. The ``GPBPPO_COMPILATION_CACHE`` environment variable relocates it (a
path) or turns it off (``0``, ``off``, ``false``, ``no``). A cache folder set by JAX's own
``JAX_COMPILATION_CACHE_DIR`` / ``jax_compilation_cache_dir`` is left as the user set it.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

ENV_VAR = "GPBPPO_COMPILATION_CACHE"
_OFF = {"0", "off", "false", "no"}

# JAX writes only programs that took at least this long to compile. Its default, 1 s, keeps
# 2 of a gather-2obj run's 124 programs (13.5 of its 23 s of compiles, measured on 2 loaded
# cores), leaving 9.6 s to compile again in every process; at 0.02 s, 90 programs are kept
# and those left compile in 0.4 s in all: not worth a file and a read each.
MIN_COMPILE_TIME_SECS = 0.02


def default_dir() -> Path:
    """The user's cache directory for gpbppo's compiled programs (not created here)."""
    try:
        import platformdirs
    except ImportError:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        return Path(base) / "gpbppo" / "jax"
    return Path(platformdirs.user_cache_dir("gpbppo")) / "jax"


def cache_dir() -> Path | None:
    """Where the cache lives: ``$GPBPPO_COMPILATION_CACHE`` (a path), else ``default_dir()``;
    None when the variable turns it off."""
    value = os.environ.get(ENV_VAR, "").strip()
    if value.lower() in _OFF:
        return None
    return Path(value).expanduser() if value else default_dir()


def enable(path: str | Path | None = None) -> Path | None:
    """Turn the persistent compilation cache on (idempotent); call it before the first compile.

    ``path`` overrides ``cache_dir()``. Returns the folder in use, or None when it is off
    (``GPBPPO_COMPILATION_CACHE=0`` with no ``path``, or the folder cannot be created: the
    cache only saves time, so that is never an error). Before JAX is imported this sets JAX's
    environment variables (so ``gpbppo --help`` imports no JAX, and worker processes started
    afterwards inherit the cache); after, it updates ``jax.config``.
    """
    jax = sys.modules.get("jax")  # imported by the caller already, or not at all
    configured = (
        jax.config.jax_compilation_cache_dir if jax else os.environ.get("JAX_COMPILATION_CACHE_DIR")
    )
    if path is None and configured:
        return Path(configured)  # the user's own JAX setting, or an earlier call
    folder = Path(path).expanduser() if path is not None else cache_dir()
    if folder is None:
        return None
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    min_time_var = "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"  # a user's own value wins
    if jax is None:
        os.environ["JAX_COMPILATION_CACHE_DIR"] = str(folder)
        os.environ.setdefault(min_time_var, str(MIN_COMPILE_TIME_SECS))
    else:
        jax.config.update("jax_compilation_cache_dir", str(folder))
        if min_time_var not in os.environ:
            jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_TIME_SECS)
    return folder


__all__ = ["ENV_VAR", "MIN_COMPILE_TIME_SECS", "cache_dir", "default_dir", "enable"]
