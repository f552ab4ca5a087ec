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

Only programs that took at least ``MIN_COMPILE_S`` (JAX's 1 s) to compile
are written.  The small helper programs would load faster than they compile
(``benchmarks/compile_events.py``: a warm ``pushvs run`` on the 2-core CPU
compiled its 46 in 1.0-1.2 s, and loaded them in 0.20-0.21 s with no floor),
but most of them are the host CPU's: every hit of one logs XLA:CPU's two
error-level lines above (94 lines a warm run instead of 2), and a cache shared
by machines of different CPUs could load host code they cannot run.
Deleting the directory is always safe: it only costs the next run its
compiles.

The traced programs too (``compile_kept``): XLA's cache skips XLA's work, but a
warm run still traced and lowered its rollout in Python, most of a warm
compile (5-7 s of a 10 s warm compile of the 10^6 map on a GPU host).  Beside
the executables, in ``DIR/programs``, the command keeps the rollout's program
as JAX exported it (``jax.export``, StableHLO), under a key of everything it
was traced from: the package's files (its source, the scene), the versions of JAX, jaxlib,
MuJoCo and NumPy, every JAX option, the devices, the loop's settings and the
inputs' structure, shapes, dtypes and shardings (``program_key``).  A warm run
loads it and skips the tracing; any change to one of those is another key,
traced anew.  A kept program that cannot be read is traced again (a warning
says so).  It is kept only while the compile cache is on, and not at all with
``PUSHVS_KEPT_PROGRAMS=off``.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
import tempfile
from collections.abc import Callable, Sequence
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import jax

__all__ = [
    "ENV_VAR",
    "KEPT_ENV_VAR",
    "MIN_COMPILE_S",
    "OFF",
    "PROGRAMS",
    "KeptCall",
    "compile_kept",
    "compile_kept_call",
    "configure_compile_cache",
    "default_cache_dir",
    "keepable",
    "kept_call",
    "program_key",
    "programs_dir",
]

LOG = logging.getLogger(__name__)

ENV_VAR = "PUSHVS_COMPILE_CACHE"
OFF = "off"
MIN_COMPILE_S = 1.0  # JAX's own default for jax_persistent_cache_min_compile_time_secs (the module docstring)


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


PROGRAMS = "programs"  # the kept traced programs, a folder of the compile cache's directory
KEPT_ENV_VAR = "PUSHVS_KEPT_PROGRAMS"  # "off": trace every program (the compile cache stays on)
_KEY_PACKAGES = ("jax", "jaxlib", "mujoco", "mujoco-core", "mujoco-mjx", "numpy")


def programs_dir() -> Path | None:
    """Where the traced programs are kept: ``PROGRAMS`` in the compile cache's directory; None while it is off
    or ``$PUSHVS_KEPT_PROGRAMS`` is ``off`` (the executables' cache alone, every program traced)."""
    import jax

    if os.environ.get(KEPT_ENV_VAR, "").strip().lower() == OFF:
        return None
    cache = jax.config.values["jax_compilation_cache_dir"]
    return Path(cache) / PROGRAMS if cache else None


@functools.cache
def _source_digest() -> str:
    """sha256 of the package's files (their paths and bytes; the scene's XML too): any edit is another key."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for f in sorted(f for f in root.rglob("*") if f.is_file() and "__pycache__" not in f.parts):
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def _version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "absent"


def program_key(what: str, specs: Sequence) -> str:
    """The key of a traced program: ``what`` (what the function computes beyond its inputs, e.g. the loop's
    settings) and its inputs ``specs`` (``jax.ShapeDtypeStruct``), with the package's source, the versions,
    JAX's options and the devices (the module docstring)."""
    import jax

    parts = [
        what,
        _source_digest(),
        *(f"{n} {_version(n)}" for n in _KEY_PACKAGES),
        repr(sorted((k, repr(v)) for k, v in jax.config.values.items())),
        repr([(d.platform, d.device_kind) for d in jax.devices()]),
        *(f"{s.shape} {s.dtype} {s.sharding}" for s in specs),
    ]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


@functools.cache
def _linalg_ready() -> None:
    """Lower (once a process) a small program of each linear-algebra call that the package and MJX make:
    jaxlib loads LAPACK (on a CPU) while it lowers such a call, and a kept program that calls it, run in a
    process that has lowered none, crashes the process (measured on a CPU: a segmentation fault)."""
    import jax
    import jax.numpy as jnp

    def calls(m):
        return jnp.linalg.eigh(m), jnp.linalg.solve(m, m), jnp.linalg.cholesky(m), jnp.linalg.svd(m), jnp.linalg.qr(m)

    for dtype in {jnp.dtype(jnp.float32), jax.dtypes.canonicalize_dtype(jnp.float64)}:  # float64 with x64 only
        jax.jit(calls).lower(jax.ShapeDtypeStruct((3, 3), dtype))


def compile_kept(fn: Callable, specs: Sequence, what: str) -> jax.stages.Compiled:
    """``jax.jit(fn)`` compiled for ``specs``, its traced program kept (``programs_dir``) and reused.

    Args:
        fn: a function of arrays returning arrays in built-in containers (tuples, lists, dicts with string
            keys, None): what JAX's serializer writes without registering the package's types.
        specs: its inputs, ``jax.ShapeDtypeStruct`` with their shardings.
        what: what ``fn`` computes beyond its inputs (part of the key: ``program_key``).

    Returns:
        The compiled program, called with arrays of ``specs``' shapes; the same values as
        ``jax.jit(fn).lower(*specs).compile()`` (the same StableHLO).  With the compile cache off, that.
    """
    import jax

    folder = programs_dir()
    if folder is None:
        return jax.jit(fn).lower(*specs).compile()
    path = folder / f"{program_key(what, specs)}.jaxexport"
    if path.exists():
        try:
            compiled = _compile_exported(jax.export.deserialize(bytearray(path.read_bytes())), specs)
            LOG.debug(f"traced program: {path} (kept)")
            return compiled
        except Exception as e:  # a damaged or foreign file only costs the tracing
            LOG.warning(f"warning: kept program {path} cannot be used ({type(e).__name__}: {e}); tracing anew")
    try:
        exported = jax.export.export(jax.jit(fn))(*specs)
        compiled = _compile_exported(exported, specs)
    except Exception as e:  # a program JAX cannot export (or call once exported): compiled as before
        LOG.warning(f"warning: the traced program cannot be kept ({type(e).__name__}: {e}); compiling it as traced")
        return jax.jit(fn).lower(*specs).compile()  # an error of the program itself is raised here again
    _keep(exported, path)
    return compiled


def _compile_exported(exported, specs):
    import jax

    _linalg_ready()
    return jax.jit(exported.call).lower(*specs).compile()


def _keep(exported, path: Path) -> None:
    """Write ``exported`` to ``path`` whole or not at all (a temporary file renamed); a failure only warns."""
    try:
        blob = exported.serialize()
    except Exception as e:  # e.g. no flatbuffers: the program is used, not kept
        LOG.warning(f"warning: the traced program cannot be kept ({type(e).__name__}: {e}); the next run traces it again")
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            f.write(blob)
        os.replace(tmp, path)
    except OSError as e:
        LOG.warning(f"warning: the traced program cannot be kept in {path.parent} ({e.strerror}); the next run traces it again")


class KeptCall:
    """A program compiled by ``compile_kept_call``: called with arguments of the structure, shapes and dtypes it
    was compiled for, it returns what the function returned (its built-in containers of arrays)."""

    def __init__(self, compiled, tree) -> None:
        self.compiled, self.tree = compiled, tree

    def __call__(self, *args):
        import jax

        leaves, tree = jax.tree.flatten(args)
        if tree != self.tree:
            raise ValueError(f"the kept program takes arguments of structure {self.tree}, got {tree}")
        return self.compiled(*leaves)

    def memory_analysis(self):
        return self.compiled.memory_analysis()


def keepable(args: tuple) -> bool:
    """Whether a program of ``args`` is kept: the compile cache on, one process, every leaf an array (a Python
    number's type is JAX's to choose at each trace)."""
    import jax
    import numpy as np

    leaves = jax.tree.leaves(args)
    return programs_dir() is not None and jax.process_count() == 1 and all(isinstance(x, jax.Array | np.ndarray) for x in leaves)


def compile_kept_call(fn: Callable, args: tuple, what: str):
    """``jax.jit(fn).lower(*args).compile()``, from a kept traced program where it can be (``keepable``:
    ``kept_call``); otherwise the program is traced as usual (a jitted ``fn`` lowered as it is)."""
    import jax

    if keepable(args):
        return kept_call(fn, args, what)
    jitted = fn if hasattr(fn, "lower") else jax.jit(fn)  # a jitted fn as it is: the very program of before
    return jitted.lower(*args).compile()


def kept_call(fn: Callable, args: tuple, what: str) -> KeptCall:
    """``fn`` compiled for ``args`` from its kept traced program (``compile_kept``), for ``keepable`` args.

    ``args`` may be any pytrees of arrays (the package's NamedTuples included); ``fn`` must return arrays in
    built-in containers.  ``what``: what ``fn`` computes beyond its arguments (part of the key).
    """
    import jax

    leaves, tree = jax.tree.flatten(args)

    def flat(*leaves):
        return fn(*jax.tree.unflatten(tree, leaves))

    specs = [argument_spec(x) for x in leaves]
    return KeptCall(compile_kept(flat, specs, f"{what}; arguments {tree}"), tree)


def argument_spec(x) -> jax.ShapeDtypeStruct:
    """The ``jax.ShapeDtypeStruct`` that ``jax.jit`` compiles an argument ``x`` (an array) for: its dtype as JAX
    holds it (a NumPy float64 is float32 without x64) and its sharding only where ``x`` is committed to its
    devices.  An uncommitted array (a NumPy array, or one made on the host's CPU under ``runtime.on_host``)
    goes wherever the program runs, the default device, as it does in a jitted call: its own sharding in
    the spec would put the program on the host's CPU, or on two platforms at once (measured on a GPU: JAX
    refused to compile)."""
    import jax

    sharding = x.sharding if isinstance(x, jax.Array) and x.committed else None
    return jax.ShapeDtypeStruct(x.shape, jax.dtypes.canonicalize_dtype(x.dtype), sharding=sharding)
