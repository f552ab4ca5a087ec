"""The XLA settings that the ``pushvs`` command (and the test suite) choose for the host's CPU.

XLA:CPU emits its fused kernels through MLIR fusion emitters by default.  With its older LLVM IR emitters
(``--xla_cpu_use_fusion_emitters=false``) the closed loop's programs compile in about two thirds of the time
and run as fast: on the 2-core CPU, the ideal loop (batch 512, 20 s) compiles in 17-19 s against 22-28 s, the
camera Jacobian of ``pushvs sensitivity`` in 27-38 s against 37-54 s, and the test suite takes half the time
(``python benchmarks/cpu_compile_flags.py``; docs/performance.md, "Compiling on a CPU").  Results agree to
rounding: the golden outputs (float64, 1e-9) hold under both.

The flag is an XLA debug option for the CPU compiler only; a GPU's programs are compiled as before.  It acts
only if it is in ``XLA_FLAGS`` before JAX starts its CPU backend (the first computation), so ``pushvs``
applies it first thing.  A flag that ``XLA_FLAGS`` names already is left as the user set it: XLA's default
is ``XLA_FLAGS=--xla_cpu_use_fusion_emitters=true``.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping

__all__ = ["CPU_FLAGS", "apply_cpu_compile_flags"]

# name -> value, each added as --name=value
CPU_FLAGS: dict[str, str] = {"xla_cpu_use_fusion_emitters": "false"}


def apply_cpu_compile_flags(environ: MutableMapping[str, str] | None = None) -> list[str]:
    """Add CPU_FLAGS to ``XLA_FLAGS`` (in ``environ``, default ``os.environ``), except the flags it names already.

    Returns the flags added (none when every one is set already).  Call it before the first JAX computation:
    afterwards the CPU backend exists and XLA reads its flags no more.
    """
    env = os.environ if environ is None else environ
    current = env.get("XLA_FLAGS", "")
    named = {tok.lstrip("-").split("=", 1)[0] for tok in current.split()}
    added = [f"--{name}={value}" for name, value in CPU_FLAGS.items() if name not in named]
    if added:
        env["XLA_FLAGS"] = " ".join([current, *added]).strip()
    return added
