"""A batched rollout compiled from its kept traced program (``compile_cache.compile_kept``).

``compile_batched(fn, p, settings)`` is ``fn.lower(p).compile()`` for a ``batched_rollout`` ``fn``, except that with
the compile cache on it compiles the rollout's program as exported by an earlier run of the same code,
settings and input shapes, instead of tracing the loop again (docs/performance.md, "Kept traced programs").
"""

from __future__ import annotations

from ..compile_cache import KeptCall, keepable, kept_call
from .settings import LoopSettings, RolloutOutput, SmoothSignals, Summary, Trajectory


class KeptRollout:
    """A compiled rollout whose traced program was kept: called like the compiled ``batched_rollout`` (with
    parameters of the structure it was compiled for), it returns the same ``RolloutOutput``."""

    def __init__(self, call: KeptCall) -> None:
        self.call = call

    def __call__(self, p) -> RolloutOutput:
        out = self.call(p)
        return RolloutOutput(
            summary=Summary(**out["summary"]),
            trajectory=None if out["trajectory"] is None else Trajectory(**out["trajectory"]),
            signals=None if out["signals"] is None else SmoothSignals(**out["signals"]),
        )

    def memory_analysis(self):
        return self.call.memory_analysis()


def _fields(x) -> dict | None:
    return None if x is None else x._asdict()


def compile_batched(fn, p, settings: LoopSettings | None):
    """``fn`` (``batched_rollout(settings)``) compiled for the shapes of ``p``: from a kept traced program (a
    ``KeptRollout``) when ``settings`` is given (its repr is part of the key) and ``compile_cache.keepable``;
    otherwise ``fn.lower(p).compile()``."""
    if settings is None or not keepable((p,)):
        return fn.lower(p).compile()

    def outputs(p):  # built-in containers only: what JAX's serializer writes without registrations
        out = fn(p)
        return {"summary": out.summary._asdict(), "trajectory": _fields(out.trajectory), "signals": _fields(out.signals)}

    return KeptRollout(kept_call(outputs, (p,), f"batched rollout of {settings!r}"))
