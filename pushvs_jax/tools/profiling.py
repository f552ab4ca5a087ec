"""Where the closed loop's time goes: a device trace, the vision stages, tiny linear algebra.

``pushvs bench --profile DIR`` runs these next to the throughput table:

* ``trace_kernels``: one call of a compiled function under ``jax.profiler``;
  the device's kernels (or, on a CPU, XLA's thunks) summed by name, largest
  first, with the launch count.  The trace (Perfetto JSON) and the compiled
  HLO text (to map a fusion's name back to the source lines in its metadata)
  are written to DIR.
* ``stage_rates``: the camera, the camera plus ``estimate_homography``, and
  the camera plus the whole vision front-end (``observe``), each as its own
  vmapped scan over the same frames: rollout-frames per second of each.  The
  differences are each stage's cost; the closed loop's per-frame cost (from
  the horizon series of ``pushvs bench``) less the vision's is the control
  law and the plant.
* ``linalg_rates``: batched problems per second of the small decompositions
  a frame could use (``eigh`` 9x9 and 3x3, ``solve`` 8x8, ``inv`` 3x3) and of
  an unrolled Cholesky solve of 8x8 written in elementwise operations.
"""

from __future__ import annotations

import collections
import glob
import gzip
import json
import logging
import os
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..loop import batched_rollout
from ..sim.camera import add_pixel_noise, project
from ..sim.scene import object_features_world, robot_markers_world
from ..study.build import settings_from_config
from ..study.config import apply_overrides
from ..study.io import write_json_atomic
from ..vision import RectifierMode, estimate_homography, initial_rectifier_state, normalise_points, normaliser, observe
from ..vision._linalg import cholesky_solve
from .bench import loop_params, timed

__all__ = ["format_profile", "linalg_rates", "profile", "stage_rates", "trace_kernels"]

_log = logging.getLogger(__name__)


def _median_time(fn, *args, repeats=3):
    return timed(fn, *args, repeats=repeats)[0]


def _device_events(trace):
    """The X events of the device's streams (GPU), or else of XLA's CPU worker threads."""
    ev = trace["traceEvents"] if isinstance(trace, dict) else trace
    pnames, tnames = {}, {}
    for e in ev:
        if e.get("ph") == "M" and e.get("name") == "process_name":
            pnames[e["pid"]] = e["args"]["name"]
        if e.get("ph") == "M" and e.get("name") == "thread_name":
            tnames[(e["pid"], e.get("tid"))] = e["args"]["name"]
    dev = {pid for pid, n in pnames.items() if "/device:" in n and "CPU" not in n.upper()}
    if dev:
        return [e for e in ev if e.get("ph") == "X" and e.get("pid") in dev], "device"
    xla = {k for k, n in tnames.items() if n.startswith("tf_XLA")}
    return [e for e in ev if e.get("ph") == "X" and (e.get("pid"), e.get("tid")) in xla], "cpu threads"


def trace_kernels(fn, args, logdir, top=25):
    """Trace one (warm) call of fn(*args); the device time summed per kernel name, largest first."""
    jax.block_until_ready(fn(*args))
    os.makedirs(logdir, exist_ok=True)
    with jax.profiler.trace(logdir, create_perfetto_trace=True):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        wall = time.perf_counter() - t0
    paths = sorted(glob.glob(os.path.join(logdir, "**", "*perfetto_trace.json.gz"), recursive=True), key=os.path.getmtime)
    if not paths:
        return {"wall_s": wall, "kernels": [], "source": None, "trace": None}
    with gzip.open(paths[-1], "rt") as f:
        events, source = _device_events(json.load(f))
    tot = collections.defaultdict(float)
    cnt = collections.Counter()
    for e in events:
        tot[e["name"]] += float(e.get("dur", 0.0))
        cnt[e["name"]] += 1
    busy = sum(tot.values())
    rows = [
        {"name": n, "total_us": t, "count": cnt[n], "share": t / busy if busy else 0.0}
        for n, t in sorted(tot.items(), key=lambda kv: -kv[1])[:top]
    ]
    return {"wall_s": wall, "busy_us": busy, "launches": sum(cnt.values()), "kernels": rows, "source": source, "trace": paths[-1]}


def stage_rates(cfg, batch: int, frames: int, repeats: int = 3) -> list[dict]:
    """Rollout-frames per second of the camera, camera + homography, camera + vision front-end."""
    settings = settings_from_config(cfg, record=False)
    dt_ = jnp.float32 if settings.dtype == "float32" else jnp.float64
    p0 = loop_params(cfg, batch)
    p0 = jax.tree.map(lambda x: jnp.asarray(x, dt_) if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating) else x, p0)
    mode = RectifierMode(settings.mode)

    def make(stage):
        def one(p):
            def see(pose, key):
                px, _ = project(
                    p.camera, object_features_world(pose, p.box, settings.feature_kind, settings.feature_count, settings.polygon)
                )
                return add_pixel_noise(key, px, p.noise_px)

            target_px = see(jnp.zeros(3, dt_), p.key)
            nrm = normaliser(target_px)
            tq = normalise_points(nrm, target_px)

            def frame(c, i):
                rect, acc = c
                s = 1.0 - i.astype(dt_) / frames
                pose = p.start * s
                key = jax.random.fold_in(p.key, i)
                px = see(pose, key)
                robots = jnp.stack([pose, pose])
                rear, front = robot_markers_world(robots, settings.marker_height, settings.marker_spacing)
                mpx, _ = project(p.camera, jnp.concatenate([rear, front]))
                val = jnp.sum(px) + jnp.sum(mpx)
                if stage == "homography":
                    hom = estimate_homography(tq, normalise_points(nrm, px))
                    val = val + jnp.sum(hom.H)
                elif stage == "vision":
                    out = observe(target_px, px, rect, mode, 0.0, frame_gate=settings.frame_gate, hold_gate=settings.hold_gate)
                    rect = out.rectifier
                    val = val + out.state.rho_bar + out.state.alpha_bar + out.state.phi_bar
                return (rect, acc + val), None

            (_, acc), _ = jax.lax.scan(frame, (initial_rectifier_state(dt_), jnp.zeros((), dt_)), jnp.arange(frames))
            return acc

        return jax.jit(jax.vmap(one))

    rows = []
    for stage in ("camera", "homography", "vision"):
        fn = make(stage)
        t0 = time.perf_counter()
        c = fn.lower(p0).compile()
        comp = time.perf_counter() - t0
        run = _median_time(c, p0, repeats=repeats)
        rows.append(
            {
                "stage": stage,
                "batch": batch,
                "frames": frames,
                "run_s": run,
                "compile_s": comp,
                "frames_per_s": batch * frames / run,
                "us_per_frame_step": run / frames * 1e6,
            }
        )
    return rows


def linalg_rates(n: int = 1 << 18, repeats: int = 5, seed: int = 0) -> list[dict]:
    """Batched problems per second of small decompositions, float32, on random well-posed inputs."""
    rng = np.random.default_rng(seed)

    def spd(k):
        a = rng.normal(size=(n, k, k + 2)).astype(np.float32)
        return jnp.asarray(a @ a.transpose(0, 2, 1) / (k + 2) + 0.1 * np.eye(k, dtype=np.float32))

    m9, m8, m3 = spd(9), spd(8), spd(3)
    b8 = jnp.asarray(rng.normal(size=(n, 8)).astype(np.float32))
    cases = {
        "eigh 9x9": (jax.jit(lambda m: jnp.linalg.eigh(m)[1][:, :, 0]), (m9,)),
        "eigh 3x3": (jax.jit(lambda m: jnp.linalg.eigh(m)[1][:, :, 0]), (m3,)),
        "solve 8x8": (jax.jit(lambda m, b: jnp.linalg.solve(m, b[..., None])[..., 0]), (m8, b8)),
        "inv 3x3": (jax.jit(jnp.linalg.inv), (m3,)),
        "unrolled Cholesky solve 8x8": (jax.jit(jax.vmap(lambda a, b: cholesky_solve(a, b)[0])), (m8, b8)),
    }
    rows = []
    ref = np.linalg.solve(np.asarray(m8, np.float64)[:64], np.asarray(b8, np.float64)[:64, :, None])[..., 0]
    for name, (fn, args) in cases.items():
        run = _median_time(fn, *args, repeats=repeats)
        row = {"op": name, "n": n, "run_s": run, "per_s": n / run}
        if name == "unrolled Cholesky solve 8x8":
            got = np.asarray(fn(*args))[:64]
            row["rel_err_vs_float64"] = float(np.linalg.norm(got - ref) / np.linalg.norm(ref))
        rows.append(row)
    return rows


def format_profile(prof: dict) -> str:
    lines = []
    tr = prof.get("trace")
    if tr:
        lines.append(
            f"trace of {tr['what']}: wall {tr['wall_s']:.3f} s, {tr.get('launches', 0)} kernel launches "
            f"({tr.get('launches', 0) / max(tr['frames'], 1):.0f} per frame), busy {tr.get('busy_us', 0) / 1e6:.3f} s "
            f"({tr['source']})"
        )
        lines.append("| kernel | total (ms) | launches | share |")
        lines.append("|---|---|---|---|")
        for k in tr["kernels"]:
            lines.append(f"| {k['name'][:90]} | {k['total_us'] / 1e3:.2f} | {k['count']} | {100 * k['share']:.1f} % |")
    if prof.get("stages"):
        lines.append("| stage (cumulative) | batch | frames | run (s) | rollout-frames/s | us per frame step |")
        lines.append("|---|---|---|---|---|---|")
        for r in prof["stages"]:
            lines.append(
                f"| {r['stage']} | {r['batch']} | {r['frames']} | {r['run_s']:.4f} | {r['frames_per_s']:.3g} | "
                f"{r['us_per_frame_step']:.1f} |"
            )
    if prof.get("linalg"):
        lines.append("| op (float32) | batch | problems/s |")
        lines.append("|---|---|---|")
        for r in prof["linalg"]:
            extra = f" (rel. error {r['rel_err_vs_float64']:.1e})" if "rel_err_vs_float64" in r else ""
            lines.append(f"| {r['op']} | {r['n']} | {r['per_s']:.3g}{extra} |")
    return "\n".join(lines)


def profile(
    cfg, backend: str, batch: int, horizon_s: float, logdir: str, repeats: int = 3, linalg_n: int = 1 << 16, log=_log.info
) -> dict:
    """The trace of one closed-loop call, the vision stages and the linear-algebra rates; files into logdir.

    log: the progress lines (default: this module's logger at INFO, which ``pushvs -q`` silences)."""
    c = apply_overrides(cfg, [f"run.backend={backend}", f"run.horizon_s={horizon_s}"], validate=False)
    settings = settings_from_config(c, record=False)
    p = loop_params(c, batch)
    log(f"profile: {backend} closed loop, batch {batch}, {settings.n_frames} frames")
    lowered = batched_rollout(settings).lower(p)
    compiled = lowered.compile()
    os.makedirs(logdir, exist_ok=True)
    with gzip.open(os.path.join(logdir, f"hlo_{backend}.txt.gz"), "wt") as f:
        f.write(compiled.as_text())
    tr = trace_kernels(compiled, (p,), logdir)
    tr.update(what=f"{backend} closed loop, batch {batch}", frames=settings.n_frames)
    out = {"trace": tr}
    if backend == "ideal":
        log(f"profile: vision stages, batch {batch}")
        out["stages"] = stage_rates(c, batch, settings.n_frames, repeats)
    if linalg_n:
        log(f"profile: linear algebra, batch {linalg_n}")
        out["linalg"] = linalg_rates(linalg_n, repeats)
    write_json_atomic(Path(logdir) / f"profile_{backend}.json", out)
    return out
