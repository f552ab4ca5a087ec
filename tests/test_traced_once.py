"""``vision.kernels.traced_once``: one trace per key within a traced program, the same values, eager calls untouched."""

import jax
import jax.numpy as jnp
import numpy as np

from pushvs_jax.vision.kernels import fused, kernel_style, traced_once


def _counting():
    seen = []

    def f(x, scale, *, offset=None):
        seen.append((x.shape, scale, offset, fused()))
        y = jnp.sin(x) * scale
        return y if offset is None else y + offset

    return f, seen


def test_calls_with_one_key_share_one_trace_and_compute_what_the_function_does():
    f, seen = _counting()
    g = traced_once(f)

    def program(x):
        return g(x, 2.0) + g(x + 1.0, 2.0) + g(x, 2.0, offset=jnp.ones(3))

    x = jnp.linspace(0.0, 1.0, 3)
    got = jax.jit(program)(x)
    assert len(seen) == 2  # (scale 2.0, no offset) once, (scale 2.0, an offset array) once
    want = jax.jit(lambda x: f(x, 2.0) + f(x + 1.0, 2.0) + f(x, 2.0, offset=jnp.ones(3)))(x)
    np.testing.assert_array_equal(np.asarray(got), np.asarray(want))


def test_the_key_holds_static_values_by_their_bits_shapes_and_the_kernel_style():
    f, seen = _counting()
    g = traced_once(f)
    x = jnp.ones(3)
    jax.jit(lambda x: g(x, 0.0) + g(x, -0.0) + g(x, 0.0) + g(jnp.ones(4)[:3] * x, 0.0))(x)
    assert [s[1] for s in seen] == [0.0, -0.0]  # -0.0 is not 0.0; the same shapes and value: one trace
    jax.jit(lambda x: g(x[:2], 0.0))(x)
    assert seen[-1][0] == (2,)  # another shape: traced again
    n = len(seen)
    with kernel_style("fused"):
        jax.jit(lambda x: g(x, 0.0) + 1.0)(x)
        jax.jit(lambda x: g(x, 0.0) + 2.0)(x)
    with kernel_style("library"):
        jax.jit(lambda x: g(x, 0.0) + 3.0)(x)
        jax.jit(lambda x: g(x, 0.0) + 4.0)(x)
    # each style traced once under its own key, in that style; the one "auto" resolves to was traced above
    assert [s[3] for s in seen[n:]] == [not fused()]


def test_numpy_constants_stay_static_and_concrete():
    seen = []

    @traced_once
    def h(x, table):
        seen.append(type(table))
        return x * table.sum()

    table = np.arange(3.0)
    out = jax.jit(lambda x: h(x, table) + h(x, np.arange(3.0)) + h(x, np.arange(3.0) + 1))(jnp.ones(()))
    assert seen == [np.ndarray, np.ndarray]  # equal constants share a trace; the function saw NumPy, not a tracer
    assert float(out) == 3.0 + 3.0 + 6.0


def test_eager_calls_run_the_function_itself():
    f, seen = _counting()
    g = traced_once(f)
    x = jnp.arange(3.0)
    np.testing.assert_array_equal(np.asarray(g(x, 3.0)), np.asarray(f(x, 3.0)))
    assert len(seen) == 2  # each call ran f (no jit in between)
