"""The ideal loop's whole horizon as one Pallas kernel per block of rollouts (``LoopSettings.frame_kernel = "pallas"``).

The frame is traced for one rollout as the loop traces it, then evaluated over lanes (``loop.lanes``) inside a
``pallas_call`` whose program instance owns ``block`` rollouts: it reads their carry and the frame's constants
(the parameters, the controller's model, the plant's arrays) as rows of 32-bit words, runs every frame in a
``fori_loop`` with the carry held in registers, and writes the last carry once.  On a GPU the kernel goes
through Triton; elsewhere Pallas interprets it (for tests: slow, the same arithmetic).

The rollout is traced without its batch axis: ``pallas_frames`` is a ``jax.custom_batching.custom_vmap``
function, whose batching rule is where the kernel is built, over the batch that ``vmap`` brings (without a batch,
the frames run as the reference scan).  What goes in and out:

- rows ``consts``: every scalar of the frame's closed-over values that depend on the rollout (the other ones are
  folded into the program), as int32 words (floats bit-cast, booleans 0/1);
- rows ``carry``: every scalar of the FrameCarry, the same way, in and out;
- rows ``keys``: the frames' keys, two words a frame.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.extend import core as jcore

from .lanes import LaneEvaluator, flat_dtypes, flat_lanes, is_key, is_traced, key_words, lane_dtypes, lane_shapes, unflat_lanes

# Rollouts a program instance owns, and the warps that run it (one rollout a thread at the default).  Part of
# the compiled program (the compile cache keys on it); PUSHVS_PALLAS_BLOCK / PUSHVS_PALLAS_WARPS override them.
BLOCK = 128
NUM_WARPS = 4


def _block() -> tuple[int, int]:
    block = int(os.environ.get("PUSHVS_PALLAS_BLOCK", BLOCK))
    warps = int(os.environ.get("PUSHVS_PALLAS_WARPS", NUM_WARPS))
    if block < 1 or block & (block - 1):
        raise ValueError(f"PUSHVS_PALLAS_BLOCK must be a power of two, got {block}")
    return block, warps


_WORD_DTYPES = (np.dtype(np.float32), np.dtype(np.int32), np.dtype(np.uint32), np.dtype(np.bool_))


def _check_words(dtypes, what: str) -> None:
    bad = sorted({str(d) for d in dtypes if d not in _WORD_DTYPES})
    if bad:
        raise NotImplementedError(
            f"frame_kernel 'pallas' moves 32-bit words and booleans; the {what} has {bad} (use dtype float32)"
        )


def _to_words(x: jax.Array) -> jax.Array:
    """(batch, ...) of one of _WORD_DTYPES -> (n, batch) int32 rows."""
    x = key_words(x)
    x = jnp.reshape(x, (x.shape[0], -1))
    if x.dtype == jnp.bool_:
        w = x.astype(jnp.int32)
    elif x.dtype == jnp.int32:
        w = x
    else:
        w = lax.bitcast_convert_type(x, jnp.int32)
    return w.T


def _from_words(rows: jax.Array, aval, batch: int) -> jax.Array:
    """The inverse of _to_words for one leaf of ``aval`` (no batch axis)."""
    dtype = jnp.uint32 if is_key(aval) else aval.dtype
    shape = tuple(aval.shape) + ((2,) if is_key(aval) else ())
    if dtype == jnp.bool_:
        x = rows != 0
    elif dtype == jnp.int32:
        x = rows
    else:
        x = lax.bitcast_convert_type(rows, dtype)
    x = jnp.reshape(x.T, (batch, *shape))
    return jax.random.wrap_key_data(x) if is_key(aval) else x


def _word_to_lane(w, dtype):
    if dtype == np.bool_:
        return w != 0
    if dtype == np.int32:
        return w
    return lax.bitcast_convert_type(w, dtype)


def _lane_to_word(x, dtype):
    if dtype == np.bool_:
        return x.astype(jnp.int32)
    if dtype == np.int32:
        return x
    return lax.bitcast_convert_type(x, jnp.int32)


def pallas_frames(step: Callable, carry0, keys):
    """``jax.lax.scan(lambda c, k: (step(c, k), None), carry0, keys)[0]``, as one Pallas kernel under ``vmap``.

    For one rollout (no batch axis), as ``loop.rollout`` traces it; ``keys``: (n_frames, 2) uint32, one per frame.
    """
    keys = key_words(keys)
    closed = jax.make_jaxpr(step)(carry0, keys[0])
    dynamic = [i for i, c in enumerate(closed.consts) if is_traced(c)]
    dyn_consts = [closed.consts[i] for i in dynamic]
    leaves, treedef = jax.tree.flatten(carry0)
    carry_avals = [jax.typeof(x) for x in leaves]
    const_avals = [jax.typeof(c) for c in dyn_consts]
    _check_words(lane_dtypes(carry_avals), "carry")
    _check_words(lane_dtypes(const_avals), "frame's constants")

    @jax.custom_batching.custom_vmap
    def frames(consts, carry, ks):
        full = list(closed.consts)
        for i, c in zip(dynamic, consts, strict=True):
            full[i] = c

        frame = jcore.jaxpr_as_fun(jcore.ClosedJaxpr(closed.jaxpr, full))

        def body(c, k):
            return frame(*c, k), None

        return lax.scan(body, list(carry), ks)[0]

    @frames.def_vmap
    def _batched(axis_size, in_batched, consts, carry, ks):
        def batch(x, b):
            return x if b else jnp.broadcast_to(x, (axis_size, *jnp.shape(x)))

        consts = [batch(x, b) for x, b in zip(consts, in_batched[0], strict=True)]
        carry = [batch(x, b) for x, b in zip(carry, in_batched[1], strict=True)]
        ks = batch(ks, in_batched[2])
        out = _kernel_call(closed, dynamic, const_avals, carry_avals, consts, carry, ks, axis_size)
        return out, [True] * len(out)

    return jax.tree.unflatten(treedef, frames(dyn_consts, leaves, keys))


def _kernel_call(closed, dynamic, const_avals, carry_avals, consts, carry, ks, batch: int) -> list:
    from jax.experimental import pallas as pl

    block, warps = _block()
    padded = -(-batch // block) * block
    n_frames = ks.shape[1]

    def rows(xs):
        if not xs:
            return jnp.zeros((1, batch), jnp.int32)
        return jnp.concatenate([_to_words(x) for x in xs], axis=0)

    def pad(r):
        return jnp.pad(r, ((0, 0), (0, padded - batch)), mode="edge") if padded > batch else r

    c_rows, s_rows = pad(rows(consts)), pad(rows(carry))
    k_rows = pad(jnp.reshape(jnp.moveaxis(lax.bitcast_convert_type(ks, jnp.int32), 0, -1), (2 * n_frames, batch)))
    const_shapes, const_flat_dtypes = lane_shapes(const_avals), flat_dtypes(const_avals)
    carry_shapes, carry_flat_dtypes = lane_shapes(carry_avals), flat_dtypes(carry_avals)
    dynamic_set = set(dynamic)
    folded = {i: c for i, c in enumerate(closed.consts) if i not in dynamic_set}

    def kernel(c_ref, s_ref, k_ref, o_ref):
        ev = LaneEvaluator((block,), roll_scans=True)
        folded_els = {i: ev.explode(c) for i, c in folded.items()}

        def body(t, flat):  # the constants are read in every frame: held in registers all along, they would spill
            dyn = unflat_lanes([_word_to_lane(c_ref[r, :], d) for r, d in enumerate(const_flat_dtypes)], const_shapes)
            consts_els, it = [], iter(dyn)
            for i in range(len(closed.consts)):
                consts_els.append(folded_els[i] if i in folded_els else next(it))
            key = unflat_lanes([lax.bitcast_convert_type(k_ref[2 * t + w, :], jnp.uint32) for w in (0, 1)], [(2,)])[0]
            outs = ev.eval_jaxpr(closed.jaxpr, consts_els, [*unflat_lanes(list(flat), carry_shapes), key])
            return tuple(ev.lane(e, d) for e, d in zip(flat_lanes(outs), carry_flat_dtypes, strict=True))

        flat0 = tuple(_word_to_lane(s_ref[r, :], d) for r, d in enumerate(carry_flat_dtypes))
        flat = lax.fori_loop(0, n_frames, body, flat0)
        for r, (x, d) in enumerate(zip(flat, carry_flat_dtypes, strict=True)):
            o_ref[r, :] = _lane_to_word(x, d)

    on_gpu = jax.devices()[0].platform == "gpu"
    compiler_params = None
    if on_gpu:
        from jax.experimental.pallas import triton as plt

        compiler_params = plt.CompilerParams(num_warps=warps, num_stages=1)

    def spec(n):
        return pl.BlockSpec((n, block), lambda i: (0, i))

    out = pl.pallas_call(
        kernel,
        out_shape=jax.ShapeDtypeStruct(s_rows.shape, jnp.int32),
        grid=(padded // block,),
        in_specs=[spec(c_rows.shape[0]), spec(s_rows.shape[0]), spec(k_rows.shape[0])],
        out_specs=spec(s_rows.shape[0]),
        interpret=not on_gpu,
        name="pushvs_frames",
        compiler_params=compiler_params,
    )(c_rows, s_rows, k_rows)[:, :batch]
    result, r = [], 0
    for aval, shape in zip(carry_avals, carry_shapes, strict=True):
        n = math.prod(shape)
        result.append(_from_words(out[r : r + n], aval, batch))
        r += n
    return result
