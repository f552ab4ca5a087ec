"""The XLA settings that the ``pushvs`` command (and the test suite) choose for the host's CPU.

XLA:CPU emits its fused kernels through MLIR fusion emitters by default.  With its older LLVM IR emitters
(``--xla_cpu_use_fusion_emitters=false``) the closed loop's programs compile in about two thirds of the time
and run as fast: on the 2-core CPU, the ideal loop (batch 512, 20 s) compiles in 17-19 s against 22-28 s, the
camera Jacobian of ``pushvs sensitivity`` in 27-38 s against 37-54 s, and the test suite takes half the time
(``python benchmarks/cpu_compile_flags.py``; docs/performance.md, "Compiling on a CPU").  Results agree to
rounding, not bit for bit: the golden outputs were re-recorded under it (no failure code, flag or count
changed; floats moved by at most 3e-12 on the ideal plant's 120 s pushes and 7.5e-7 over MJX's 2 s).

The flag is an XLA debug option for the CPU compiler only; a GPU's programs are compiled as before.  It acts
only if it is in ``XLA_FLAGS`` before JAX starts its CPU backend (the first computation), so ``pushvs``
applies it first thing.  A flag that ``XLA_FLAGS`` names already is left as the user set it: XLA's default
is ``XLA_FLAGS=--xla_cpu_use_fusion_emitters=true``.

XLA ends the process on a flag it does not know, and later XLA releases drop this one.  So the flag is added
only under the jaxlib releases it was found in (FLAG_JAXLIB: 0.9.2 and 0.10.2 were checked); under any other
jaxlib nothing is added and XLA's defaults stand.
"""

from __future__ import annotations

import importlib.metadata
import os
from collections.abc import MutableMapping

__all__ = ["CPU_FLAGS", "FLAG_JAXLIB", "apply_cpu_compile_flags"]

# name -> value, each added as --name=value
CPU_FLAGS: dict[str, str] = {"xla_cpu_use_fusion_emitters": "false"}
# the jaxlib releases (major, minor) whose XLA knows CPU_FLAGS (the flag's name is in their libjax_common.so)
FLAG_JAXLIB: tuple[tuple[int, int], ...] = ((0, 9), (0, 10))


def _jaxlib_release(version: str | None) -> tuple[int, int] | None:
    if version is None:
        try:
            version = importlib.metadata.version("jaxlib")
        except importlib.metadata.PackageNotFoundError:
            return None
    parts = version.split(".")
    try:
        return int(parts[0]), int(parts[1])
    except (IndexError, ValueError):
        return None


def apply_cpu_compile_flags(environ: MutableMapping[str, str] | None = None, jaxlib_version: str | None = None) -> list[str]:
    """Add CPU_FLAGS to ``XLA_FLAGS`` (in ``environ``, default ``os.environ``), except the flags it names already.

    Returns the flags added: none when every one is set already, or when the jaxlib installed (or
    ``jaxlib_version``) is not one of FLAG_JAXLIB.  Call it before the first JAX computation: afterwards the
    CPU backend exists and XLA reads its flags no more.
    """
    if _jaxlib_release(jaxlib_version) not in FLAG_JAXLIB:
        return []
    env = os.environ if environ is None else environ
    current = env.get("XLA_FLAGS", "")
    named = {tok.lstrip("-").split("=", 1)[0] for tok in current.split()}
    added = [f"--{name}={value}" for name, value in CPU_FLAGS.items() if name not in named]
    if added:
        env["XLA_FLAGS"] = " ".join([current, *added]).strip()
    return added
