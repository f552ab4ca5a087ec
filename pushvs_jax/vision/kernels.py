"""The vision's kernel style: how its small linear algebra is written out for the compiler.

* ``"fused"``: elementwise operations (unrolled small products and Cholesky factors): few, large fused
  kernels on a GPU, but a larger program, slower to compile.
* ``"library"``: ``jnp.matmul``, ``jnp.linalg.solve``, ``eigh``: compact programs, faster to compile; the CPU's
  default and the reference (the goldens).  Not faster to run: on the 2-core CPU, a frame at batch 64 took
  0.95 ms against 0.23 ms with ``"fused"`` (``python benchmarks/frame_roofline.py --batch 64 --set
  run.vision_kernels=STYLE``, 2026-12-25).
* ``"fused-dlt"``: ``"fused"`` as it was before the four-point closed form: four correspondences too go
  through the normalised DLT's 8x8 normal equations and two Gauss-Newton steps (``estimate_homography``'s
  ``solver="normal"``), where ``"fused"`` solves them exactly in closed form (``solver="four-point"``,
  equal to rounding, 40 % fewer operations in the frame: docs/performance.md, "The four-point
  homography").  Kept one key away for A/B runs.
* ``"fused-barrier"``: ``"fused-dlt"``, with the 8x8 Cholesky solves' results behind an optimization barrier
  (``_linalg.cholesky_solve``): on an H100 the batch-65,536 loop of 10 s ran 1.5x faster with it, but two
  GPU compiles of small batches (3 and 8 rollouts) did not finish in 3-4 minutes (the 8 without it: 73 s),
  so it is opt-in (docs/performance.md, "The homography's factorisation").
* ``"auto"`` (the default): ``"library"`` on a CPU, ``"fused"`` on any accelerator.

Both compute the same functions (to rounding).  The style is read while a function is traced: trace under
``with kernel_style(...)``.  The closed loop does so with ``LoopSettings.vision_kernels``, so the style is
part of the key of every compiled rollout.

``traced_once`` (here because the style is part of its key): a function that a traced program calls several
times with the same argument shapes is traced and lowered once (``benchmarks/trace_time.py`` measures it).
"""

from __future__ import annotations

import contextlib
import enum
import functools
from collections.abc import Callable, Iterator
from typing import ParamSpec, TypeVar

import jax
import numpy as np

P = ParamSpec("P")
R = TypeVar("R")


class KernelStyle(enum.StrEnum):
    """The vision's kernel styles (see the module docstring)."""

    AUTO = "auto"
    FUSED = "fused"
    FUSED_BARRIER = "fused-barrier"
    FUSED_DLT = "fused-dlt"
    LIBRARY = "library"


def parse_kernel_style(style: str | KernelStyle) -> KernelStyle:
    """``style`` as a KernelStyle; a ValueError naming the allowed values otherwise."""
    try:
        return KernelStyle(style)
    except ValueError:
        raise ValueError(f"unknown kernel style {style!r}; choose one of {[s.value for s in KernelStyle]}") from None


_ACTIVE: list[KernelStyle] = [KernelStyle.AUTO]  # a stack: the innermost ``kernel_style`` block wins


@contextlib.contextmanager
def kernel_style(style: str | KernelStyle) -> Iterator[KernelStyle]:
    """Trace the vision inside this block with the kernel style ``style`` (a KernelStyle or its value)."""
    _ACTIVE.append(parse_kernel_style(style))
    try:
        yield _ACTIVE[-1]
    finally:
        _ACTIVE.pop()


def active_kernels() -> str:
    """The kernel style in force, resolved: "fused", "fused-dlt", "fused-barrier" or "library"."""
    style = _ACTIVE[-1]
    if style == KernelStyle.AUTO:
        return "library" if jax.default_backend() == "cpu" else "fused"
    return style.value


_FUSED_STYLES = frozenset(s.value for s in (KernelStyle.FUSED, KernelStyle.FUSED_DLT, KernelStyle.FUSED_BARRIER))


def fused() -> bool:
    """Whether the kernel style in force is one of the fused ones ("fused", "fused-dlt", "fused-barrier")."""
    return active_kernels() in _FUSED_STYLES


def four_point() -> bool:
    """Whether the style in force solves four correspondences' homography in closed form ("fused" alone)."""
    return active_kernels() == KernelStyle.FUSED


def solve_barrier() -> bool:
    """Whether the style in force puts the small Cholesky solves' results behind an optimization barrier."""
    return active_kernels() == KernelStyle.FUSED_BARRIER


class _Static:
    """A static argument of ``traced_once``'s jit (a Python number, an enum, a NumPy constant ...), hashed and
    compared by value: a float by its bits, an array by its dtype, shape and bytes."""

    def __init__(self, value) -> None:
        self.value = value
        if isinstance(value, np.ndarray | np.generic):
            a = np.asarray(value)
            self._key: tuple = (type(value), a.dtype.str, a.shape, a.tobytes())
        elif isinstance(value, float):  # by its bits: -0.0 is not 0.0, and a NaN is itself
            self._key = (float, value.hex())
        else:
            self._key = (type(value), value)

    def __hash__(self) -> int:
        return hash(self._key)

    def __eq__(self, other) -> bool:
        return isinstance(other, _Static) and self._key == other._key


def traced_once(fn: Callable[P, R]) -> Callable[P, R]:
    """``fn`` traced once per argument shapes within a traced program, however often the program calls it.

    The rollout calls the same vision and contact functions at several places (the calibration views, the
    first image, every frame; the pushing points on the estimate and on the true object), each of which JAX
    would otherwise trace and lower anew.  Under a trace, the wrapper calls ``fn`` through a nested
    ``jax.jit`` keyed on the kernel style in force, the arguments' shapes and dtypes and the values of the
    arguments that are not JAX arrays (Python numbers, enums, None, NumPy constants: static, as they were):
    later calls with the same key reuse its jaxpr and its lowered function, and XLA inlines the calls, so
    the compiled program computes what it computed before (the closed loop's summaries are bit for bit those
    of the program without it: docs/performance.md).  Called on concrete values (no trace) it is ``fn``
    itself, op by op as before.
    """

    def traced(style: str, tree, statics: tuple, *dynamic):
        leaves, it = [], iter(dynamic)
        where = dict(statics)
        for i in range(tree.num_leaves):
            leaves.append(where[i].value if i in where else next(it))
        args, kwargs = jax.tree.unflatten(tree, leaves)
        with kernel_style(style):
            return fn(*args, **kwargs)

    # fn's name on the nested jit: the compiled program's op names (and a profile's) then read
    # "jit(estimate_homography)" where they would read "jit(traced)"
    traced.__name__ = traced.__qualname__ = getattr(fn, "__name__", "traced")
    traced = jax.jit(traced, static_argnums=(0, 1, 2))

    @functools.wraps(fn)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        leaves, tree = jax.tree.flatten((args, kwargs))
        if not any(isinstance(x, jax.core.Tracer) for x in leaves):
            return fn(*args, **kwargs)
        statics = tuple((i, _Static(x)) for i, x in enumerate(leaves) if not isinstance(x, jax.Array))
        dynamic = [x for x in leaves if isinstance(x, jax.Array)]
        return traced(active_kernels(), tree, statics, *dynamic)

    return wrapper
