"""The CLI's persistent compilation cache: compiled XLA programs kept on disk between runs.

Compiling dominates a short CLI run (a `coin-jax solve` of 16 spatial11 targets: 24.5 s from
an empty cache, 6.7 s rerun, `bench/cli_cache.py`); JAX's persistent cache lets a rerun of
the same solver load its programs instead (README, Command line). Where the cache lives:

    COIN_JAX_CACHE_DIR=off       no cache (so does an empty value: never the working folder)
    COIN_JAX_CACHE_DIR=PATH      PATH
    (unset)                      $XDG_CACHE_HOME/coin_jax/xla, else ~/.cache/coin_jax/xla

JAX's own setting (JAX_COMPILATION_CACHE_DIR, or `jax_compilation_cache_dir` set before the
command runs) wins over all three. The cache is bounded (MAX_BYTES, least recently used
entries evicted first; JAX locks it with `filelock`, so concurrent runs can share it), and
a directory that cannot be created means no cache rather than an error. Entries are keyed
by the program, the JAX and XLA versions, the flags and the devices, so a stale entry is
never loaded. The library itself never turns the cache on: it is the command's choice.
"""

from __future__ import annotations

import os
from pathlib import Path

ENV = "COIN_JAX_CACHE_DIR"
OFF = "off"
MAX_BYTES = 1 << 30  # a spatial11 solve's programs take about 1 MB


def cache_dir(environ=os.environ) -> Path | None:
    """Where the CLI keeps compiled programs (module docstring), or None for no cache."""
    chosen = environ.get(ENV)
    if chosen is not None:
        return None if chosen.strip().lower() in ("", OFF) else Path(chosen).expanduser()
    base = environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "coin_jax" / "xla"


def use_compile_cache() -> Path | None:
    """Point JAX's persistent compilation cache at `cache_dir()` unless JAX already has one;
    before anything compiles. Returns the directory in use (None: none)."""
    import jax
    if jax.config.jax_compilation_cache_dir:
        return Path(jax.config.jax_compilation_cache_dir)
    folder = cache_dir()
    if folder is None:
        return None
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_compilation_cache_max_size", MAX_BYTES)
    return folder
