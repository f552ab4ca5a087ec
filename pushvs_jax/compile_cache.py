"""The persistent compilation cache of the ``pushvs`` command.

Every ``pushvs`` command compiles its rollouts with XLA: 20-60 s on a GPU for a
closed loop, paid again on every run.  JAX can keep compiled executables on
disk and load them back when the same program is compiled again (same code,
shapes, options, card and versions: JAX's own cache key); a second run of the
same command then compiles in seconds.

The command turns that cache on by choosing a directory, in this order:

1. ``--compile-cache DIR`` (or ``--compile-cache off``) on the command line;
2. the environment variable ``PUSHVS_COMPILE_CACHE`` (a directory, or ``off``);
3. JAX's own ``JAX_COMPILATION_CACHE_DIR``, if the user set it: it is left as is;
4. otherwise ``default_cache_dir()``: ``$XDG_CACHE_HOME/pushvs_jax/xla``
   (``~/.cache/pushvs_jax/xla`` where XDG_CACHE_HOME is unset), on a GPU only.

Why not on a CPU by default: XLA:CPU's loader checks the host's features
against those recorded at compile time and counts two LLVM tuning flags among
them, so every hit logs an error-level warning of a possible SIGILL although
the executable came from the same machine (openxla/xla#44565,
jax-ml/jax#38445).  And a cache in a home directory shared by machines of
different CPUs could, for a CPU executable, really load code the host cannot
run.  ``--compile-cache DIR`` turns it on for a CPU all the same; it works
(measured: 11.9 s cold, 0.5 s warm for a small program).

Only programs that took at least ``MIN_COMPILE_S`` to compile are written:
the small helper computations are faster to compile than to load.  Deleting
the directory is always safe: it only costs the next run its compiles.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

__all__ = ["ENV_VAR", "MIN_COMPILE_S", "OFF", "configure_compile_cache", "default_cache_dir"]

LOG = logging.getLogger(__name__)

ENV_VAR = "PUSHVS_COMPILE_CACHE"
OFF = "off"
MIN_COMPILE_S = 1.0  # JAX's own default for jax_persistent_cache_min_compile_time_secs


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/pushvs_jax/xla``, or ``~/.cache/pushvs_jax/xla`` where XDG_CACHE_HOME is unset."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "pushvs_jax" / "xla"


def configure_compile_cache(setting: str | None = None, *, backend: str | None = None) -> Path | None:
    """Turn JAX's persistent compilation cache on (or leave it off) for this process; return its directory.

    Args:
        setting: the ``--compile-cache`` value: a directory, ``"off"``, or None (then ``PUSHVS_COMPILE_CACHE``,
            then JAX's own setting, then the default on a GPU: see the module's docstring).
        backend: the JAX backend the command will use (``jax.default_backend()`` when None, which starts it).

    Returns:
        The cache directory in use, or None when the cache is off.  Call it before the first compile: JAX
        decides once per process whether it uses a cache.
    """
    import jax

    if setting is None:
        setting = os.environ.get(ENV_VAR) or None
    if setting is not None and setting.strip().lower() == OFF:
        LOG.debug("compile cache: off")
        return None
    if setting is None:
        current = jax.config.values["jax_compilation_cache_dir"]  # the attribute is not in JAX's type stubs
        if current:  # the user's own JAX_COMPILATION_CACHE_DIR (or a config update): theirs to keep
            LOG.debug(f"compile cache: {current} (JAX's own setting)")
            return Path(current)
        if (backend or jax.default_backend()) == "cpu":
            LOG.debug("compile cache: off on a CPU unless asked for (--compile-cache DIR)")
            return None
        path = default_cache_dir()
    else:
        path = Path(setting).expanduser()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:  # a cache we cannot write only costs compile time: say so and go on without it
        LOG.warning(f"warning: compile cache {path} cannot be created ({e.strerror}); compiling without it")
        return None
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_S)
    LOG.debug(f"compile cache: {path}")
    return path
