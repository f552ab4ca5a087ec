"""``pushvs bench``: throughput of the closed loop, the physics floor and MuJoCo's C engine.

What is measured, for each batch size B (all in one process, on the default
JAX device):

* ``ideal`` / ``mjx``: the closed loop (camera, vision, control, plant) of
  ``loop.batched_rollout`` in summary mode (no trajectories), B rollouts of
  the paper's three pushes (cycled, each with its own noise key).  Compile
  time (``lower().compile()``) is kept apart; one warm-up call is excluded;
  the run time is the median of ``repeats`` calls.  Rates: rollouts/s,
  control steps/s (camera frames) and, for MJX, physics steps/s.
* ``floor``: the same MJX scene and solver settings, stepped by
  ``mjx_plant.step`` (the plant's own step: servo targets, floor friction,
  contact checks) under fixed robot commands, with no camera, vision or
  control: the cost the closed loop cannot go below.
* ``c_engine``: MuJoCo's C engine on the same MJCF scene through
  ``mujoco.rollout`` with every CPU thread, open-loop constant motor targets
  (the robots drive straight), the same time step, solver, iterations and
  cone.  The floor's Coulomb friction, which the MJX plant applies as an
  external force computed each step, is left out (``mujoco.rollout`` takes
  open-loop inputs only); it is a handful of flops next to collision and the
  constraint solver.  ``c_engine_accuracy`` reports how far these settings'
  box trajectory ends from a converged solve (100 iterations, tolerance
  1e-12) of the same rollout.
* ``peak_bytes_per_rollout``: the device's peak memory (GPU only; JAX's CPU
  client reports none) over the batch; a high-water mark of the process, so
  reported only for a batch at least as large as every earlier one.
* ``program_bytes_per_rollout``: XLA's accounting of the compiled program's
  memory (arguments, outputs, temporaries) over the batch, on any backend.

Horizon scaling: with ``horizons``, the closed loop is timed at each horizon
for the first batch size.  The results are printed as a table and written as
JSON (``--out``): the path is checked for writability before any measurement,
and the file is rewritten atomically after each measurement (``"complete":
false`` until the last), so what was measured survives a later failure.
"""

from __future__ import annotations

import copy
import logging
import math
import os
import statistics
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..loop import batched_rollout
from ..study.build import params_from_config, settings_from_config
from ..study.config import ConfigError, apply_overrides
from ..study.io import peak_device_bytes, program_memory, versions, write_json_atomic

_log = logging.getLogger(__name__)

# MuJoCo and the MJX plant are imported inside the functions that need them: loading MJX costs about
# half a second, which ``pushvs --help`` and ``pushvs bench --backend ideal`` need not pay.

__all__ = [
    "PROCESS_PEAK",
    "PeakMemory",
    "bench_c_engine",
    "bench_floor",
    "bench_loop",
    "format_table",
    "loop_params",
    "run_bench",
    "timed",
    "write",
]


def rates(batch: int, horizon_s: float, compile_s: float, run_s: float, frames: int, n_phys: int) -> dict:
    """The throughput columns every row of the table shares (per second of run time)."""
    return {
        "batch": batch,
        "horizon_s": horizon_s,
        "compile_s": compile_s,
        "run_s": run_s,
        "rollouts_per_s": batch / run_s,
        "control_steps_per_s": batch * frames / run_s,
        "physics_steps_per_s": batch * frames * n_phys / run_s,
    }


def timed(fn, *args, repeats: int):
    """The median wall time of ``fn(*args)`` over ``repeats`` calls, after one excluded warm-up call.

    Args:
        fn: the function (typically compiled); its output is waited for (``jax.block_until_ready``).
        *args: its arguments.
        repeats: timed calls.

    Returns:
        (median seconds, the last call's output).
    """
    out = fn(*args)  # warm-up (excluded)
    jax.block_until_ready(out)
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn(*args)
        jax.block_until_ready(out)
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out


def _program_bytes_per_rollout(compiled, batch: int) -> float | None:
    """The compiled program's device memory (arguments, outputs, temporaries) over the batch; None if unknown."""
    m = program_memory(compiled)
    return None if m is None else m.total / batch


@dataclass
class PeakMemory:
    """The largest batch measured so far against the device's peak memory (a high-water mark of the process).

    The device reports only its peak since the process started, so a batch's peak is known only when no
    earlier batch was larger.
    """

    largest_batch: int = 0

    def per_rollout(self, batch: int) -> float | None:
        """The device's peak memory over this batch, or None when an earlier, larger batch set the high-water mark."""
        if batch < self.largest_batch:
            return None
        self.largest_batch = batch
        b = peak_device_bytes(jax.devices()[:1])
        return None if b <= 0 else b / batch


# One per process, like the device's high-water mark it reads.
PROCESS_PEAK = PeakMemory()


def loop_params(cfg, batch: int):
    """RolloutParams of ``batch`` rollouts: the config's cases cycled, each with its own noise key."""
    base = params_from_config(cfg)
    idx = np.arange(batch) % len(cfg.cases)
    p = jax.tree.map(lambda x: x[idx], base)
    key0 = jax.random.PRNGKey(cfg.run.seed)
    return p._replace(key=jax.vmap(lambda r: jax.random.fold_in(key0, r))(jnp.arange(batch, dtype=jnp.uint32)))


def bench_loop(cfg, backend: str, batch: int, horizon_s: float, repeats: int, peak: PeakMemory = PROCESS_PEAK) -> dict:
    """The closed loop of ``backend`` at one batch size and horizon."""
    c = apply_overrides(cfg, [f"run.backend={backend}", f"run.horizon_s={horizon_s}"], validate=False)
    settings = settings_from_config(c, record=False)
    p = loop_params(c, batch)
    t0 = time.perf_counter()
    compiled = batched_rollout(settings).lower(p).compile()
    compile_s = time.perf_counter() - t0
    run_s, (summary, _, _) = timed(lambda q: compiled(q), p, repeats=repeats)
    n_phys = settings.substeps
    if backend == "mjx":
        from ..sim import mjx_adapter

        n_phys = mjx_adapter.n_physics_steps(settings.camera_dt)
    frames = settings.n_frames
    return {
        "kind": backend,
        **rates(batch, horizon_s, compile_s, run_s, frames, n_phys),
        "converged": float(np.mean(np.asarray(summary.converged))),
        "peak_bytes_per_rollout": peak.per_rollout(batch),
        "program_bytes_per_rollout": _program_bytes_per_rollout(compiled, batch),
    }


def bench_floor(cfg, batch: int, horizon_s: float, repeats: int, peak: PeakMemory = PROCESS_PEAK) -> dict:
    """The MJX scene under fixed commands: the plant's step with no camera, vision or control."""
    from ..sim import mjx_adapter
    from ..sim import mjx_plant as M

    mj = mjx_adapter.base_mj_model()
    model = M.put_model(mj)
    camera_dt = 1.0 / cfg.run.camera_hz
    n_phys = mjx_adapter.n_physics_steps(camera_dt)
    frames = round(horizon_s * cfg.run.camera_hz)
    o = cfg.object
    mb, ax = M.randomize(
        model,
        jnp.full(batch, o.mu_f),
        jnp.full(batch, o.mu_c),
        jnp.asarray(o.size),
        jnp.full(batch, o.mass),
        jnp.full(batch, cfg.robots.mjx_max_speed),
        jnp.full(batch, cfg.robots.max_turn_rate),
    )
    r = jnp.array([[-0.25, -0.4], [0.25, -0.4]], model.geom_size.dtype)
    starts = jnp.asarray([[c.start[0], c.start[1], math.radians(c.start[2])] for c in cfg.cases], model.geom_size.dtype)
    starts = starts[jnp.arange(batch) % len(cfg.cases)]
    init = jax.jit(jax.vmap(lambda m, s: M.init_state(m, s, 0.0, r, cfg.robots.radius, jnp.asarray(o.size)), in_axes=(ax, 0)))
    speed = jnp.full(2, 0.2, model.geom_size.dtype)
    turn = jnp.zeros(2, model.geom_size.dtype)

    def roll(m, d):
        def frame(d, _):
            d, info = M.step(m, d, speed, turn, n_phys, max_accel=mjx_adapter.MAX_ACCEL)
            ci = M.contact_info(m, d, 0.0)
            return d, (info.finite, ci.box_forward)

        d, out = jax.lax.scan(frame, d, None, length=frames)
        return M.object_pose(d), out

    fn = jax.vmap(roll, in_axes=(ax, 0))
    d0 = init(mb, starts)
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(mb, d0).compile()
    compile_s = time.perf_counter() - t0
    run_s, _ = timed(lambda m, d: compiled(m, d), mb, d0, repeats=repeats)
    return {
        "kind": "floor",
        **rates(batch, horizon_s, compile_s, run_s, frames, n_phys),
        "peak_bytes_per_rollout": peak.per_rollout(batch),
        "program_bytes_per_rollout": _program_bytes_per_rollout(compiled, batch),
    }


def _c_initial(mj, cfg, batch):
    import mujoco

    from ..sim import mjx_plant as M

    model = M.put_model(mj)
    r = jnp.array([[-0.25, -0.4], [0.25, -0.4]], model.geom_size.dtype)
    d = mujoco.MjData(mj)
    size = mujoco.mj_stateSize(mj, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    states = np.zeros((batch, size))
    for i in range(batch):
        c = cfg.cases[i % len(cfg.cases)]
        q = M.initial_qpos(
            model,
            jnp.asarray([c.start[0], c.start[1], math.radians(c.start[2])]),
            0.0,
            r,
            cfg.robots.radius,
            jnp.asarray(cfg.object.size),
        )
        mujoco.mj_resetData(mj, d)
        d.qpos[:] = np.asarray(q)
        mujoco.mj_forward(mj, d)
        mujoco.mj_getState(mj, d, states[i], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    return states


def _c_controls(mj, cfg, batch, nstep):
    from ..sim import mjx_plant as M

    ctrl = np.zeros((batch, nstep, mj.nu))
    for i in range(batch):
        th = math.radians(cfg.cases[i % len(cfg.cases)].start[2])
        for a in M.LAYOUT.robot_act:
            ctrl[i, :, a] = -0.2 * math.sin(th)
            ctrl[i, :, a + 1] = 0.2 * math.cos(th)
    return ctrl


def bench_c_engine(cfg, batch: int, horizon_s: float, repeats: int, threads: int | None = None) -> dict:
    """MuJoCo's C engine on the same scene, ``mujoco.rollout`` over every CPU thread."""
    import mujoco
    from mujoco import rollout

    from ..sim import mjx_adapter
    from ..sim import mjx_plant as M

    mj = mjx_adapter.base_mj_model()
    nstep = round(horizon_s / mj.opt.timestep)
    threads = threads or os.cpu_count() or 1
    state0 = _c_initial(mj, cfg, batch)
    ctrl = _c_controls(mj, cfg, batch, nstep)
    datas = [mujoco.MjData(mj) for _ in range(threads)]
    with rollout.Rollout(nthread=threads) as r:
        r.rollout(mj, datas, state0, ctrl, nstep=nstep)  # warm-up
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            _state, _ = r.rollout(mj, datas, state0, ctrl, nstep=nstep)
            ts.append(time.perf_counter() - t0)
    run_s = statistics.median(ts)
    # Accuracy of these settings against a converged solve of the same rollouts (a few of them).
    k = min(batch, 8)
    ref = copy.copy(mj)
    ref.opt.iterations, ref.opt.ls_iterations, ref.opt.tolerance, ref.opt.ls_tolerance = 100, 50, 1e-12, 1e-12
    with rollout.Rollout(nthread=min(threads, k)) as r:
        s_fast, _ = r.rollout(mj, datas[: min(threads, k)], state0[:k], ctrl[:k], nstep=nstep)
        s_ref, _ = r.rollout(ref, [mujoco.MjData(ref) for _ in range(min(threads, k))], state0[:k], ctrl[:k], nstep=nstep)
    # state layout (FULLPHYSICS): time, then qpos, qvel, ...
    q0 = 1 + M.LAYOUT.box_qpos
    box_xy_fast = s_fast[:, -1, q0 : q0 + 2]
    box_xy_ref = s_ref[:, -1, q0 : q0 + 2]
    err = float(np.max(np.linalg.norm(box_xy_fast - box_xy_ref, axis=-1)))
    travel = float(np.max(np.linalg.norm(s_ref[:, -1, q0 : q0 + 2] - state0[:k, q0 : q0 + 2], axis=-1)))
    return {
        "kind": "c_engine",
        "batch": batch,
        "horizon_s": horizon_s,
        "compile_s": 0.0,
        "run_s": run_s,
        "rollouts_per_s": batch / run_s,
        "control_steps_per_s": None,
        "physics_steps_per_s": batch * nstep / run_s,
        "threads": threads,
        "c_engine_accuracy_m": err,
        "c_engine_travel_m": travel,
        "peak_bytes_per_rollout": None,
    }


def run_bench(
    cfg,
    backends=("ideal", "mjx"),
    sizes=(1024,),
    horizon_s: float = 10.0,
    repeats: int = 3,
    horizons=(),
    c_engine: bool = True,
    floor: bool | None = None,
    horizon_batch: int | None = None,
    c_engine_batch: int | None = None,
    log=_log.info,
    peak: PeakMemory = PROCESS_PEAK,
    out=None,
) -> dict:
    """All the measurements; returns {"rows": [...], "device": ..., "versions": ...}.

    floor: measure the MJX floor at every size and (with c_engine) the C engine once, at ``c_engine_batch``
    rollouts (default: the first size; its rate is flat in the batch once every thread is busy);
    None: when "mjx" is in backends.  horizons: also time the closed loop at these horizons, at
    ``horizon_batch`` rollouts (default: the first size).  peak: the record of the largest batch measured
    against the device's peak memory (the process's by default, as the device's counter is).  out: a JSON
    path, checked for writability before any measurement (``check_out``) and rewritten atomically
    (``study.io.write_json_atomic``) after each measurement with ``"complete": false`` until the last, so
    what was measured survives a later part's failure.  log: the progress lines (default: this module's logger
    at INFO, which ``pushvs -q`` silences); each measured row also goes to the logger at DEBUG."""
    if out is not None:
        check_out(out)
    rows: list[dict] = []
    floor = ("mjx" in backends) if floor is None else floor

    def add(row: dict) -> None:
        _log.debug("bench: measured %s", row)
        rows.append(row)
        if out is not None:
            write(_result(cfg, rows, complete=False), out)

    for b in sizes:
        for kind in backends:
            log(f"bench: {kind} closed loop, batch {b}, horizon {horizon_s:g} s")
            add(bench_loop(cfg, kind, b, horizon_s, repeats, peak))
        if floor:
            log(f"bench: floor, batch {b}")
            add(bench_floor(cfg, b, horizon_s, repeats, peak))
    if floor and c_engine:
        cb = c_engine_batch or sizes[0]
        log(f"bench: C engine, batch {cb}")
        add(bench_c_engine(cfg, cb, horizon_s, repeats))
    hb = horizon_batch or sizes[0]
    for h in horizons:
        for kind in backends:
            log(f"bench: {kind} closed loop, batch {hb}, horizon {h:g} s")
            r = bench_loop(cfg, kind, hb, h, repeats, peak)
            r["series"] = "horizon"
            add(r)
    result = _result(cfg, rows, complete=True)
    if out is not None:
        write(result, out)
    return result


def check_out(path) -> None:
    """Raise ConfigError (``--out``) unless a file can be written at ``path`` (before any measurement)."""
    p = Path(path)
    if p.is_dir():
        raise ConfigError("--out", str(p), "is a directory; expected a JSON file path")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise ConfigError("--out", str(p), f"its directory {parent} does not exist")
    try:
        with tempfile.NamedTemporaryFile(dir=parent, prefix=f".{p.name}.", suffix=".check"):
            pass
    except OSError as e:
        raise ConfigError("--out", str(p), f"not writable ({e.strerror or e}): choose another --out") from None


def _result(cfg, rows: list[dict], *, complete: bool) -> dict:
    dev = jax.devices()[0]
    try:
        limit = int((dev.memory_stats() or {}).get("bytes_limit", 0)) or None
    except Exception:  # pragma: no cover - backend without memory stats
        limit = None
    return {
        "rows": rows,
        "device": {
            "platform": dev.platform,
            "kind": dev.device_kind,
            "count": len(jax.devices()),
            "cpu_threads": os.cpu_count(),
            "bytes_limit": limit,
        },
        "versions": versions(),
        "date": time.strftime("%Y-%m-%d"),
        "dtype": cfg.run.dtype,
        "complete": complete,
    }


def _g(v, nd=3):
    if v is None:
        return "-"
    if isinstance(v, float):
        if v >= 1e5:
            return f"{v:.3g}"
        return f"{v:.{nd}g}"
    return str(v)


def format_table(result: dict) -> str:
    cols = [
        "kind",
        "batch",
        "horizon_s",
        "compile_s",
        "run_s",
        "rollouts_per_s",
        "control_steps_per_s",
        "physics_steps_per_s",
        "peak_bytes_per_rollout",
        "program_bytes_per_rollout",
    ]
    lines = [
        f"device: {result['device']['kind']} ({result['device']['platform']}, {result['device']['count']} device(s), "
        f"{result['device']['cpu_threads']} CPU threads); {result['versions']}; {result['date']}",
        "| " + " | ".join(cols) + " |",
        "|" + "---|" * len(cols),
    ]
    for r in result["rows"]:
        lines.append("| " + " | ".join(_g(r.get(c)) for c in cols) + " |")
    limit = result["device"].get("bytes_limit")
    for kind in ("ideal", "mjx", "floor"):
        big = [
            r for r in result["rows"] if r["kind"] == kind and r.get("peak_bytes_per_rollout") and r.get("series") != "horizon"
        ]
        if limit and big:
            r = max(big, key=lambda r: r["batch"])
            lines.append(
                f"{kind}: peak {r['peak_bytes_per_rollout'] / 1024:.1f} KiB per rollout at batch {r['batch']} "
                f"(horizon {r['horizon_s']:g} s): about {int(limit / r['peak_bytes_per_rollout']):,} rollouts "
                f"fit the device's {limit / 2**30:.1f} GiB in one call"
            )
    for r in result["rows"]:
        if r["kind"] == "c_engine":
            lines.append(
                f"C engine (batch {r['batch']}, {r['threads']} threads): box end point {r['c_engine_accuracy_m']:.2e} m "
                f"from a converged solve (travel {r['c_engine_travel_m']:.2f} m)"
            )
    by = {(r["kind"], r["batch"]): r for r in result["rows"] if r.get("series") != "horizon"}
    c_rows = [r for r in result["rows"] if r["kind"] == "c_engine"]
    for (kind, b), r in by.items():
        if kind == "mjx" and ("floor", b) in by:
            lines.append(f"batch {b}: closed loop / floor time = {r['run_s'] / by[('floor', b)]['run_s']:.2f}")
        if kind in ("mjx", "floor") and c_rows and r.get("physics_steps_per_s"):
            c = c_rows[0]
            lines.append(
                f"batch {b}: {'MJX closed loop' if kind == 'mjx' else 'MJX floor'} / C engine "
                f"({c['threads']} threads) physics steps/s = {r['physics_steps_per_s'] / c['physics_steps_per_s']:.2f}"
            )
    for kind in ("ideal", "mjx"):
        series = [r for r in result["rows"] if r["kind"] == kind and r.get("series") == "horizon"]
        if not series:
            continue
        hb = series[0]["batch"]  # the horizon series' batch; a main row at that batch is one more point
        pts = sorted({r["horizon_s"]: r["run_s"] for r in result["rows"] if r["kind"] == kind and r["batch"] == hb}.items())
        if len(pts) >= 2:
            (h0, t0), (h1, t1) = pts[0], pts[-1]
            slope = (t1 - t0) / (h1 - h0)
            lines.append(
                f"{kind}, batch {hb}: run time = {t0 - slope * h0:.3g} s + {slope:.3g} s per simulated second "
                f"(fit through horizons {h0:g} and {h1:g} s)"
            )
    return "\n".join(lines)


def write(result: dict, path) -> None:
    """The result of :func:`run_bench` as indented JSON at ``path`` (atomically)."""
    write_json_atomic(Path(path), result)
