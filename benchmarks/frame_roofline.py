"""How much of the device one camera frame of the ideal closed loop uses: its arithmetic and memory traffic per
rollout, the measured time of a frame, and the fractions of the card's peak arithmetic and bandwidth.

    python benchmarks/frame_roofline.py [--config sweeps/million.toml] [--batch 65536] [--horizons 2 12]
        [--set run.vision_kernels=fused] [--peak-flops F --peak-bandwidth B]

1. **Work per rollout and frame.**  The frame (``loop.loop_start``'s ``step``, batched over ``--batch`` rows of
   the config) is counted two ways:
   - from its jaxpr (``count_jaxpr``): arithmetic and transcendental operations per element, a ``dot_general``
     as 2 M N K, a reduction by its input, every ``scan`` body times its length (the plant's sub-steps, the
     homography's Gauss-Newton steps), a ``cond`` by its costlier branch; data movement (reshapes,
     broadcasts, slices, gathers, conversions) counts nothing; primitives it does not know are counted by
     their outputs and named;
   - by XLA, from the compiled program of the first frame less that of the set-up before it
     (``cost_analysis``: "flops", "transcendentals", "bytes accessed").  XLA counts a loop's body once (the
     plant's sub-steps), so its figures are lower bounds; its "bytes accessed" is what its kernels read and
     write, the memory traffic of the program as XLA compiled it.
2. **The traffic a one-kernel frame needs**: the carry (``FrameCarry``) read and written once and the
   frame's key, per rollout; the loop's constants (the parameters, the controller's model, the plant's
   arrays), which a kernel over the whole horizon reads once, are printed beside it.
3. **Time of a frame**: the compiled batched rollout at two horizons (``--horizons``, seconds), the
   difference of the median run times over the difference of their frames (the set-up and the summary
   cancel).
4. **Where the bytes go**: the compiled rollout's frame loop (the while loop of ``n_frames`` trips in its
   optimized HLO), its instructions that compute (fusions, library calls, copies; nested loops times their
   trip counts): how many a frame runs (on a GPU, about one kernel each) and the bytes their results write,
   grouped by the innermost jitted function that the instruction comes from (``op_name``).
5. **Fractions**: achieved operations per second and bytes per second over the card's peak (fp32 without the
   tensor cores, HBM bandwidth: from the data sheets, for the cards in ``PEAKS``, or ``--peak-*``), and the
   frame time that either peak alone would allow, i.e. how far a one-kernel frame could go.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
from collections import defaultdict

import jax
import jax.numpy as jnp
import numpy as np
from pushvs_jax import estimate_homography
from pushvs_jax.loop import batched_rollout, loop_start
from pushvs_jax.study.build import settings_from_config
from pushvs_jax.study.config import load_config
from pushvs_jax.study.sweep import design_batch
from pushvs_jax.tools.bench import timed
from pushvs_jax.vision.kernels import active_kernels, kernel_style

# (fp32 FLOP/s without the tensor cores, memory bandwidth B/s) by a substring of jax's device_kind: the data
# sheets' figures (H100 SXM5 80 GB HBM3; H200 SXM 141 GB HBM3e).
PEAKS = {"H100 80GB HBM3": (67e12, 3.35e12), "H200": (67e12, 4.8e12)}

ARITH = {
    "add", "sub", "mul", "div", "neg", "max", "min", "abs", "sign", "floor", "ceil", "round", "rem", "square",
    "integer_pow", "clamp", "select_n", "eq", "ne", "lt", "le", "gt", "ge", "and", "or", "not", "xor",
    "is_finite", "nextafter", "copysign", "shift_left", "shift_right_logical", "shift_right_arithmetic",
    "add_any", "population_count", "clz", "stop_gradient",
}  # fmt: skip
TRANSCENDENTAL = {
    "exp", "exp2", "log", "log1p", "expm1", "sqrt", "rsqrt", "cbrt", "sin", "cos", "tan", "asin", "acos",
    "atan", "atan2", "sinh", "cosh", "tanh", "asinh", "acosh", "atanh", "logistic", "erf", "erfc", "erf_inv",
    "pow", "lgamma", "digamma",
}  # fmt: skip
REDUCE = {"reduce_sum", "reduce_max", "reduce_min", "reduce_prod", "reduce_and", "reduce_or", "reduce_xor",
          "argmax", "argmin", "cumsum", "cummax", "cummin", "cumprod", "cumlogsumexp", "reduce_precision"}  # fmt: skip
MOVE = {
    "reshape", "broadcast_in_dim", "squeeze", "expand_dims", "transpose", "slice", "dynamic_slice",
    "dynamic_update_slice", "concatenate", "pad", "gather", "scatter", "scatter-add", "scatter_add",
    "convert_element_type", "bitcast_convert_type", "iota", "copy", "copy_p", "rev", "split",
    "random_wrap", "random_unwrap", "random_seed", "optimization_barrier", "sharding_constraint",
}  # fmt: skip


@dataclasses.dataclass
class Count:
    flops: float = 0.0
    transcendentals: float = 0.0
    unknown: dict = dataclasses.field(default_factory=dict)  # primitive name -> elements counted as flops
    while_loops: int = 0  # while loops counted once (their trip count is not known from the jaxpr)

    def add(self, other: Count, times: float = 1.0) -> None:
        self.flops += times * other.flops
        self.transcendentals += times * other.transcendentals
        for k, v in other.unknown.items():
            self.unknown[k] = self.unknown.get(k, 0.0) + times * v
        self.while_loops += other.while_loops


def _size(v) -> float:
    return float(np.prod(getattr(v.aval, "shape", ()), dtype=float))


def _closed(j):
    return j.jaxpr if hasattr(j, "jaxpr") and not hasattr(j, "eqns") else j


def count_jaxpr(jaxpr) -> Count:
    """The operations of ``jaxpr`` (a Jaxpr or ClosedJaxpr), loops unrolled by their lengths (module docstring)."""
    c = Count()
    for eqn in _closed(jaxpr).eqns:
        name = eqn.primitive.name
        params = eqn.params
        out = sum(_size(v) for v in eqn.outvars)
        if name == "scan":
            c.add(count_jaxpr(params["jaxpr"]), params["length"])
        elif name == "while":
            c.add(count_jaxpr(params["body_jaxpr"]))
            c.add(count_jaxpr(params["cond_jaxpr"]))
            c.while_loops += 1
        elif name == "cond":
            branches = [count_jaxpr(b) for b in params["branches"]]
            c.add(max(branches, key=lambda b: b.flops + b.transcendentals))
        elif any(k in params for k in ("jaxpr", "call_jaxpr", "fun_jaxpr")):  # jit, custom_jvp / vjp, remat ...
            c.add(count_jaxpr(next(params[k] for k in ("jaxpr", "call_jaxpr", "fun_jaxpr") if k in params)))
        elif name == "dot_general":
            (lhs_contract, _), _ = params["dimension_numbers"]
            k = np.prod([eqn.invars[0].aval.shape[d] for d in lhs_contract], dtype=float)
            c.flops += 2.0 * out * k
        elif name in REDUCE:
            c.flops += sum(_size(v) for v in eqn.invars)
        elif name in ARITH:
            c.flops += out
        elif name in TRANSCENDENTAL:
            c.transcendentals += out
        elif name in MOVE:
            pass
        else:
            c.unknown[name] = c.unknown.get(name, 0.0) + out
            c.flops += out
    return c


_DTYPE_BYTES = {"pred": 1, "s8": 1, "u8": 1, "s16": 2, "u16": 2, "f16": 2, "bf16": 2, "s32": 4, "u32": 4, "f32": 4,
                "s64": 8, "u64": 8, "f64": 8, "c64": 8, "c128": 16}  # fmt: skip
_NO_WORK = {"parameter", "get-tuple-element", "tuple", "constant", "bitcast", "after-all", "partition-id", "replica-id"}


def _shape_bytes(shape: str) -> int:
    return sum(
        _DTYPE_BYTES.get(t, 4) * int(np.prod([int(d) for d in dims.split(",") if d], dtype=np.int64))
        for t, dims in re.findall(r"\b([a-z]+\d*)\[([\d,]*)\]", shape)
    )


def _instructions(text: str) -> tuple[dict[str, list[str]], str]:
    """The optimized HLO's computations: {name: instruction lines}, and the entry's name."""
    comps: dict[str, list[str]] = {}
    entry, cur = "", None
    for line in text.splitlines():
        m = re.match(r"^(ENTRY )?(%[\w.\-]+) .*\{$", line)
        if m:
            cur = m.group(2)
            comps[cur] = []
            entry = cur if m.group(1) else entry
        elif line.startswith("}"):
            cur = None
        elif cur is not None and " = " in line:
            comps[cur].append(line)
    return comps, entry


def _closing(text: str) -> int:
    """The index of the parenthesis that closes ``text``'s first one."""
    depth = 0
    for i, ch in enumerate(text):
        depth += {"(": 1, ")": -1}.get(ch, 0)
        if depth == 0:
            return i
    return len(text) - 1


def _split(line: str) -> tuple[str, str, str]:
    """(shape, opcode, the rest) of an HLO instruction line."""
    rhs = line.split(" = ", 1)[1]
    if rhs.startswith("("):
        end = _closing(rhs) + 1
        shape, rest = rhs[:end], rhs[end:].lstrip()
    else:
        shape, _, rest = rhs.partition(" ")
    opcode = rest.split("(", 1)[0]
    return shape, opcode, rest


def _origin(rest: str) -> str:
    m = re.search(r'op_name="([^"]*)"', rest)
    if not m:
        return "(no op_name)"
    names = [n for n in re.findall(r"jit\((\w+)\)", m.group(1)) if n not in ("rollout", "main")]
    return names[-1] if names else m.group(1).rsplit("/", 1)[-1]


def hlo_frame_profile(text: str, n_frames: int) -> tuple[float, float, dict[str, list[float]]]:
    """(instructions a frame runs, bytes their results write per frame, {origin: [bytes, instructions]}) of the
    while loop of ``n_frames`` trips in the entry of the optimized HLO ``text`` (module docstring, item 4)."""
    comps, entry = _instructions(text)
    body = None
    for line in comps.get(entry, []):
        _, opcode, rest = _split(line)
        trips = re.search(r'"known_trip_count":\{"n":"(\d+)"', rest)
        if opcode == "while" and trips and int(trips.group(1)) == n_frames:
            body = re.search(r"body=(%[\w.\-]+)", rest).group(1)
    if body is None:
        raise RuntimeError(f"no while loop of {n_frames} trips in the entry of the compiled rollout")
    groups: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0])
    total = [0.0, 0.0]

    def walk(comp: str, times: float) -> None:
        for line in comps[comp]:
            shape, opcode, rest = _split(line)
            if opcode == "while":
                trips = re.search(r'"known_trip_count":\{"n":"(\d+)"', rest)
                walk(re.search(r"body=(%[\w.\-]+)", rest).group(1), times * (int(trips.group(1)) if trips else 1))
                continue
            if opcode in _NO_WORK:
                continue
            b = _shape_bytes(shape) * times
            g = groups[_origin(rest)]
            g[0] += b
            g[1] += times
            total[0] += b
            total[1] += times

    walk(body, 1.0)
    return total[1], total[0], dict(groups)


def _bytes(tree) -> int:
    return sum(int(np.prod(x.shape)) * np.dtype(x.dtype).itemsize for x in jax.tree.leaves(tree))


def _xla_cost(fn, p) -> dict:
    cost = jax.jit(fn).lower(p).compile().cost_analysis()
    cost = cost[0] if isinstance(cost, list | tuple) else cost
    return {k: float(cost.get(k, 0.0)) for k in ("flops", "transcendentals", "bytes accessed")}


def start_and_frame(settings):
    """(start, frame): functions of one rollout's parameters, as ``loop_start`` traces them in the kernel style of
    ``settings``: the carry after the rollout's start, and the carry after its first frame (the two counted apart
    give a frame's work)."""

    def start(p1):
        with kernel_style(settings.vision_kernels):
            return loop_start(p1, settings).carry

    def frame(p1):
        with kernel_style(settings.vision_kernels):
            s = loop_start(p1, settings)
            return s.step(s.carry, s.keys[0])[0]

    return start, frame


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default="sweeps/million.toml")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--batch", type=int, default=65536)
    ap.add_argument("--horizons", type=float, nargs=2, default=(2.0, 12.0), metavar=("SHORT_S", "LONG_S"))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--top", type=int, default=12, help="origins of the frame's bytes printed")
    ap.add_argument("--peak-flops", type=float, default=None, help="the device's peak fp32 operations per second")
    ap.add_argument("--peak-bandwidth", type=float, default=None, help="the device's peak memory bandwidth, B/s")
    args = ap.parse_args()

    cfg = load_config(args.config, args.set)
    p = jax.device_put(design_batch(cfg, args.batch))
    settings = settings_from_config(cfg, record=False)
    dev = jax.devices()[0]
    print(f"device: {dev.device_kind} ({dev.platform}); jax {jax.__version__}; config {args.config} {' '.join(args.set)}")
    with kernel_style(settings.vision_kernels):
        style = active_kernels()
    print(f"batch {args.batch}, {settings.substeps} plant steps per frame, vision kernels {style!r}")

    setup, frame = start_and_frame(settings)

    def constants(p1):
        with kernel_style(settings.vision_kernels):
            s = loop_start(p1, settings)
            return s.model, [x for x in jax.tree.leaves(s.plant) if isinstance(x, jax.Array)]

    B = args.batch
    whole = count_jaxpr(jax.make_jaxpr(jax.vmap(frame))(p))
    start = count_jaxpr(jax.make_jaxpr(jax.vmap(setup))(p))
    ops = (whole.flops - start.flops) / B
    trans = (whole.transcendentals - start.transcendentals) / B
    carry_b = _bytes(jax.eval_shape(jax.vmap(setup), p)) / B
    const_shapes = jax.eval_shape(jax.vmap(constants), p)  # (the model, the plant's arrays), traced once
    const_b = (_bytes(const_shapes) + _bytes(p)) / B
    one_kernel_b = 2 * carry_b + 8  # the carry in and out, the frame's key
    xf, xs = _xla_cost(jax.vmap(frame), p), _xla_cost(jax.vmap(setup), p)
    xla = {k: (xf[k] - xs[k]) / B for k in xf}
    unknown = {k: v / B for k, v in whole.unknown.items() if v}
    print("\nper rollout and frame:")
    print(f"  jaxpr count: {ops:,.0f} arithmetic + {trans:,.0f} transcendental operations"
          f"{f' (not known, counted by outputs: {unknown})' if unknown else ''}"
          f"{f'; {whole.while_loops} while loop(s) counted once' if whole.while_loops else ''}")  # fmt: skip
    print(f"  XLA's count (a loop's body once): {xla['flops']:,.0f} flops, {xla['transcendentals']:,.0f} "
          f"transcendentals, {xla['bytes accessed']:,.0f} bytes accessed")  # fmt: skip
    print(f"  the carry: {carry_b:,.0f} bytes; a one-kernel frame moves {one_kernel_b:,.0f} bytes (carry in and out, key);"
          f" the loop's constants: {const_b:,.0f} bytes")  # fmt: skip
    n_features = const_shapes[0].target_px.shape[-2]
    with kernel_style(settings.vision_kernels):
        pts = jnp.zeros((n_features, 2), settings.float_dtype)
        hom = {r: count_jaxpr(jax.make_jaxpr(lambda a, b, r=r: estimate_homography(a, b, refine=r))(pts, pts)) for r in (0, 2)}
    h2, h0 = (hom[r].flops + hom[r].transcendentals for r in (2, 0))
    print(f"  of which estimate_homography ({n_features} points, its default 2 Gauss-Newton steps): {h2:,.0f} operations, "
          f"{h0:,.0f} without the steps")  # fmt: skip

    times, texts = {}, {}
    for h in args.horizons:
        s_h = dataclasses.replace(settings, n_frames=round(h * settings.n_frames / cfg.run.horizon_s))
        compiled = batched_rollout(s_h).lower(p).compile()
        texts[s_h.n_frames] = compiled.as_text()
        times[s_h.n_frames], _ = timed(lambda compiled=compiled: compiled(p).summary, repeats=args.repeats)
        print(f"  horizon {h:g} s ({s_h.n_frames} frames): median run {times[s_h.n_frames]:.4f} s of {args.repeats}")
    (n1, t1), (n2, t2) = sorted(times.items())
    kernels, written, groups = hlo_frame_profile(texts[n1], n1)
    print(f"\nthe compiled frame: {kernels:,.0f} computing instructions (nested loops by their trips), "
          f"their results {written / B:,.0f} bytes per rollout; by origin (bytes written per rollout, instructions):")  # fmt: skip
    for name, (b, k) in sorted(groups.items(), key=lambda kv: -kv[1][0])[: args.top]:
        print(f"  {name:40s} {b / B:10,.0f} B {b / written:6.1%} {k:8,.0f}")
    t_frame = (t2 - t1) / (n2 - n1)
    steps = B * settings.substeps / t_frame
    print(f"\none frame at batch {B}: {t_frame * 1e3:.3f} ms ({t_frame / B * 1e9:.2f} ns per rollout): "
          f"{B / t_frame:.3g} control steps/s (rollout-frames, as `pushvs bench` counts them), {steps:.3g} plant steps/s")  # fmt: skip
    achieved_ops = (ops + trans) * B / t_frame
    achieved_bw = xla["bytes accessed"] * B / t_frame
    print(f"achieved: {achieved_ops / 1e12:.3f} T operations/s (jaxpr count); {achieved_bw / 1e9:.1f} GB/s (XLA's bytes)")
    peak = next((v for k, v in PEAKS.items() if k in dev.device_kind), (None, None))
    pf = args.peak_flops or peak[0]
    pb = args.peak_bandwidth or peak[1]
    if pf and pb:
        t_ops = (ops + trans) * B / pf
        t_mem = one_kernel_b * B / pb
        print(f"of the card's peak ({pf / 1e12:.0f} TFLOP/s fp32, {pb / 1e12:.2f} TB/s): arithmetic {achieved_ops / pf:.2%}, "
              f"bandwidth {achieved_bw / pb:.2%}")  # fmt: skip
        print(f"a frame at the arithmetic peak: {t_ops * 1e6:.1f} us; a one-kernel frame at the bandwidth peak: "
              f"{t_mem * 1e6:.1f} us; measured {t_frame * 1e6:.1f} us ({t_frame / max(t_ops, t_mem):.0f}x the larger bound; "
              f"{B / max(t_ops, t_mem):.3g} control steps/s at that bound)")  # fmt: skip
    else:
        print("no peak figures for this device (--peak-flops, --peak-bandwidth): fractions not computed")


if __name__ == "__main__":
    main()
