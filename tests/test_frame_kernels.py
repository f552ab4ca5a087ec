"""The frame kernels (``run.frame_kernel``): the lane evaluator (loop.lanes) against the frame as the loop traces
it, its rules against the primitives they replace, its threefry against jax.random, and the horizon as lanes and
as one Pallas kernel (interpreted on the CPU) against the reference scan.  Nothing here compiles a whole loop:
the frame is evaluated op by op (about a second)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import lax
from jax.extend import core as jcore
from pushvs_jax import loop
from pushvs_jax.loop import kernel as kernel_mod
from pushvs_jax.loop.lanes import LaneEvaluator, constant_elements, flat_lanes, obj, scan_as_lanes, unflat_lanes
from pushvs_jax.loop.settings import FrameKernel
from pushvs_jax.study.config import load_config
from pushvs_jax.study.experiment import params_from_config, settings_from_config
from pushvs_jax.vision import KernelStyle, kernel_style


def _as_lanes(x) -> np.ndarray:
    """A concrete array as an object array of 0-d JAX arrays: lanes (not folded constants), evaluated eagerly."""
    a = np.asarray(x)
    out = obj(a.shape)
    for idx in np.ndindex(a.shape):
        out[idx] = jnp.asarray(a[idx])
    return out


def _eval_eagerly(fn, *args):
    """``fn(*args)`` through the lane evaluator, every argument's scalar a lane; the outputs as numpy arrays."""
    closed = jax.make_jaxpr(fn)(*args)
    ev = LaneEvaluator(())
    leaves = jax.tree.leaves(args)
    outs = ev.eval_jaxpr(closed.jaxpr, [ev.explode(c) for c in closed.consts], [_as_lanes(x) for x in leaves])
    out_avals = closed.out_avals
    return [
        np.asarray([np.asarray(e) for e in o.reshape(-1)], dtype=av.dtype).reshape(av.shape)
        for o, av in zip(outs, out_avals, strict=True)
    ]


def test_lane_evaluator_is_the_frame():
    """Three frames of one rollout with pixel noise (threefry bits, erf_inv), the EKF and the fused rectifier: the
    carry through the lane evaluator equals the traced frame's to float32 rounding, its integers and flags exactly."""
    cfg = load_config(
        overrides=["cases=[[4,-6,-50]]", "run.horizon_s=1", "run.dtype=float32", "camera.noise_px=0.3", "vision.filter=ekf"]
    )
    settings = dataclasses.replace(settings_from_config(cfg, record=False), vision_kernels=KernelStyle.FUSED)
    p = jax.tree.map(lambda x: x[0], params_from_config(cfg))
    frame = {}

    def start(q):  # the frame's jaxpr as the loop traces it, and the values it closes over
        with kernel_style(settings.vision_kernels):
            s = loop.loop_start(q, settings)
            closed = jax.make_jaxpr(lambda c, k: s.step(c, k)[0])(s.carry, s.keys[0])
        frame["jaxpr"] = closed.jaxpr
        return closed.consts, s.carry, s.keys

    consts, carry, keys = jax.jit(start)(p)
    reference = jax.jit(jcore.jaxpr_as_fun(jcore.ClosedJaxpr(frame["jaxpr"], consts)))
    ev = LaneEvaluator(())
    const_lanes = [_as_lanes(c) for c in consts]
    treedef = jax.tree.structure(carry)
    want, got = jax.tree.leaves(carry), jax.tree.leaves(carry)
    for f in range(3):
        want = reference(*want, keys[f])
        outs = ev.eval_jaxpr(frame["jaxpr"], const_lanes, [_as_lanes(x) for x in [*got, keys[f]]])
        got = [
            np.asarray([np.asarray(e) for e in o.reshape(-1)], dtype=np.asarray(w).dtype).reshape(np.shape(w))
            for o, w in zip(outs, want, strict=True)
        ]
    want, got = jax.tree.unflatten(treedef, want), jax.tree.unflatten(treedef, got)
    for (path, a), b in zip(jax.tree_util.tree_leaves_with_path(want), jax.tree.leaves(got), strict=True):
        a, b = np.asarray(a), np.asarray(b)
        assert a.dtype == b.dtype, path
        if a.dtype.kind == "f":
            np.testing.assert_allclose(b, a, rtol=2e-5, atol=2e-6, err_msg=jax.tree_util.keystr(path))
        else:
            np.testing.assert_array_equal(b, a, err_msg=jax.tree_util.keystr(path))
    assert int(np.asarray(got.frame)) == 3


def test_lane_rules_match_the_primitives():
    """The rules that rearrange or fold elements, each against the primitive it replaces (float64, exact or to
    the rounding of a reordered sum)."""
    rng = np.random.default_rng(0)
    m = rng.normal(size=(3, 4))
    v = np.array([0.5, np.nan, 2.0, 2.0])
    i = np.int32(5)

    def f(m, v, i):
        a = jnp.dot(m, m.T) @ m  # dot_general
        b = jnp.einsum("ij,ij->i", m, m)  # a batched dot_general
        c = lax.dynamic_slice(m, (i, i - 4), (2, 2))  # clamped start indices, one of them traced
        d = lax.pad(m, 0.5, [(1, -1, 1), (-2, 2, 0)])  # interior, negative and positive padding
        e = jnp.argmax(v), jnp.argmin(jnp.nan_to_num(v)), jnp.argmax(v > 1.0)  # NaN first, ties, booleans
        g = lax.cond(i > 3, lambda x: x * 2.0, lambda x: -x, m)  # a traced branch index
        h = jnp.max(m, axis=0), jnp.any(m > 1.0), jnp.prod(m[0]), m[:, 0]
        k = jnp.concatenate([m.T.reshape(-1), jnp.flip(m, 1)[0]]), jnp.stack([m[0], m[1]], axis=1)
        s = m.at[1, 2].add(3.0).at[:, 0].set(v[:3]).at[0, :2].multiply(2.0), m[jnp.array([2, 0])], m[-1, ::2]  # scatters, gathers
        j = jax.jacfwd(lambda x: jnp.sin(x) * x @ m.T)(m[0])  # add_any: how forward mode sums tangents
        return a, b, c, d, *e, g, *h, *k, *s, j

    want = [np.asarray(x) for x in jax.jit(f)(m, v, i)]
    got = _eval_eagerly(f, m, v, i)
    for w, g in zip(want, got, strict=True):
        assert w.shape == g.shape and w.dtype == g.dtype
        np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-12)


def test_threefry_lanes_are_jax_random():
    """Keys split and bits drawn over lanes are jax.random's, bit for bit."""
    assert jax.config.jax_threefry_partitionable
    for seed in (0, 1, 12345):
        key = jax.random.PRNGKey(seed)

        def f(k):
            ks = jax.random.split(k, 3)
            return ks, jax.random.bits(ks[1], (2, 2), jnp.uint32), jax.random.normal(ks[2], (3,), jnp.float32)

        for w, g in zip(jax.jit(f)(key), _eval_eagerly(f, key), strict=True):
            np.testing.assert_array_equal(g, np.asarray(w))


def test_an_unknown_primitive_is_named():
    def f(x):
        return jnp.sort(x)

    with pytest.raises(NotImplementedError, match="'sort'"):
        _eval_eagerly(f, np.arange(3.0))


def _toy_step(c, k):
    """A carry of floats, an int counter, a flag and a 2x2 matrix; the key's bits feed it."""
    u = jax.random.uniform(k, (2,), jnp.float32)
    m = c["m"] @ jnp.array([[0.9, 0.1], [-0.1, 0.9]], jnp.float32) + u[:, None] * c["x"]
    return {"x": c["x"] * 0.5 + u[0], "n": c["n"] + jnp.where(c["on"], 1, 0).astype(jnp.int32), "on": m[0, 0] > 0.0, "m": m}


def _toy_batch(batch):
    rng = np.random.default_rng(3)
    carry = {
        "x": jnp.asarray(rng.normal(size=batch), jnp.float32),
        "n": jnp.zeros(batch, jnp.int32),
        "on": jnp.asarray(rng.random(batch) > 0.5),
        "m": jnp.asarray(rng.normal(size=(batch, 2, 2)), jnp.float32),
    }
    keys = jax.vmap(lambda s: jax.random.split(jax.random.PRNGKey(s), 6))(jnp.arange(batch))
    return carry, keys


def _reference(carry, keys):
    return jax.vmap(lambda c, ks: lax.scan(lambda c, k: (_toy_step(c, k), None), c, ks)[0])(carry, keys)


@pytest.mark.parametrize("frames", ["lanes", "pallas"])
def test_horizon_as_lanes_and_as_one_kernel(frames, monkeypatch):
    """The horizon through scan_as_lanes and through pallas_frames (Pallas's interpreter; 11 rollouts in blocks of
    4: the last block padded) equals the reference scan under vmap: floats to rounding, the rest exactly."""
    monkeypatch.setenv("PUSHVS_PALLAS_BLOCK", "4")
    run = scan_as_lanes if frames == "lanes" else kernel_mod.pallas_frames
    carry, keys = _toy_batch(11)
    want = _reference(carry, keys)
    got = jax.jit(jax.vmap(lambda c, ks: run(_toy_step, c, ks)))(carry, keys)
    for name in want:
        a, b = np.asarray(want[name]), np.asarray(got[name])
        assert a.dtype == b.dtype and a.shape == b.shape, name
        np.testing.assert_allclose(b, a, rtol=1e-6, atol=1e-6, err_msg=name)
    # Without a batch, pallas_frames is the reference scan itself.
    one = jax.tree.map(lambda x: x[0], carry)
    np.testing.assert_allclose(
        np.asarray(kernel_mod.pallas_frames(_toy_step, one, keys[0])["m"]), np.asarray(want["m"][0]), rtol=1e-6
    )


def test_pallas_words_only(monkeypatch):
    carry, keys = _toy_batch(2)
    carry = {**carry, "x": carry["x"].astype(jnp.float64)}
    with pytest.raises(NotImplementedError, match="float64"):
        jax.vmap(lambda c, ks: kernel_mod.pallas_frames(lambda c, k: c, c, ks))(carry, keys)


def test_frame_kernel_settings_name_the_conflict():
    base = loop.LoopSettings()
    assert base.frame_kernel == FrameKernel.XLA
    lanes = dataclasses.replace(base, frame_kernel="lanes")
    assert lanes.frame_kernel == FrameKernel.LANES and lanes.vision_kernels == KernelStyle.FUSED  # "auto": the closed forms
    for change, culprit in [
        ({"record_every": 5}, "record_every"),
        ({"smooth": True}, "smooth"),
        ({"backend": "mjx"}, "backend 'mjx'"),
        ({"vision_kernels": "library"}, "library"),
    ]:
        with pytest.raises(ValueError, match=culprit):
            dataclasses.replace(base, frame_kernel="pallas", **change)
    with pytest.raises(ValueError, match="frame_kernel"):
        dataclasses.replace(base, frame_kernel="one-kernel")
    cfg = load_config(overrides=["run.frame_kernel=lanes"])
    assert settings_from_config(cfg, record=False).frame_kernel == FrameKernel.LANES
    assert constant_elements(np.arange(3)).shape == (3,) and len(flat_lanes(unflat_lanes(list(range(6)), [(2, 3)]))) == 6
