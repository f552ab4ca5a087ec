"""One rollout's camera frame evaluated scalar by scalar: every scalar of the rollout a *lane*, one vector over the
batch (structure of arrays).

Why.  The frame is a few thousand operations on arrays of two to nine numbers (image points, 3x3 matrices, the
carry's small vectors).  Batched by ``vmap`` it is a program of arrays ``(batch, 3, 3)``, ``(batch, 4, 2)``...
whose small reductions, slices and concatenations XLA compiles into some 170 kernels a frame on a GPU, each
reading and writing memory (docs/performance.md, "The ideal loop as one kernel").  The same frame written over
its scalars is only elementwise work on vectors of the batch's length: nothing left for a compiler to split,
and the form a one-kernel program (Pallas) needs, where a block of rollouts is a block of vector lanes.

How.  :class:`LaneEvaluator` interprets a jaxpr (the frame's, traced for one rollout as the loop traces it) with
every array value held as a numpy object array of its shape whose elements are lanes: a JAX value of the lane
shape (``()`` for one rollout, which ``vmap`` then batches; ``(block,)`` inside a kernel) or, where the value
does not depend on the rollout, a numpy scalar (folded at trace time).  Elementwise primitives are bound once
per element; the data movement (slices, reshapes, broadcasts, concatenation, padding, ``dynamic_slice``) only
rearranges elements; reductions, ``argmax`` and ``dot_general`` become chains of elementwise operations;
``scan`` is unrolled, ``cond`` evaluates its branches and selects; JAX's threefry keys are their two words
(:func:`threefry2x32`, the counter scheme of ``jax_threefry_partitionable``).  A primitive it does not know is
a ``NotImplementedError`` naming it.  The arithmetic of each element is the same as the reference program's;
sums and products of a reduction or a ``dot_general`` are taken left to right, so results agree to rounding.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.extend import core as jcore

# Elementwise primitives: bound element by element, their params unchanged.
ELEMENTWISE = frozenset({
    "add", "sub", "mul", "div", "neg", "max", "min", "abs", "sign", "floor", "ceil", "round", "rem", "square",
    "integer_pow", "clamp", "select_n", "eq", "ne", "lt", "le", "gt", "ge", "and", "or", "not", "xor",
    "is_finite", "nextafter", "shift_left", "shift_right_logical", "shift_right_arithmetic", "population_count",
    "clz", "exp", "exp2", "log", "log1p", "expm1", "sqrt", "rsqrt", "cbrt", "sin", "cos", "tan", "asin", "acos",
    "atan", "atan2", "sinh", "cosh", "tanh", "asinh", "acosh", "atanh", "logistic", "erf", "erfc", "erf_inv",
    "pow", "convert_element_type", "bitcast_convert_type", "copy", "copy_p", "reduce_precision", "add_any",
})  # fmt: skip
IDENTITY = frozenset({
    "stop_gradient", "optimization_barrier", "sharding_constraint", "reshard", "mesh_cast", "random_wrap", "random_unwrap",
})  # fmt: skip
REDUCERS = {  # a reduction and the binary primitive it folds its elements with
    "reduce_sum": lax.add_p, "reduce_prod": lax.mul_p, "reduce_max": lax.max_p, "reduce_min": lax.min_p,
    "reduce_and": lax.and_p, "reduce_or": lax.or_p, "reduce_xor": lax.xor_p,
}  # fmt: skip
_CALL_PARAMS = ("jaxpr", "call_jaxpr", "fun_jaxpr")  # jit, custom_jvp / custom_vjp, checkpoint

_THREEFRY_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))
_THREEFRY_PARITY = np.uint32(0x1BD11BDA)


def is_lane(x) -> bool:
    """Whether the element ``x`` depends on the rollout (a JAX value), rather than being a folded numpy scalar."""
    return not isinstance(x, np.generic)


def obj(shape: Sequence[int]) -> np.ndarray:
    return np.empty(tuple(shape), dtype=object)


def constant_elements(value) -> np.ndarray:
    """A concrete array (numpy or JAX; a key array as its words) as an object array of numpy scalars."""
    if isinstance(value, jax.Array) and jax.dtypes.issubdtype(value.dtype, jax.dtypes.prng_key):
        value = jax.random.key_data(value)
    a = np.asarray(value)
    out = obj(a.shape)
    for idx in np.ndindex(a.shape):
        out[idx] = a[idx]
    return out


def is_traced(x) -> bool:
    """Whether ``x`` is a value being traced (it depends on the rollout) rather than a concrete array."""
    if isinstance(x, np.ndarray | np.generic | int | float | bool):
        return False
    tracer = getattr(jax.core, "Tracer", None)
    return isinstance(x, tracer) if tracer is not None else not jax.core.is_concrete(x)


def is_key(aval) -> bool:
    return jax.dtypes.issubdtype(getattr(aval, "dtype", None), jax.dtypes.prng_key)


def dce(jaxpr: jcore.Jaxpr) -> list:
    """The equations of ``jaxpr`` that its outputs need, in order (the primitives here have no effects)."""
    live = {v for v in jaxpr.outvars if isinstance(v, jcore.Var)}
    keep = []
    for eqn in reversed(jaxpr.eqns):
        if any(v in live for v in eqn.outvars if isinstance(v, jcore.Var)) or eqn.effects:
            keep.append(eqn)
            live.update(v for v in eqn.invars if isinstance(v, jcore.Var))
    return keep[::-1]


class LaneEvaluator:
    """Interprets jaxprs over lanes of ``lane_shape`` (module docstring).

    Args:
      lane_shape: the shape of one lane: ``()`` (one rollout; ``vmap`` adds the batch) or ``(block,)`` (a block of
        rollouts inside a kernel).
    """

    def __init__(self, lane_shape: tuple[int, ...] = (), roll_scans: bool = False):
        self.lane_shape = tuple(lane_shape)
        self.roll_scans = roll_scans  # a scan without xs and ys as a fori_loop over lanes, not unrolled
        self._host = jax.devices("cpu")[0]

    # -- elements --------------------------------------------------------------------------------------------------
    def lane(self, x, dtype=None):
        """``x`` as a lane (a numpy scalar broadcast to the lane shape), in ``dtype`` if given."""
        if is_lane(x):
            return x if dtype is None or x.dtype == dtype else lax.convert_element_type(x, dtype)
        dtype = x.dtype if dtype is None else dtype
        return jnp.full(self.lane_shape, x, dtype=dtype)

    def bind(self, prim, *args, **params):
        """``prim`` on elements: folded on the host when none is a lane, else on lanes (numpy scalars broadcast)."""
        if not any(is_lane(a) for a in args):
            with jax.ensure_compile_time_eval(), jax.default_device(self._host):
                out = prim.bind(*(jnp.asarray(a) for a in args), **params)
            return np.asarray(out)[()]
        return prim.bind(*(self.lane(a) for a in args), **params)

    def add(self, a, b):
        return self.bind(lax.add_p, a, b)

    def mul(self, a, b):
        return self.bind(lax.mul_p, a, b)

    def select(self, pred, on_false, on_true):
        if not is_lane(pred):
            return on_true if bool(pred) else on_false
        if on_false is on_true:
            return on_true
        return self.bind(lax.select_n_p, pred, on_false, on_true)

    # -- arrays ----------------------------------------------------------------------------------------------------
    def explode(self, x) -> np.ndarray:
        """A JAX value of one rollout (or a concrete array) as an object array of lanes (keys: their words)."""
        if not is_traced(x):
            return constant_elements(x)
        if is_key(x.aval):
            x = jax.random.key_data(x)
        flat = jnp.reshape(x, (-1,))
        out = obj(x.shape)
        for k, idx in enumerate(np.ndindex(x.shape)):
            out[idx] = lax.squeeze(lax.slice(flat, (k,), (k + 1,)), (0,))
        return out

    def implode(self, elements: np.ndarray, aval) -> jax.Array:
        """The object array ``elements`` as one JAX value of ``aval``'s shape and dtype (the inverse of explode)."""
        dtype = jnp.uint32 if is_key(aval) else aval.dtype
        flat = [self.lane(e, dtype) for e in elements.reshape(-1)]
        out = jnp.stack(flat).reshape(elements.shape + self.lane_shape) if flat else jnp.zeros(elements.shape, dtype)
        return jax.random.wrap_key_data(out) if is_key(aval) else out

    # -- the interpreter -------------------------------------------------------------------------------------------
    def eval_jaxpr(self, jaxpr: jcore.Jaxpr, consts: Sequence[np.ndarray], args: Sequence[np.ndarray]) -> list[np.ndarray]:
        env: dict = {}

        def read(v):
            if isinstance(v, jcore.Literal):
                return constant_elements(np.asarray(v.val, dtype=None if is_key(v.aval) else v.aval.dtype))
            return env[v]

        for var, val in zip(jaxpr.constvars, consts, strict=True):
            env[var] = val
        for var, val in zip(jaxpr.invars, args, strict=True):
            env[var] = val
        for eqn in dce(jaxpr):
            outs = self.apply(eqn, [read(v) for v in eqn.invars])
            for var, val in zip(eqn.outvars, outs, strict=True):
                want = tuple(var.aval.shape) + ((2,) if is_key(var.aval) else ())
                if val.shape != want:
                    raise AssertionError(f"loop.lanes: {eqn.primitive.name} gave elements {val.shape}, not {want}: {eqn}")
                if isinstance(var, jcore.Var):
                    env[var] = val
        return [read(v) for v in jaxpr.outvars]

    def apply(self, eqn, ins: list[np.ndarray]) -> list[np.ndarray]:
        name, params = eqn.primitive.name, eqn.params
        if name in ELEMENTWISE:
            shape = eqn.outvars[0].aval.shape
            out = obj(shape)
            ins = [np.broadcast_to(a, shape) for a in ins]  # lax broadcasts size-1 dimensions of equal ranks
            for idx in np.ndindex(shape):
                els = [a[idx] for a in ins]
                out[idx] = (
                    self.select(els[0], *els[1:])
                    if name == "select_n" and len(els) == 3
                    else self.bind(eqn.primitive, *els, **params)
                )
            return [out]
        if name in IDENTITY:
            return list(ins)
        if name in REDUCERS:
            return self._reduce(eqn, ins, tuple(params["axes"]), REDUCERS[name])
        handler = getattr(self, "_" + name.replace("-", "_"), None)
        if handler is not None:
            return handler(eqn, ins, **params)
        for key in _CALL_PARAMS:
            if key in params:
                return self.eval_sub(params[key], ins)
        raise NotImplementedError(f"the lane evaluator has no rule for the primitive {name!r} (loop.lanes)")

    # -- data movement ---------------------------------------------------------------------------------------------
    def _broadcast_in_dim(self, eqn, ins, *, shape, broadcast_dimensions, **_):
        (x,) = ins
        expanded = [1] * len(shape)
        for i, d in enumerate(broadcast_dimensions):
            expanded[d] = x.shape[i]
        return [np.broadcast_to(x.reshape(expanded), shape).copy()]

    def _reshape(self, eqn, ins, *, new_sizes, dimensions=None, **_):
        x = ins[0] if dimensions is None else np.transpose(ins[0], dimensions)
        return [x.reshape(new_sizes)]

    def _squeeze(self, eqn, ins, *, dimensions):
        return [np.squeeze(ins[0], axis=tuple(dimensions))]

    def _transpose(self, eqn, ins, *, permutation):
        return [np.transpose(ins[0], permutation).copy()]

    def _rev(self, eqn, ins, *, dimensions):
        return [np.flip(ins[0], axis=tuple(dimensions)).copy()]

    def _slice(self, eqn, ins, *, start_indices, limit_indices, strides):
        strides = strides or (1,) * len(start_indices)
        return [ins[0][tuple(slice(s, e, st) for s, e, st in zip(start_indices, limit_indices, strides, strict=True))].copy()]

    def _concatenate(self, eqn, ins, *, dimension):
        return [np.concatenate(ins, axis=dimension)]

    @staticmethod
    def _new_axis(params, big: tuple, small: tuple, n: int) -> int:
        """The axis of size ``n`` that ``big`` has and ``small`` lacks (``params["axis"]`` where given)."""
        if "axis" in params:
            return int(params["axis"]) % len(big)
        for a in range(len(big)):
            if big[a] == n and big[:a] + big[a + 1 :] == small:
                return a
        raise NotImplementedError(f"loop.lanes: no axis of {n} takes {small} to {big}")

    def _stack(self, eqn, ins, **params):  # newer JAX: jnp.stack as one primitive
        axis = self._new_axis(params, tuple(eqn.outvars[0].aval.shape), tuple(eqn.invars[0].aval.shape), len(ins))
        return [np.stack(ins, axis=axis)]

    def _unstack(self, eqn, ins, **params):
        axis = self._new_axis(params, tuple(eqn.invars[0].aval.shape), tuple(eqn.outvars[0].aval.shape), len(eqn.outvars))
        return [np.take(ins[0], i, axis=axis).copy() for i in range(len(eqn.outvars))]

    def _platform_index(self, eqn, ins, *, platforms, has_default=False, **_):
        """The branch of ``lax.platform_dependent`` for the device the program is for (a constant)."""
        here = {"gpu": {"cuda", "rocm", "gpu"}}.get(jax.default_backend(), {jax.default_backend()})
        default = len(platforms) if has_default else None
        for i, names in enumerate(platforms):
            if names is None:
                default = i
            elif here & set(names):
                return [constant_elements(np.int32(i))]
        if default is None:
            raise NotImplementedError(f"loop.lanes: no branch of {platforms} for {sorted(here)}")
        return [constant_elements(np.int32(default))]

    def _split(self, eqn, ins, *, sizes, axis):
        return list(np.split(ins[0], np.cumsum(sizes)[:-1], axis=axis))

    def _pad(self, eqn, ins, *, padding_config):
        x, pv = ins
        shape = [lo + hi + n + max(n - 1, 0) * inner for n, (lo, hi, inner) in zip(x.shape, padding_config, strict=True)]
        grown = [
            max(lo, 0) + max(hi, 0) + n + max(n - 1, 0) * inner
            for n, (lo, hi, inner) in zip(x.shape, padding_config, strict=True)
        ]
        out = obj(grown)
        out[...] = pv[()]
        out[tuple(slice(max(lo, 0), max(lo, 0) + (n - 1) * (inner + 1) + 1 if n else max(lo, 0), inner + 1)
                  for n, (lo, _, inner) in zip(x.shape, padding_config, strict=True))] = x  # fmt: skip
        crop = tuple(slice(-min(lo, 0), -min(lo, 0) + s) for s, (lo, _, _) in zip(shape, padding_config, strict=True))
        return [out[crop].copy()]

    def _iota(self, eqn, ins, *, dtype, shape, dimension, **_):
        ramp = np.arange(shape[dimension]).reshape([-1 if d == dimension else 1 for d in range(len(shape))])
        return [constant_elements(np.broadcast_to(ramp, shape).astype(dtype))]

    def _dynamic_slice(self, eqn, ins, *, slice_sizes):
        x, starts = ins[0], [s[()] for s in ins[1:]]
        options = []
        for n, size, s in zip(x.shape, slice_sizes, starts, strict=True):
            if is_lane(s):
                options.append(range(n - size + 1))
            else:
                options.append((int(np.clip(int(s), 0, n - size)),))
        clamped = [
            self.bind(lax.clamp_p, np.asarray(0, s.dtype), s, np.asarray(n - size, s.dtype)) if is_lane(s) else None
            for n, size, s in zip(x.shape, slice_sizes, starts, strict=True)
        ]
        out = None
        for combo in itertools.product(*options):
            piece = x[tuple(slice(c, c + size) for c, size in zip(combo, slice_sizes, strict=True))]
            if out is None:
                out = piece.copy()
                continue
            hit = None
            for c, cl in zip(combo, clamped, strict=True):
                if cl is not None:
                    e = self.bind(lax.eq_p, cl, np.asarray(c, cl.dtype))
                    hit = e if hit is None else self.bind(lax.and_p, hit, e)
            for idx in np.ndindex(out.shape):
                out[idx] = self.select(hit, out[idx], piece[idx])
        return [out]

    # -- gathers and scatters at constant indices (``x.at[i]``, ``x[i]`` with Python indices) ----------------------
    @staticmethod
    def _constant_indices(indices: np.ndarray, name: str) -> np.ndarray:
        if any(is_lane(e) for e in indices.reshape(-1)):
            raise NotImplementedError(f"loop.lanes: {name} at indices that depend on the rollout")
        return np.vectorize(int, otypes=[np.int64])(indices) if indices.size else np.zeros(indices.shape, np.int64)

    @staticmethod
    def _no_batching(dn, name: str) -> None:
        if getattr(dn, "operand_batching_dims", ()):
            raise NotImplementedError(f"loop.lanes: {name} with batching dimensions")

    def _gather(self, eqn, ins, *, dimension_numbers, slice_sizes, mode, fill_value=None, **_):
        operand, indices = ins
        idx, dn = self._constant_indices(indices, "gather"), dimension_numbers
        self._no_batching(dn, "gather")
        shape = tuple(eqn.outvars[0].aval.shape)
        batch_dims = [d for d in range(len(shape)) if d not in dn.offset_dims]
        window = [d for d in range(operand.ndim) if d not in dn.collapsed_slice_dims]
        drop = "FILL_OR_DROP" in str(mode)
        fill = np.asarray(
            np.nan if fill_value is None and jnp.issubdtype(eqn.outvars[0].aval.dtype, jnp.floating) else (fill_value or 0),
            eqn.outvars[0].aval.dtype,
        )[()]
        out = obj(shape)
        for o in np.ndindex(shape):
            vec = idx[tuple(o[d] for d in batch_dims)]
            start = [0] * operand.ndim
            for k, od in enumerate(dn.start_index_map):
                start[od] = int(vec[k])
            if drop and any(not 0 <= start[d] <= operand.shape[d] - slice_sizes[d] for d in range(operand.ndim)):
                out[o] = fill
                continue
            start = [int(np.clip(start[d], 0, operand.shape[d] - slice_sizes[d])) for d in range(operand.ndim)]
            for j, od in enumerate(window):
                start[od] += o[dn.offset_dims[j]]
            out[o] = operand[tuple(start)]
        return [out]

    def _scatter_rule(self, eqn, ins, combine, name, *, dimension_numbers, mode, **_):
        operand, indices, updates = ins
        idx, dn = self._constant_indices(indices, name), dimension_numbers
        self._no_batching(dn, name)
        out = operand.copy()
        scatter_dims = [d for d in range(updates.ndim) if d not in dn.update_window_dims]
        window = [d for d in range(operand.ndim) if d not in dn.inserted_window_dims]
        size = [1] * operand.ndim
        for j, od in enumerate(window):
            size[od] = updates.shape[dn.update_window_dims[j]]
        clip = "CLIP" in str(mode)
        for u in np.ndindex(updates.shape):
            vec = idx[tuple(u[d] for d in scatter_dims)]
            start = [0] * operand.ndim
            for k, od in enumerate(dn.scatter_dims_to_operand_dims):
                start[od] = int(vec[k])
            if clip:
                start = [int(np.clip(start[d], 0, operand.shape[d] - size[d])) for d in range(operand.ndim)]
            elif any(not 0 <= start[d] <= operand.shape[d] - size[d] for d in range(operand.ndim)):
                continue  # out of bounds: dropped
            for j, od in enumerate(window):
                start[od] += u[dn.update_window_dims[j]]
            t = tuple(start)
            out[t] = updates[u] if combine is None else self.bind(combine, out[t], updates[u])
        return [out]

    def _scatter(self, eqn, ins, **params):
        return self._scatter_rule(eqn, ins, None, "scatter", **params)

    def _scatter_add(self, eqn, ins, **params):
        return self._scatter_rule(eqn, ins, lax.add_p, "scatter-add", **params)

    def _scatter_mul(self, eqn, ins, **params):
        return self._scatter_rule(eqn, ins, lax.mul_p, "scatter-mul", **params)

    # -- reductions and products -----------------------------------------------------------------------------------
    def _fold(self, prim, values):
        acc = values[0]
        for v in values[1:]:
            acc = self.bind(prim, acc, v)
        return acc

    def _reduce(self, eqn, ins, axes, prim):
        x = ins[0]
        rest = [d for d in range(x.ndim) if d not in axes]
        moved = np.transpose(x, rest + list(axes))
        out_shape = moved.shape[: len(rest)]
        moved = moved.reshape((*out_shape, -1))
        out = obj(out_shape)
        for idx in np.ndindex(out_shape):
            out[idx] = self._fold(prim, list(moved[idx]))
        return [out]

    def _arg(self, eqn, ins, axes, index_dtype, better):
        x = ins[0]
        (axis,) = axes
        moved = np.moveaxis(x, axis, -1)
        out = obj(moved.shape[:-1])
        floating = jnp.issubdtype(eqn.invars[0].aval.dtype, jnp.floating)
        for idx in np.ndindex(out.shape):
            vals = list(moved[idx])
            if eqn.invars[0].aval.dtype == jnp.bool_:
                vals = [
                    self.bind(lax.convert_element_type_p, v, new_dtype=jnp.int32, weak_type=False, sharding=None) for v in vals
                ]
            best, at = vals[0], np.asarray(0, index_dtype)[()]
            for j, v in enumerate(vals[1:], start=1):
                take = self.bind(better, v, best)
                if floating:  # a NaN wins, the first one (lax.argmax's comparator)
                    nan_v = self.bind(lax.ne_p, v, v)
                    num_best = self.bind(lax.eq_p, best, best)
                    take = self.bind(lax.or_p, take, self.bind(lax.and_p, nan_v, num_best))
                best = self.select(take, best, v)
                at = self.select(take, at, np.asarray(j, index_dtype)[()])
            out[idx] = at
        return [out]

    def _argmax(self, eqn, ins, *, axes, index_dtype):
        return self._arg(eqn, ins, tuple(axes), index_dtype, lax.gt_p)

    def _argmin(self, eqn, ins, *, axes, index_dtype):
        return self._arg(eqn, ins, tuple(axes), index_dtype, lax.lt_p)

    def _dot_general(self, eqn, ins, *, dimension_numbers, preferred_element_type=None, **_):
        lhs, rhs = ins
        (lc, rc), (lb, rb) = dimension_numbers
        lf = [d for d in range(lhs.ndim) if d not in lc and d not in lb]
        rf = [d for d in range(rhs.ndim) if d not in rc and d not in rb]
        batch_shape = tuple(lhs.shape[d] for d in lb)
        m_shape, n_shape = tuple(lhs.shape[d] for d in lf), tuple(rhs.shape[d] for d in rf)
        k = math.prod(lhs.shape[d] for d in lc)
        L = np.transpose(lhs, list(lb) + lf + list(lc)).reshape(math.prod(batch_shape), math.prod(m_shape), k)
        R = np.transpose(rhs, list(rb) + rf + list(rc)).reshape(math.prod(batch_shape), math.prod(n_shape), k)
        out = obj((L.shape[0], L.shape[1], R.shape[1]))
        out_dtype = eqn.outvars[0].aval.dtype
        for b, i, j in np.ndindex(out.shape):
            terms = [self.mul(L[b, i, t], R[b, j, t]) for t in range(k)]
            acc = self._fold(lax.add_p, terms)
            if np.dtype(getattr(acc, "dtype", out_dtype)) != out_dtype:
                acc = self.bind(lax.convert_element_type_p, acc, new_dtype=out_dtype, weak_type=False, sharding=None)
            out[b, i, j] = acc
        return [out.reshape(batch_shape + m_shape + n_shape)]

    # -- control flow ----------------------------------------------------------------------------------------------
    def eval_sub(self, j, args: Sequence[np.ndarray]) -> list[np.ndarray]:
        """Evaluate a nested jaxpr (a ClosedJaxpr or an open Jaxpr) on ``args``."""
        body, consts = self._sub(j)
        return self.eval_jaxpr(body, consts, args)

    def _sub(self, j) -> tuple[jcore.Jaxpr, list[np.ndarray]]:
        """(jaxpr, its constants as elements) of a ClosedJaxpr or an open Jaxpr."""
        return (j.jaxpr, [self.explode(c) for c in j.consts]) if isinstance(j, jcore.ClosedJaxpr) else (j, [])

    def _scan(self, eqn, ins, *, length, reverse=False, jaxpr, **params):
        if "ft_in" in params:  # newer JAX: the operands' groups (consts, carry, xs) as a flat tree
            groups = params["ft_in"].unpack()
            num_consts, num_carry = len(groups[0]), len(groups[1])
        else:
            num_consts, num_carry = params["num_consts"], params["num_carry"]
        consts, carry, xs = ins[:num_consts], ins[num_consts : num_consts + num_carry], ins[num_consts + num_carry :]
        body, closed_consts = self._sub(jaxpr)
        n_ys = len(eqn.outvars) - num_carry
        if self.roll_scans and not xs and not n_ys:
            shapes = [c.shape for c in carry]
            dtypes = flat_dtypes([v.aval for v in body.invars[num_consts:]])

            def step(i, flat):
                outs = self.eval_jaxpr(body, closed_consts, list(consts) + unflat_lanes(list(flat), shapes))
                return tuple(self.lane(e, d) for e, d in zip(flat_lanes(outs), dtypes, strict=True))

            flat = lax.fori_loop(0, length, step, tuple(self.lane(e, d) for e, d in zip(flat_lanes(carry), dtypes, strict=True)))
            return unflat_lanes(list(flat), shapes)
        ys_steps = []
        for i in reversed(range(length)) if reverse else range(length):
            outs = self.eval_jaxpr(body, closed_consts, list(consts) + list(carry) + [x[i] for x in xs])
            carry, ys = outs[:num_carry], outs[num_carry:]
            ys_steps.append(ys)
        if reverse:
            ys_steps = ys_steps[::-1]
        stacked = [np.stack([step[j] for step in ys_steps]) if ys_steps else obj((0,)) for j in range(n_ys)]
        return list(carry) + stacked

    def _cond(self, eqn, ins, *, branches, **_):
        index, ops = ins[0][()], ins[1:]
        if not is_lane(index):
            return self.eval_sub(branches[int(np.clip(int(index), 0, len(branches) - 1))], ops)
        outs = [self.eval_sub(b, ops) for b in branches]
        result = outs[0]
        for k, branch in enumerate(outs[1:], start=1):
            hit = self.bind(lax.eq_p, index, np.asarray(k, index.dtype))
            merged = []
            for a, b in zip(result, branch, strict=True):
                m = obj(a.shape)
                for idx in np.ndindex(a.shape):
                    m[idx] = self.select(hit, a[idx], b[idx])
                merged.append(m)
            result = merged
        return result

    # -- random numbers (threefry keys as their two uint32 words) --------------------------------------------------
    def threefry2x32(self, k1, k2, x1, x2):
        """The Threefry-2x32 hash (20 rounds) of the counter (x1, x2) under the key (k1, k2), on elements."""
        xor, add = (lambda a, b: self.bind(lax.xor_p, a, b)), self.add

        def rotl(v, r):
            left = self.bind(lax.shift_left_p, v, np.uint32(r))
            return self.bind(lax.or_p, left, self.bind(lax.shift_right_logical_p, v, np.uint32(32 - r)))

        ks = (k1, k2, xor(xor(k1, k2), _THREEFRY_PARITY))
        x1, x2 = add(x1, ks[0]), add(x2, ks[1])
        for r in range(5):
            for rot in _THREEFRY_ROTATIONS[r % 2]:
                x1 = add(x1, x2)
                x2 = xor(x1, rotl(x2, rot))
            x1 = add(x1, ks[(r + 1) % 3])
            x2 = add(add(x2, ks[(r + 2) % 3]), np.uint32(r + 1))
        return x1, x2

    @staticmethod
    def _check_threefry(eqn):
        if not jax.config.jax_threefry_partitionable:
            raise NotImplementedError("loop.lanes draws random numbers as jax_threefry_partitionable=True does")
        impl = getattr(eqn.invars[0].aval.dtype, "_impl", None)
        if impl is not None and "threefry" not in str(getattr(impl, "name", "threefry")):
            raise NotImplementedError(f"loop.lanes knows threefry keys only, not {impl}")

    def _random_split(self, eqn, ins, *, shape):
        self._check_threefry(eqn)
        (keys,) = ins
        out = obj(keys.shape[:-1] + tuple(shape) + (2,))
        for s in np.ndindex(keys.shape[:-1]):
            for j, idx in enumerate(np.ndindex(tuple(shape))):
                b1, b2 = self.threefry2x32(keys[(*s, 0)], keys[(*s, 1)], np.uint32(0), np.uint32(j))
                out[s + idx + (0,)], out[s + idx + (1,)] = b1, b2
        return [out]

    def _random_bits(self, eqn, ins, *, bit_width, shape):
        self._check_threefry(eqn)
        if bit_width not in (8, 16, 32):
            raise NotImplementedError(f"loop.lanes draws random bits of 8, 16 or 32 bits, not {bit_width}")
        (keys,) = ins
        dtype = np.dtype(f"uint{bit_width}")
        out = obj(keys.shape[:-1] + tuple(shape))
        for s in np.ndindex(keys.shape[:-1]):
            for j, idx in enumerate(np.ndindex(tuple(shape))):
                b1, b2 = self.threefry2x32(keys[(*s, 0)], keys[(*s, 1)], np.uint32(0), np.uint32(j))
                bits = self.bind(lax.xor_p, b1, b2)
                if bit_width != 32:
                    bits = self.bind(lax.convert_element_type_p, bits, new_dtype=dtype, weak_type=False, sharding=None)
                out[s + idx] = bits
        return [out]


def flat_lanes(arrays: Sequence[np.ndarray]) -> list:
    """Every element of ``arrays``, in order."""
    return [e for a in arrays for e in a.reshape(-1)]


def unflat_lanes(flat: Sequence, shapes: Sequence[tuple[int, ...]]) -> list[np.ndarray]:
    """The inverse of :func:`flat_lanes`."""
    out, k = [], 0
    for shape in shapes:
        n = math.prod(shape)
        a = obj(shape)
        for j, idx in enumerate(np.ndindex(shape)):
            a[idx] = flat[k + j]
        out.append(a)
        k += n
    return out


def lane_shapes(avals) -> list[tuple[int, ...]]:
    """The element shape of each aval (a key: its two words)."""
    return [tuple(a.shape) + ((2,) if is_key(a) else ()) for a in avals]


def lane_dtypes(avals) -> list:
    return [np.dtype(np.uint32) if is_key(a) else np.dtype(a.dtype) for a in avals]


def scan_as_lanes(step: Callable, carry0, xs):
    """``jax.lax.scan(lambda c, x: (step(c, x), None), carry0, xs)[0]`` with ``step`` evaluated over lanes.

    For one rollout (no batch axis; ``vmap`` it): the carry's and the step's every scalar is a separate value, so
    that the batched program holds one array of the batch's length for each (module docstring).
    """
    closed = jax.make_jaxpr(step)(carry0, jax.tree.map(lambda x: x[0], xs))
    ev = LaneEvaluator(())
    leaves, treedef = jax.tree.flatten(carry0)
    c_avals = [jax.typeof(x) for x in leaves]
    c_shapes, c_dtypes = lane_shapes(c_avals), flat_dtypes(c_avals)
    consts = [ev.explode(c) for c in closed.consts]
    x_words = [jnp.reshape(key_words(x), (x.shape[0], -1)) for x in jax.tree.leaves(xs)]
    x_shapes = [tuple(key_words(x).shape[1:]) for x in jax.tree.leaves(xs)]
    flat0 = [ev.lane(e, d) for e, d in zip(flat_lanes([ev.explode(x) for x in leaves]), c_dtypes, strict=True)]

    def body(flat, x_flat):
        args = unflat_lanes(flat, c_shapes) + unflat_lanes(x_flat, x_shapes)
        outs = ev.eval_jaxpr(closed.jaxpr, consts, args)
        return [ev.lane(e, d) for e, d in zip(flat_lanes(outs), c_dtypes, strict=True)], None

    x_flat = [w[:, k] for w in x_words for k in range(w.shape[1])]
    flat, _ = lax.scan(body, flat0, x_flat)
    arrays = unflat_lanes(flat, c_shapes)
    return jax.tree.unflatten(treedef, [ev.implode(a, av) for a, av in zip(arrays, c_avals, strict=True)])


def key_words(x):
    """``x``, a key array as its uint32 words (trailing axis of 2)."""
    return jax.random.key_data(x) if is_key(jax.typeof(x)) else x


def flat_dtypes(avals) -> list:
    """The dtype of every element of ``avals``, in the order of :func:`flat_lanes` (a key: two uint32 words)."""
    return [d for s, d in zip(lane_shapes(avals), lane_dtypes(avals), strict=True) for _ in range(math.prod(s))]
