"""A batched rollout compiled from its kept traced program (``compile_cache.compile_kept``).

``compile_batched(settings, p)`` is ``batched_rollout(settings).lower(p).compile()``, except that with the
compile cache on it compiles the rollout's program as exported by an earlier run of the same code, settings
and input shapes, instead of tracing the loop again (docs/performance.md, "Kept traced programs").
"""

from __future__ import annotations

import jax
import numpy as np

from ..compile_cache import compile_kept, programs_dir
from .settings import RolloutOutput, SmoothSignals, Summary, Trajectory


class KeptRollout:
    """A compiled rollout whose traced program was kept: called like the compiled ``batched_rollout`` (with
    parameters of the structure it was compiled for), it returns the same ``RolloutOutput``."""

    def __init__(self, compiled, tree) -> None:
        self.compiled, self.tree = compiled, tree

    def __call__(self, p) -> RolloutOutput:
        leaves, tree = jax.tree.flatten(p)
        if tree != self.tree:
            raise ValueError(f"the kept rollout takes parameters of structure {self.tree}, got {tree}")
        out = self.compiled(*leaves)
        return RolloutOutput(
            summary=Summary(**out["summary"]),
            trajectory=None if out["trajectory"] is None else Trajectory(**out["trajectory"]),
            signals=None if out["signals"] is None else SmoothSignals(**out["signals"]),
        )

    def memory_analysis(self):
        return self.compiled.memory_analysis()


def _fields(x) -> dict | None:
    return None if x is None else x._asdict()


def compile_batched(fn, p, key: str | None):
    """``fn`` (a ``batched_rollout``) compiled for the shapes of ``p``; from a kept traced program when ``key``
    (what ``fn`` computes beyond its inputs: the repr of its ``LoopSettings``) is given, the compile cache is
    on and the run is one process's (a ``KeptRollout``); otherwise ``fn.lower(p).compile()``."""
    leaves, tree = jax.tree.flatten(p)
    typed = all(isinstance(x, jax.Array | np.ndarray) for x in leaves)  # a Python number's type is JAX's choice
    if key is None or programs_dir() is None or jax.process_count() > 1 or not typed:
        return fn.lower(p).compile()

    def outputs(*leaves):  # built-in containers only: what JAX's serializer writes without registrations
        out = fn(jax.tree.unflatten(tree, leaves))
        return {"summary": out.summary._asdict(), "trajectory": _fields(out.trajectory), "signals": _fields(out.signals)}

    specs = [jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=getattr(x, "sharding", None)) for x in leaves]
    return KeptRollout(compile_kept(outputs, specs, f"batched rollout of {key}; parameters {tree}"), tree)
