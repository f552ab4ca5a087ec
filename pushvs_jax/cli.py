"""The ``pushvs`` command line.

Bad input (a malformed config, an unknown key, an impossible value) is
reported as ``error: FILE: KEY: REASON`` with exit status 2, before any work.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from ._version import __version__
from .compile_cache import ENV_VAR, configure_compile_cache, default_cache_dir
from .failures import FAILURE_NAMES, Outcome
from .runtime import (
    INTERRUPT_EXIT,
    STALL_EXIT,
    Stalled,
    call_with_limit,
    end_process,
    exit_now,
    jaxlib_lapack_deadlock,
    wait_for_writes,
)
from .study.cluster import COORDINATOR_TIMEOUT_S, HEARTBEAT_TIMEOUT_S, ClusterError, ProcessesLost, leave, resolve_spec, start
from .study.config import FIGURE_KINDS, ConfigError, apply_overrides, full_size, load_config, variant_configs
from .study.experiment import BackendUnavailable, reproduce_paper, require_backend
from .study.optimize import run_optimize
from .study.sensitivity import run_sensitivity
from .study.sweep import STALL_FACTOR, STALL_MIN_S, RunDirConflict, RunDirError, load_results, load_study, run_study
from .tools.bench import format_table, run_bench
from .tools.profiling import format_profile, profile
from .xla_flags import apply_cpu_compile_flags

# Imported only by the commands that use them: the figures (matplotlib: 0.3 s of start-up) and the demo
# (it builds arrays at import, which starts JAX's backend, a GPU's included).


# by name, not __name__: run as `python -m pushvs_jax.cli` this module is "__main__", outside the package logger
LOG = logging.getLogger("pushvs_jax.cli")


def _demo(args) -> int:
    from .demo import vision_demo

    vision_demo(noise_px=args.noise_px, seed=args.seed)
    return 0


# Where each command writes unless --out says otherwise; {name}: the config file's name without its extension.
DEFAULT_OUT = {
    "reproduce-paper": os.path.join("out", "paper"),
    "run": os.path.join("out", "{name}"),
    "optimize": os.path.join("out", "optimize_{name}"),
    "sensitivity": os.path.join("out", "sensitivity_{name}"),
}


def default_out(command: str, config: str | None) -> str:
    """The output directory of ``command`` run on ``config`` without --out (DEFAULT_OUT)."""
    name = os.path.splitext(os.path.basename(config))[0] if config else "paper"
    return DEFAULT_OUT[command].format(name=name)


def _load(args, *, backend_presets: bool = False):
    overrides = list(args.set or [])
    if getattr(args, "backend", None):
        overrides.append(f"run.backend={args.backend}")
    return load_config(args.config, overrides, backend_presets=backend_presets, log=LOG.info)


def _reproduce(args) -> int:
    # The paper's law cannot turn the box on sticking contacts (docs/mjx_plant.md): on MJX the
    # reproduction uses the law for them unless the config or --set names a preset.
    cfg = _load(args, backend_presets=True)
    reproduce_paper(cfg, args.out, plot=not args.no_plots)
    if args.animate:
        from .viz.animate import animate_run

        animate_run(args.out)
    return 0


def _animate(args) -> int:
    from .viz.animate import AnimationError, animate_run

    fmt = args.format or ("mp4" if str(args.out).lower().endswith(".mp4") else "gif")
    try:
        animate_run(
            args.dir,
            case=args.case,
            out=args.out,
            fmt=fmt,
            fps=args.fps,
            every=args.every,
            full_image=args.full_image,
            progress=not args.no_progress,
        )
    except AnimationError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


def _summary_lines(name, res) -> list[str]:
    n = len(res["converged"])
    wall = res.timings["total_wall_s"]
    lines = [
        f"{(name + ': ') if name else ''}{n} rollouts, {res['converged'].mean() * 100:.1f} % converged, "
        f"{wall:.1f} s in the chunks ({n / max(wall, 1e-9):.1f} rollouts/s; compile {res.timings['compile_s']:.1f} s)"
    ]
    peak = res.timings.get("peak_device_bytes")
    if peak:
        lines.append(
            f"  peak device memory {peak / 2**30:.2f} GiB ({peak / res.manifest['chunk']:.0f} bytes per rollout of a "
            f"{res.manifest['chunk']}-rollout chunk; summaries only, no trajectories)"
        )
    from .viz.classes import CLASS_LABELS, has_outcome, rollout_classes  # numpy only, no matplotlib

    for label, k in zip(CLASS_LABELS, np.bincount(rollout_classes(res), minlength=len(CLASS_LABELS)), strict=True):
        if k:
            lines.append(f"  {label:<28} {k:>8} ({k / n * 100:.1f} %)")
    failed = np.asarray(res["outcome"]) == Outcome.FAILED if has_outcome(res) else np.asarray(res["failure"]) != 0
    codes, counts = np.unique(np.asarray(res["failure"])[failed], return_counts=True)
    for c, k in zip(codes, counts, strict=True):
        lines.append(f"    {FAILURE_NAMES[int(c)]:<26} {k:>8} ({k / n * 100:.1f} %)")
    if "strict_converged" in res:
        lines.append(f"  strict grade (the earlier evaluation): {np.mean(res['strict_converged']) * 100:.1f} % converged")
    return lines


def full_sized(cfg, overrides):
    """cfg at its ``[sweep.full]`` size, the ``--set sweep.*`` overrides applied again on top: what the user
    sets explicitly wins over the config's full-size table (``--full --set sweep.chunk=N`` runs chunks of N)."""
    sweep_sets = [o for o in overrides if o.split("=", 1)[0].strip().startswith("sweep.")]
    cfg = full_size(cfg)
    return apply_overrides(cfg, sweep_sets) if sweep_sets else cfg


def _process_count() -> int:
    import jax  # here: `pushvs --help` and `pushvs plot` need not import JAX

    return jax.process_count()


def _join_group(args) -> int:
    """Initialise jax.distributed when this process is one of several (flags, environment, SLURM); its rank."""
    spec = resolve_spec(args.coordinator, args.num_processes, args.process_id)
    if spec is None:
        return 0
    took = start(spec, args.coordinator_timeout_s, args.heartbeat_timeout_s)
    where = spec.coordinator or "from SLURM"
    LOG.info(f"process {spec.process_id} of {spec.num_processes} ({spec.source}; coordinator {where}): joined in {took:.2f} s")
    return spec.process_id


def _run(args) -> int:
    rank = _join_group(args)  # before any JAX computation
    cfg = _load(args)
    if args.full:
        if not cfg.sweep.full:
            print(
                f"error: {args.config}: sweep.full: --full needs a [sweep.full] table (samples / chunk / axes)", file=sys.stderr
            )
            return 2
        cfg = full_sized(cfg, args.set or [])
    for _, v in variant_configs(cfg, args.config):  # every variant validated before any work
        require_backend(v)
    out = run_study(
        cfg,
        args.out,
        file=args.config,
        restart=args.restart,
        progress=not args.no_progress,
        stall_factor=args.stall_factor,
        stall_min_s=args.stall_min_s,
        log=LOG.info,  # progress lines: diagnostics (-q silences them); the results below go to stdout
        only=args.variant,
    )
    if rank != 0:
        LOG.info(f"process {rank}: done; process 0 prints the results and draws the figures")
        leave(rank)
        return 0
    if _process_count() > 1:
        leave(rank)  # the others have finished: the results below are process 0's alone
    if args.variant:
        for name in args.variant:
            print("\n".join(_summary_lines(name, load_results(out / name))))
        print(f"results: pushvs_jax.load_results({str(out / args.variant[0])!r}) (one per variant directory)")
        LOG.info(f"figures skipped (--variant: draw them with pushvs plot {out} once every variant has run)")
        return 0
    t0 = time.perf_counter()
    studies = load_study(out)
    for name, res in studies.items():
        print("\n".join(_summary_lines(name, res)))
    LOG.info(f"results loaded and summarised in {time.perf_counter() - t0:.1f} s")
    print(
        f"results: pushvs_jax.load_results({str(out)!r})"
        if not cfg.sweep.variants
        else f"results: pushvs_jax.load_study({str(out)!r}) (one pushvs_jax.load_results per variant directory)"
    )
    if not args.no_plots:
        from .viz.sweeps import plot_study

        plot_study(out, studies=studies)  # the results loaded above, not read again
    else:
        LOG.info(f"figures skipped (--no-plots; draw them with pushvs plot {out})")
    return 0


def _optimize(args) -> int:
    cfg = _load(args)
    run_optimize(cfg, args.out, restart=args.restart, search=False if args.no_search else None, plot=not args.no_plots)
    return 0


def _sensitivity(args) -> int:
    cfg = _load(args)
    run_sensitivity(cfg, args.out, heights=args.heights, tilts=args.tilts, plot=not args.no_plots)
    return 0


def _plot(args) -> int:
    from .viz.sweeps import plot_study

    try:
        plot_study(args.dir, fig_dir=args.out, kind=args.kind, partial=args.partial)
    except (FileNotFoundError, ValueError) as e:
        study = Path(args.dir) / "study.json"
        hint = "; a study whose variants have not all run: --partial draws the finished ones" if study.exists() else ""
        print(f"error: {e}{hint}", file=sys.stderr)
        return 2
    return 0


def _bench(args) -> int:
    cfg = load_config(args.config, list(args.set or []))
    backends = ("ideal", "mjx") if args.backend == "all" else (args.backend,)
    res = run_bench(
        cfg,
        backends=backends,
        sizes=tuple(args.sizes),
        horizon_s=args.horizon_s,
        repeats=args.repeats,
        horizons=tuple(args.horizons or ()),
        c_engine=not args.no_c_engine,
        horizon_batch=args.horizon_batch,
        c_engine_batch=args.c_engine_batch,
        out=args.out,  # checked before any measurement, rewritten after each
    )
    print(format_table(res))
    if args.out:
        print(f"written: {args.out}")
    if args.profile:
        for kind in backends:
            prof = profile(
                cfg,
                kind,
                args.sizes[-1],
                args.profile_horizon_s or args.horizon_s,
                args.profile,
                repeats=args.repeats,
                linalg_n=args.profile_linalg if kind == backends[0] else 0,
            )
            print(format_profile(prof))
        print(f"profile written: {args.profile}")
    return 0


def _checked(kind: type, low: float | None = None, *, strict: bool = True):
    """An argparse ``type=``: a finite number of ``kind`` (and > or >= ``low``); a bad one is a one-line usage error."""
    rule = "a finite number" if kind is float else "an integer"
    if low is not None:
        rule += f" {'>' if strict else '>='} {low:g}"

    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {rule}, got {text!r}") from None
        if not math.isfinite(v) or (low is not None and (v <= low if strict else v < low)):
            raise argparse.ArgumentTypeError(f"must be {rule}, got {text!r}")
        return v

    parse.__name__ = kind.__name__
    return parse


POSITIVE_INT, COUNT = _checked(int, 0), _checked(int, 0, strict=False)
POSITIVE, NON_NEGATIVE, FINITE = _checked(float, 0), _checked(float, 0, strict=False), _checked(float)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pushvs", description="Uncalibrated image-based pushing with two mobile robots, in JAX.")
    p.add_argument("--version", action="version", version=f"pushvs_jax {__version__}")
    verbosity = p.add_mutually_exclusive_group()
    verbosity.add_argument("-v", "--verbose", action="store_true", help="also print debugging diagnostics (to stderr)")
    verbosity.add_argument("-q", "--quiet", action="store_true", help="print only results, warnings and errors")
    # Every command that compiles takes --compile-cache (after the command's name, like its other options).
    cache = argparse.ArgumentParser(add_help=False)
    cache.add_argument(
        "--compile-cache",
        default=None,
        metavar="DIR|off",
        help=f"keep compiled programs in DIR, so that a second run compiles in seconds (default: ${ENV_VAR}, else "
        f"{default_cache_dir()} on a GPU, none on a CPU: docs/performance.md says why); off: no cache",
    )
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("demo", parents=[cache], help="print a demonstration of the vision front-end on a synthetic scene")
    d.add_argument("--noise-px", type=NON_NEGATIVE, default=0.5, help="pixel noise (standard deviation, px)")
    d.add_argument("--seed", type=COUNT, default=0)
    d.set_defaults(func=_demo)

    r = sub.add_parser(
        "reproduce-paper", parents=[cache], help="the paper's three pushes: a table, figures, summary.json, trajectories.npz"
    )
    r.add_argument("--backend", choices=["ideal", "mjx"], default=None, help="plant (default: the config's run.backend)")
    r.add_argument("--out", default=None, help="output directory (default: out/paper)")
    r.add_argument("--config", default=None, help="experiment config (TOML; default: the built-in experiments/paper.toml)")
    r.add_argument(
        "--set", action="append", metavar="KEY=VALUE", help="override a config key, e.g. camera.eye=[6,-14,9] (repeatable)"
    )
    r.add_argument("--no-plots", action="store_true", help="skip the figures")
    r.add_argument("--animate", action="store_true", help="also write a video of each case (GIF: pushvs animate OUT)")
    r.set_defaults(func=_reproduce)

    u = sub.add_parser(
        "run", parents=[cache], help="a sweep: every case x the [sweep] axes, chunked, sharded over the local devices, resumable"
    )
    u.add_argument("config", help="experiment config (TOML) with a [sweep] section")
    u.add_argument("--out", default=None, help="output directory (default: out/<config name>)")
    u.add_argument("--backend", choices=["ideal", "mjx"], default=None, help="plant (default: the config's run.backend)")
    u.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config key (repeatable)")
    u.add_argument("--restart", action="store_true", help="discard the results in --out and start over")
    u.add_argument("--no-progress", action="store_true", help="no progress bar")
    u.add_argument("--full", action="store_true", help="the full-size sweep of the config's [sweep.full] table (GPU-sized)")
    u.add_argument("--no-plots", action="store_true", help="skip the figures (draw them later with pushvs plot DIR)")
    u.add_argument(
        "--variant",
        action="append",
        metavar="NAME",
        help="run this variant of the config's [sweep.variants] only (repeatable); runs of the others into the same --out, "
        "one after another or side by side, complete the study (figures: pushvs plot DIR once all have run)",
    )
    u.add_argument(
        "--stall-factor",
        type=NON_NEGATIVE,
        default=STALL_FACTOR,
        metavar="F",
        help=f"a chunk that takes F times its expected time (the median chunk so far; the compile time for the "
        f"first) is abandoned and the run stopped, resumable (default: {STALL_FACTOR:g}; 0: no limit)",
    )
    u.add_argument(
        "--stall-min-s",
        type=NON_NEGATIVE,
        default=STALL_MIN_S,
        metavar="S",
        help=f"... but never before S seconds (default: {STALL_MIN_S:g})",
    )
    g = u.add_argument_group(
        "several processes (jax.distributed; docs/distributed.md)",
        "one process by default; also from PUSHVS_COORDINATOR, PUSHVS_NUM_PROCESSES, PUSHVS_PROCESS_ID or SLURM",
    )
    g.add_argument("--coordinator", metavar="HOST:PORT", default=None, help="address of process 0 (the coordinator)")
    g.add_argument("--num-processes", type=POSITIVE_INT, metavar="N", default=None, help="the number of processes")
    g.add_argument("--process-id", type=COUNT, metavar="I", default=None, help="this process's id, 0 .. N-1")
    g.add_argument(
        "--coordinator-timeout-s",
        type=POSITIVE,
        metavar="S",
        default=COORDINATOR_TIMEOUT_S,
        help=f"give up when the coordinator does not answer or not every process joins within S s (default: {COORDINATOR_TIMEOUT_S})",
    )
    g.add_argument(
        "--heartbeat-timeout-s",
        type=POSITIVE,
        metavar="S",
        default=HEARTBEAT_TIMEOUT_S,
        help=f"a process silent for S s counts as dead; the others finish without it (default: {HEARTBEAT_TIMEOUT_S})",
    )
    u.set_defaults(func=_run)

    b = sub.add_parser(
        "bench", parents=[cache], help="throughput: closed loop (ideal, MJX), the MJX physics floor, MuJoCo's C engine"
    )
    b.add_argument("--backend", choices=["ideal", "mjx", "all"], default="all")
    b.add_argument("--sizes", type=POSITIVE_INT, nargs="+", default=[1024, 4096], help="batch sizes (default: 1024 4096)")
    b.add_argument("--horizon-s", type=POSITIVE, default=10.0, help="simulated seconds per rollout (default: 10)")
    b.add_argument(
        "--horizons", type=POSITIVE, nargs="+", default=None, help="also time these horizons, at --horizon-batch rollouts"
    )
    b.add_argument(
        "--horizon-batch", type=POSITIVE_INT, default=None, help="batch of the horizon series (default: the first size)"
    )
    b.add_argument(
        "--c-engine-batch", type=POSITIVE_INT, default=None, help="rollouts of the C-engine baseline (default: the first size)"
    )
    b.add_argument("--repeats", type=POSITIVE_INT, default=3, help="timed calls per measurement, median reported (default: 3)")
    b.add_argument("--no-c-engine", action="store_true", help="skip the mujoco.rollout baseline")
    b.add_argument("--config", default=None, help="experiment config (default: the paper's)")
    b.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config key (repeatable)")
    b.add_argument("--out", default=None, help="write the results as JSON here")
    b.add_argument(
        "--profile",
        default=None,
        metavar="DIR",
        help="also trace one closed-loop call at the largest size (kernels by time), time the vision stages "
        "and the small linear algebra; trace, HLO and JSON into DIR",
    )
    b.add_argument("--profile-horizon-s", type=POSITIVE, default=None, help="horizon of the profiled call (default: --horizon-s)")
    b.add_argument(
        "--profile-linalg", type=COUNT, default=1 << 16, metavar="N", help="batch of the linear-algebra rates (0: skip)"
    )
    b.set_defaults(func=_bench)

    o = sub.add_parser(
        "optimize",
        parents=[cache],
        help="tune the gains by gradient (optax) over the config's batch; held-out check; random search at the same budget",
    )
    o.add_argument("config", help="experiment config (TOML) with an [optimize] section (e.g. experiments/optimize_gains.toml)")
    o.add_argument("--out", default=None, help="output directory (default: out/optimize_<config name>)")
    o.add_argument("--backend", choices=["ideal", "mjx"], default=None, help="plant (default: the config's run.backend)")
    o.add_argument(
        "--set", action="append", metavar="KEY=VALUE", help="override a config key, e.g. optimize.steps=10 (repeatable)"
    )
    o.add_argument("--restart", action="store_true", help="discard the checkpoint in --out and start over")
    o.add_argument("--no-search", action="store_true", help="skip the random-search comparison (optimize.search = false)")
    o.add_argument("--no-plots", action="store_true", help="skip the figures")
    o.set_defaults(func=_optimize)

    s = sub.add_parser(
        "sensitivity",
        parents=[cache],
        help="gradients of the soft time to converge and the final error with respect to the camera's "
        "height, tilt, focal length and principal point, over a map of placements",
    )
    s.add_argument(
        "config", help="experiment config (TOML); the batch is its [sweep.axes] drawn optimize.batch times (docs/optimize.md)"
    )
    s.add_argument("--out", default=None, help="output directory (default: out/sensitivity_<config name>)")
    s.add_argument("--backend", choices=["ideal", "mjx"], default=None, help="plant (default: the config's run.backend)")
    s.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config key, e.g. gains.k_rho=0.1 (repeatable)")
    s.add_argument(
        "--heights", type=POSITIVE, nargs="+", default=None, help="camera heights, m (default: 0.7, 1, 1.3 x the config's)"
    )
    s.add_argument(
        "--tilts",
        type=FINITE,
        nargs="+",
        default=None,
        help="depression angles of the optical axis, deg (default: the config's -10, 0, +10)",
    )
    s.add_argument("--no-plots", action="store_true", help="skip the figure")
    s.set_defaults(func=_sensitivity)

    q = sub.add_parser("plot", help="redraw a sweep's figures and summary table from its saved results (nothing is rerun)")
    q.add_argument("dir", help="a pushvs run output directory")
    q.add_argument("--out", default=None, help="where to write the figures (default: DIR/figures)")
    q.add_argument("--kind", choices=FIGURE_KINDS, default=None, help="figure kind (default: the run's sweep.figures)")
    q.add_argument(
        "--partial",
        action="store_true",
        help="a study whose variants have not all run (pushvs run --variant): draw the finished ones, naming the others",
    )
    q.set_defaults(func=_plot)

    a = sub.add_parser(
        "animate",
        help="a video of each push of a reproduce-paper run, from its saved files: the camera's image beside the top view",
    )
    a.add_argument("dir", help="a pushvs reproduce-paper output directory (summary.json, trajectories.npz)")
    a.add_argument("--case", default=None, help="the case to draw, by name (default: every case, one video each)")
    a.add_argument(
        "--out", default=None, metavar="FILE", help="the video file, for one case (default: DIR/video_<case>.<format>)"
    )
    a.add_argument(
        "--format",
        choices=["gif", "mp4"],
        default=None,
        help="gif (Pillow) or mp4 (needs imageio-ffmpeg); default: --out's extension, else gif",
    )
    a.add_argument(
        "--fps",
        type=POSITIVE,
        default=None,
        help="frames per second (default: the video runs at 10 x real time; docs/results.md)",
    )
    a.add_argument(
        "--every",
        type=POSITIVE_INT,
        default=None,
        metavar="K",
        help="keep every K-th recorded sample (default: the smallest K that keeps the default rate at 25 fps or fewer)",
    )
    a.add_argument(
        "--full-image",
        action="store_true",
        help="show the whole camera image (default: the part where the object, the markers and the target are)",
    )
    a.add_argument("--no-progress", action="store_true", help="no progress bar")
    a.set_defaults(func=_animate)
    return p


class _StderrHandler(logging.Handler):
    """A handler to whatever ``sys.stderr`` is at the time of each record (a test's capture included)."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            print(self.format(record), file=sys.stderr, flush=True)
        except Exception:  # logging's own rule: a failing handler never stops the program
            self.handleError(record)


def configure_logging(level: int) -> None:
    """The package's diagnostics (``logging.getLogger("pushvs_jax")`` and its children) go to stderr as plain
    messages at ``level``: INFO by default (what the commands have always printed), WARNING with -q, DEBUG with -v.
    Results tables stay on stdout.  Calling it again (a second ``main`` in one process) replaces the handler."""
    root = logging.getLogger("pushvs_jax")
    for h in [h for h in root.handlers if isinstance(h, _StderrHandler)]:
        root.removeHandler(h)
    handler = _StderrHandler()
    handler.setFormatter(logging.Formatter("%(message)s"))
    root.addHandler(handler)
    root.setLevel(level)
    root.propagate = False


def _interrupted_note(args) -> str:
    """What a Ctrl-C leaves behind, by command."""
    out = getattr(args, "out", None)
    if args.command == "run":
        return f"the finished chunks are kept in {out}; run the same command to continue"
    if args.command == "optimize":
        return f"the checkpoint in {out} is kept; run the same command to continue"
    return "every file written so far is complete"


def main(argv=None) -> int:
    """The ``pushvs`` command.  The command runs in a worker thread while this one waits: a Ctrl-C is seen at
    once, even during a compile; the process then ends after the file being written (a second Ctrl-C: at once)
    without the interpreter's teardown, which can crash while XLA still runs the abandoned call."""
    apply_cpu_compile_flags()  # before any computation starts JAX's CPU backend (pushvs_jax.xla_flags)
    args = build_parser().parse_args(argv)
    configure_logging(logging.DEBUG if args.verbose else logging.WARNING if args.quiet else logging.INFO)
    if args.command in DEFAULT_OUT and args.out is None:
        args.out = default_out(args.command, getattr(args, "config", None))
    warning = jaxlib_lapack_deadlock()
    if warning:
        LOG.warning(f"warning: {warning}")
    if hasattr(args, "compile_cache"):  # the commands that compile (not plot: it need not even start JAX)
        configure_compile_cache(args.compile_cache)
    try:
        return call_with_limit(lambda: args.func(args), limit_s=None, what=f"pushvs {args.command}")
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except (BackendUnavailable, RunDirConflict, RunDirError, ClusterError) as e:  # RunDirError: a damaged run or --out
        print(f"error: {e}", file=sys.stderr)
        return 2
    except ProcessesLost as e:
        print(f"error: {e}", file=sys.stderr)
        return STALL_EXIT
    except Stalled as e:
        print(f"\nerror: {e}", file=sys.stderr)
        exit_now(STALL_EXIT)
    except KeyboardInterrupt:
        print("\ninterrupt: stopping (Ctrl-C again to stop at once)", file=sys.stderr, flush=True)
        wait_for_writes()
        print(f"interrupted: {_interrupted_note(args)}", file=sys.stderr)
        exit_now(INTERRUPT_EXIT)
    return 0  # pragma: no cover - exit_now does not return


def console() -> None:
    """The ``pushvs`` program (its entry point, and ``python -m pushvs_jax.cli``): ``main``, then the process
    ends without the interpreter's teardown once its exit handlers have run (``runtime.end_process``).
    ``main`` itself returns its exit status, for callers whose process goes on (the tests, the benchmarks)."""
    try:
        code: object = main()
    except SystemExit as e:  # argparse's --help, --version and usage errors
        code = e.code
    end_process(code)


if __name__ == "__main__":
    console()
