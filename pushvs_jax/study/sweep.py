"""The batch driver behind ``pushvs run``: chunked, sharded, resumable sweeps.

``design(cfg)`` expands ``[sweep]`` into a table of per-rollout values (one row
per rollout: case, grid point, sample); ``run_sweep(cfg, out_dir)`` runs it in
chunks of ``sweep.chunk`` rollouts, each chunk one call of the compiled,
vmapped rollout with its batch axis sharded over every local device (a 1-D
``jax.sharding.Mesh``), and writes each chunk's summary to
``out_dir/chunks/chunk_NNNNN.npz`` atomically (a temporary file renamed into
place).  Started again with the same config, it skips the chunks already
there, so an interrupted run loses nothing and repeats nothing; a different
config in an existing directory is refused unless ``restart=True``.  A chunk
that does not return within a multiple of its expected time is abandoned and
``ChunkStalled`` raised (the run resumes from the finished chunks), and
Ctrl-C stops the run at once except while a chunk is being written
(``pushvs_jax.runtime``).

Integrity: every chunk carries its rows (``row``), the config hash
(``_config_hash``) and a sha256 of its own contents (``_sha256``); resume,
``load_results`` and ``pushvs plot`` check all three, so a chunk that was
swapped with another, truncated, bit-flipped or copied from another run is
named, and recomputed (resume) or refused (loading) -- never used.  A
damaged manifest is a one-line ``ManifestCorrupt``.  Two runs into one
directory share its chunks through claim files (``run_sweep``).

``load_results(out_dir)`` returns the per-rollout arrays (a ``Results`` dict,
every entry with the rollouts along axis 0) with the provenance
(``.manifest``) and chunk timings (``.timings``) kept apart.

Reproducibility: a rollout's pixel-noise key is ``fold_in(PRNGKey(run.seed),
row)`` and the distribution axes are drawn from ``default_rng([sweep.seed,
axis])``, so results do not depend on the chunk size or the device count.

Several processes (``pushvs run --coordinator ...``, docs/distributed.md):
after ``jax.distributed`` is initialised (``study.cluster.start``) each process
runs whole chunks on its own devices, its row of one mesh over every
process's devices (``global_mesh``), taking them one at a time from a counter
in the coordinator's key-value store, and writes them itself; process 0
prepares the directory, hands out the list of chunks to compute and waits for
the others at the end.  The results do not depend on the process count.
"""

from __future__ import annotations

import json
import logging
import math
import os
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import jax
import numpy as np
from tqdm import tqdm

from ..loop import LoopSettings, RolloutParams, batched_rollout
from ..loop.kept import compile_batched
from ..runtime import Stalled, call_with_limit, heartbeat
from .build import params_for_rows, params_from_config, settings_from_config
from .cluster import Group, Plan, ProcessesLost
from .config import Config, ConfigError, config_hash, config_to_dict, variant_configs
from .io import (
    arrays_digest,
    claim,
    claim_owner,
    peak_device_bytes,
    program_memory,
    release,
    versions,
    write_json_atomic,
    write_npz_atomic,
)

__all__ = [
    "ChunkCorrupt",
    "ChunkStalled",
    "ChunkTooLarge",
    "ChunksClaimed",
    "ManifestCorrupt",
    "Results",
    "RunDirConflict",
    "RunDirError",
    "check_chunk",
    "check_writable",
    "design",
    "design_batch",
    "global_mesh",
    "load_results",
    "load_study",
    "params_for_rows",
    "run_study",
    "run_sweep",
    "stall_limit_s",
    "write_chunk",
]

MANIFEST = "manifest.json"
STUDY = "study.json"
CHUNKS = "chunks"
CLAIMS_LOCK = ".claims.lock"  # in the run directory: held while a run claims a chunk


_log = logging.getLogger(__name__)


class RunDirConflict(RuntimeError):
    """The output directory holds a run of a different config."""


class RunDirError(ValueError):
    """An output directory that cannot be used as it is; the one-line message names the file and what to do."""


class ChunkCorrupt(RunDirError):
    """A chunk file that fails its checks (unreadable, checksum, config hash or rows): loading refuses it."""


class ManifestCorrupt(RunDirError):
    """A run's ``manifest.json`` (or ``study.json``, ``design.npz``) is unreadable or incomplete."""


class ChunksClaimed(RunDirError):
    """Chunks that another live run is still computing (claimed) when this one stopped waiting."""


class ChunkTooLarge(RunDirError):
    """A chunk whose compiled program needs more device memory than the device has free."""


MANIFEST_KEYS = ("config_hash", "n_rollouts", "chunk", "n_chunks")


def _read_json(path: Path, keys: tuple[str, ...] = ()) -> dict:
    """The JSON object at ``path``; ``ManifestCorrupt`` (one line, naming the file) if it is damaged."""
    try:
        doc = json.loads(Path(path).read_text())
    except json.JSONDecodeError as e:
        reason = f"not valid JSON: {e.msg} at line {e.lineno} column {e.colno}"
    except (OSError, UnicodeDecodeError) as e:
        reason = f"unreadable: {type(e).__name__}: {e}"
    else:
        missing = [k for k in keys if not isinstance(doc, dict) or k not in doc]
        if isinstance(doc, dict) and not missing:
            return doc
        reason = f"no {missing[0]!r} entry" if isinstance(doc, dict) else "not a JSON object"
    raise ManifestCorrupt(f"{path}: damaged ({reason}); run the same `pushvs run` command again to rewrite it")


def chunk_path(chunks_dir: Path, k: int) -> Path:
    """The file of chunk ``k``."""
    return Path(chunks_dir) / f"chunk_{k:05d}.npz"


def _claim_path(chunks_dir: Path, k: int) -> Path:
    return Path(chunks_dir) / f"chunk_{k:05d}.claim"


def _rows_text(rows) -> str:
    if rows is None:
        return "no rows"
    rows = np.asarray(rows).ravel()
    return f"rows {rows[0]}..{rows[-1]}" if rows.size else "no rows"


def check_chunk(path: Path, rows: range, config_hash: str, *, need_hash: bool = False) -> tuple[dict | None, str | None]:
    """Read and verify one chunk file: ``(arrays, None)`` if it is sound, ``(None, what is wrong)`` if not.

    Checked: that it reads whole (a truncated or damaged file does not),
    its ``_sha256`` against its contents, its ``_config_hash`` against
    ``config_hash`` and its ``row`` entry against ``rows``.  A chunk of the
    old format (written before chunks carried ``_config_hash`` and
    ``_sha256``) has only its rows checked: it is unverified, and accepted,
    unless ``need_hash`` (the manifest that named its config is damaged).
    """
    try:
        with np.load(path) as z:
            arrays = {f: z[f] for f in z.files}
    except Exception as e:
        return None, f"unreadable, truncated or damaged ({type(e).__name__}: {e})"
    if "_config_hash" in arrays or "_sha256" in arrays:
        body = {f: a for f, a in arrays.items() if f != "_sha256"}
        if "_sha256" not in arrays or str(arrays["_sha256"]) != arrays_digest(body):
            return None, "its checksum does not match its contents (changed after it was written)"
        stored = str(arrays.get("_config_hash", ""))
        if stored != config_hash:
            return None, f"from another config (hash {stored[:12]}, this run {config_hash[:12]})"
    elif need_hash:
        return None, "an old-format chunk without a config hash, and the manifest naming its config is damaged"
    got = arrays.get("row")
    if got is None or got.shape != (len(rows),) or not np.array_equal(got, np.arange(rows.start, rows.stop)):
        return None, (f"holds {_rows_text(got)}, not rows {rows.start}..{rows.stop - 1} (a copy of another chunk?)")
    return arrays, None


def write_chunk(
    chunks_dir: Path, k: int, summary: dict, rows, config_hash: str, *, wall_s: float, compile_s: float, peak_bytes: int
) -> Path:
    """Write chunk ``k``: its per-rollout ``summary`` arrays, its ``rows``, timings and ``config_hash``, and its checksum.

    Written atomically (``write_npz_atomic``); ``check_chunk`` reads it back.  Returns the file.
    """
    arrays = dict(summary)
    arrays["row"] = np.asarray(rows)
    arrays["_wall_s"] = np.asarray(wall_s)
    arrays["_compile_s"] = np.asarray(compile_s)
    arrays["_peak_bytes"] = np.asarray(peak_bytes)
    arrays["_config_hash"] = np.asarray(config_hash)
    arrays["_sha256"] = np.asarray(arrays_digest(arrays))
    path = chunk_path(chunks_dir, k)
    write_npz_atomic(path, arrays)
    return path


def check_writable(out: Path) -> None:
    """Create ``out`` if needed and write a test file into it; ``RunDirError`` (one line) if that fails."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise RunDirError(f"--out {out}: a file, not a directory: choose another --out")
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(dir=out, prefix=".pushvs-write-test-")
        os.close(fd)
        os.unlink(name)
    except OSError as e:
        raise RunDirError(f"--out {out}: not writable ({e.strerror or e}): choose another --out") from None


def design(cfg: Config) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(axis keys, values (N, n_axes) float64, case index (N,) int) of every rollout.

    Order: case slowest, then the grid axes (in key order), then the sample
    index fastest.  Distribution axes are drawn per row.
    """
    sw = cfg.sweep
    grid_axes = [(k, kind, a) for k, kind, a in sw.axes if kind in ("values", "linspace")]
    dist_axes = [(k, kind, a) for k, kind, a in sw.axes if kind in ("uniform", "normal")]
    grids = [np.asarray(a, float) if kind == "values" else np.linspace(a[0], a[1], int(a[2])) for _, kind, a in grid_axes]
    shape = (len(cfg.cases), *[len(g) for g in grids], sw.samples)
    idx = np.indices(shape).reshape(len(shape), -1)
    n = idx.shape[1]
    keys, cols = [], []
    for j, (k, _, _) in enumerate(grid_axes):
        keys.append(k)
        cols.append(grids[j][idx[1 + j]])
    for k, kind, a in dist_axes:
        rng = np.random.default_rng([sw.seed, [x for x, _, _ in sw.axes].index(k)])
        keys.append(k)
        cols.append(rng.uniform(a[0], a[1], n) if kind == "uniform" else rng.normal(a[0], a[1], n))
    values = np.stack(cols, axis=1) if cols else np.zeros((n, 0))
    return keys, values, idx[0].astype(np.int64)


STALL_FACTOR = 20.0  # a chunk slower than this many times its expected time has stalled ...
STALL_MIN_S = 120.0  # ... but never before this many seconds
COMPILE_LIMIT_S = 1800.0  # the compile (20-60 s as a rule) has stalled after this long


class ChunkStalled(Stalled):
    """A chunk (or the compile) made no progress within its limit; the finished chunks are kept."""


def design_batch(cfg: Config, batch: int) -> RolloutParams:
    """RolloutParams for ``batch`` rows of the config's design, cycled from its first (for benchmarks: a batch of
    any size with the design's cases and values)."""
    keys, values, case_idx = design(cfg)
    return params_for_rows(cfg, params_from_config(cfg), keys, values, case_idx, np.arange(batch) % len(case_idx))


def stall_limit_s(expected_s: float, factor: float | None = STALL_FACTOR, min_s: float = STALL_MIN_S) -> float | None:
    """The time after which a chunk expected to take ``expected_s`` counts as stalled (None: no limit)."""
    if factor is None or factor <= 0:
        return None
    return max(min_s, factor * expected_s)


def compile_rollout(fn, p, settings: LoopSettings | None = None):
    """The compiled rollout ``fn`` (``batched_rollout(settings)``) for the shapes of ``p`` (one compile per run).

    With ``settings`` and the compile cache on, it is compiled from a kept traced program
    (``loop.kept.compile_batched``), which a warm run loads instead of tracing the rollout again.
    """
    return compile_batched(fn, p, settings)


def run_chunk(compiled, p):
    """One chunk's summary, on the host."""
    return jax.device_get(compiled(p).summary)


def _chunk_rows(k: int, size: int, n: int) -> range:
    return range(k * size, min((k + 1) * size, n))


def _free_device_bytes(devices) -> int | None:
    """The least free memory over ``devices`` (bytes), or None where the backend reports none (the CPU)."""
    free = []
    for d in devices:
        try:
            stats = d.memory_stats() or {}
        except Exception:  # backend without memory stats
            stats = {}
        if "bytes_limit" in stats:
            free.append(int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0)))
    return min(free) if free else None


def host_available_bytes() -> int | None:
    """The host's available memory (bytes): MemAvailable of /proc/meminfo, else the free pages; None if unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def check_chunk_memory(compiled, devices, size: int) -> None:
    """Refuse (``ChunkTooLarge``, with the numbers and a chunk that fits) a chunk whose program does not fit.

    XLA's memory analysis of the compiled program against the devices' free
    memory; nothing is allocated to find out.  CPU devices report no memory of
    their own: they share the host's, so each gets the host's available memory
    divided by their number.  Skipped (a debug note) where neither is known or
    the backend gives no analysis.
    """
    memory = program_memory(compiled)  # what a call adds beyond its (resident) arguments
    need = None if memory is None else memory.beyond_arguments
    free = _free_device_bytes(devices)
    where = str(devices[0])
    if free is None and devices[0].platform == "cpu":
        host = host_available_bytes()
        if host is not None:
            free, where = host // len(devices), f"the host (shared by {len(devices)} CPU device(s))"
    if need is None or free is None:
        _log.debug("chunk memory check skipped: the %s backend reports no memory analysis or free memory", devices[0].platform)
        return
    _log.debug("a chunk of %d rollouts needs %d bytes per device, %d free", size, need, free)
    if need > free:
        nd = len(devices)
        fit = max(nd, int(size * 0.8 * free / need) // nd * nd)
        raise ChunkTooLarge(
            f"sweep.chunk={size}: a chunk needs {need / 2**30:.2f} GiB of device memory per device (XLA's estimate), "
            f"{where} has {free / 2**30:.2f} GiB free: set --set sweep.chunk={fit} or smaller"
        )


def _prepare_dir(cfg: Config, out: Path, h: str, restart: bool, log) -> bool:
    """Check the manifest of ``out`` against ``cfg``; returns True when it was damaged (chunks then need a hash)."""
    chunks_dir = out / CHUNKS
    man_path = out / MANIFEST
    damaged = False
    if man_path.exists():
        try:
            old = _read_json(man_path, MANIFEST_KEYS)
        except ManifestCorrupt as e:
            old, damaged = None, not restart
            if damaged:
                log(f"{str(e).split('; ')[0]}: rewriting it; every chunk is checked against this config's hash")
        if old is not None and old.get("config_hash") != h and not restart:
            raise RunDirConflict(
                f"{out} holds a run of a different config (hash {str(old.get('config_hash', '?'))[:12]}, "
                f"this one {h[:12]}); use another --out or --restart to start over"
            )
        if restart or (old is not None and old.get("config_hash") != h):  # --restart: start over, same config too
            for f in chunks_dir.glob("chunk_*.npz"):
                f.unlink()
    elif restart and chunks_dir.exists():
        for f in chunks_dir.glob("chunk_*.npz"):
            f.unlink()
    chunks_dir.mkdir(parents=True, exist_ok=True)
    for f in chunks_dir.glob("chunk_*.npz*.tmp"):  # a chunk being written when a run stopped (not a live run's)
        k = int(f.name[len("chunk_") : len("chunk_") + 5])
        if claim_owner(_claim_path(chunks_dir, k)) is None:
            f.unlink(missing_ok=True)
    return damaged


def _scan(chunks_dir: Path, n_chunks: int, size: int, n: int, h: str, need_hash: bool, log) -> list[int]:
    """The chunks still to compute: missing, or failing ``check_chunk`` (each of those named in the log)."""
    todo = []
    for k in range(n_chunks):
        path = chunk_path(chunks_dir, k)
        if not path.exists():
            todo.append(k)
            continue
        _, problem = check_chunk(path, _chunk_rows(k, size, n), h, need_hash=need_hash)
        if problem:
            log(f"{path}: {problem}: recomputing it")
            todo.append(k)
    return todo


def _eta_text(s: float) -> str:
    return f"{s:.0f} s" if s < 120 else (f"{s / 60:.1f} min" if s < 7200 else f"{s / 3600:.1f} h")


def run_sweep(
    cfg: Config,
    out_dir,
    *,
    restart: bool = False,
    progress: bool = True,
    max_chunks: int | None = None,
    devices=None,
    log=print,
    stall_factor: float | None = STALL_FACTOR,
    stall_min_s: float = STALL_MIN_S,
    compile_limit_s: float | None = COMPILE_LIMIT_S,
    claim_wait_s: float | None = None,
) -> Path:
    """Run (or continue) the sweep of ``cfg`` into ``out_dir``; returns the directory.

    Before any work ``out_dir`` is checked for writability (``RunDirError``),
    and after the compile the chunk's device memory (XLA's estimate) against
    the devices' free memory (``ChunkTooLarge``; skipped on the CPU).

    Resume: every chunk on disk is checked (``check_chunk``: readable, its
    checksum, config hash and rows); one that fails is named in the log and
    recomputed.  A damaged manifest is rewritten, and then every chunk must
    carry this config's hash.

    Two runs into one directory: a run claims each chunk before computing it
    (``chunks/chunk_NNNNN.claim``, holding its pid and host, made under a
    ``flock``; removed once the chunk is written or the run stops).  A chunk
    claimed by another live run is skipped; when nothing else is left the run
    waits for those chunks (computing any whose claim went away unfinished),
    at most ``claim_wait_s`` seconds (None: as long as their claims live),
    then raises ``ChunksClaimed`` naming them.  A stale claim (its pid no
    longer runs on this host: a run killed outright) is taken over; a claim
    of another host, or of a pid that another process has since been given,
    is respected until its file is removed by hand (the waiting run names
    it).  The lock file is ``.claims.lock`` in the run directory.

    In a process group (``jax.distributed`` initialised, docs/distributed.md)
    process 0 prepares the directory and publishes the chunks to compute;
    every process takes them one at a time from a shared counter, claims
    (its claims also name its process id) and writes them, and process 0
    returns once every live process is done (``ProcessesLost``, with the
    finished chunks on disk, if some stopped).

    max_chunks: stop after computing this many new chunks (for tests and staged runs).
    stall_factor, stall_min_s: a chunk that has not returned after
        ``max(stall_min_s, stall_factor x its expected time)`` is abandoned and
        ``ChunkStalled`` raised (the finished chunks are on disk: the same call
        resumes).  The expected time is the median of this run's finished
        chunks, and the compile time for the first one.  ``stall_factor=None``
        turns the limit off.
    compile_limit_s: the same for the compile (None: no limit).
    progress: a tqdm bar (rate, ETA) on stderr from the first chunk on.

    Ctrl-C stops the run at once, except while a chunk is being written (it
    is finished first; a second Ctrl-C stops at once, leaving no broken file):
    ``KeyboardInterrupt`` is raised with every finished chunk on disk.
    """
    out = Path(out_dir)
    check_writable(out)
    chunks_dir = out / CHUNKS
    h = config_hash(cfg)
    group = Group() if jax.process_count() > 1 else None
    lead = group is None or group.rank == 0  # the process that prepares the directory and reports
    damaged = _prepare_dir(cfg, out, h, restart, log) if lead else False

    keys, values, case_idx = design(cfg)
    n = len(case_idx)
    if devices is None:
        devices = list(global_mesh().local_mesh.devices.flat) if group is not None else jax.devices()
    devices = list(devices)
    nd = len(devices)
    size = cfg.sweep.chunk
    size = int(math.ceil(size / nd) * nd)  # a multiple of the device count
    n_chunks = math.ceil(n / size)
    if lead:
        todo = _write_manifest(cfg, out, h, (keys, values, case_idx), size, damaged, log)
        if group is not None:
            group.publish(Plan(h, todo))
    else:
        assert group is not None
        todo = group.plan(h).todo
    where = f"{nd} {devices[0].platform} device(s)"
    if group is not None:
        where = f"{group.n} processes x {where} each"
    if lead:
        log(f"pushvs run: {n} rollouts in {n_chunks} chunks of {size} on {where}; {n_chunks - len(todo)} chunks already done")
    if not todo and group is None:
        return out
    runner = _ChunkRunner(cfg, out, keys, values, case_idx, size, devices, log, progress)
    runner.limits = (stall_factor, stall_min_s, compile_limit_s)
    runner.done_rollouts = n - sum(len(_chunk_rows(k, size, n)) for k in todo)
    runner.n_chunks, runner.left = n_chunks, len(todo)
    queue = _ChunkQueue(todo, group)
    waiting: dict[int, dict] = {}  # chunk -> the live run that claimed it
    deadline = None
    tag = {"process": group.rank, "processes": group.n} if group is not None else None
    try:
        while queue.pending() or waiting:
            if not queue.items:
                deadline = _wait_for_claims(runner, waiting, queue.items, deadline, claim_wait_s, h)
                continue
            if max_chunks is not None and runner.computed >= max_chunks:
                break
            k = queue.items.pop(0)
            owner = claim(_claim_path(chunks_dir, k), out / CLAIMS_LOCK, tag)
            if owner is not None:
                _log.debug("chunk %d is claimed by pid %s on %s: skipped for now", k, owner["pid"], owner["host"])
                waiting[k] = owner
                continue
            try:
                path = chunk_path(chunks_dir, k)
                if path.exists() and check_chunk(path, _chunk_rows(k, size, n), h)[1] is None:
                    runner.finished_elsewhere(k)  # written by another run since the scan
                    continue
                runner.run(k, h)
            finally:
                release(_claim_path(chunks_dir, k))
    finally:
        runner.close()
    if group is not None:
        _finish_group(group, runner, out, log)
    return out


def _write_manifest(cfg: Config, out: Path, h: str, table, size: int, damaged: bool, log) -> list[int]:
    """Write the manifest and the design of the run in ``out``; returns the chunks still to compute."""
    keys, values, case_idx = table
    n = len(case_idx)
    n_chunks = math.ceil(n / size)
    devices = jax.devices()  # every process's, in a group
    manifest = {
        "config_hash": h,
        "config": config_to_dict(cfg),
        "n_rollouts": n,
        "chunk": size,
        "n_chunks": n_chunks,
        "axes": keys,
        "versions": versions(),
        "devices": [str(d) for d in devices],
        "platform": devices[0].platform,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    if jax.process_count() > 1:
        manifest["processes"] = jax.process_count()
    man_path = out / MANIFEST
    if man_path.exists() and not damaged:  # same config (checked above): keep the run's creation time
        manifest["created"] = _read_json(man_path).get("created", manifest["created"])
    todo = _scan(out / CHUNKS, n_chunks, size, n, h, damaged, log)
    write_json_atomic(man_path, manifest)
    write_npz_atomic(out / "design.npz", {"values": values, "case": case_idx, "axes": np.asarray(keys, dtype=str)})
    return todo


def global_mesh() -> jax.sharding.Mesh:
    """One mesh over every process's devices: axis ``process`` (one row per process), axis ``batch`` (its devices).

    A process runs its chunks on its own row (``global_mesh().local_mesh``):
    the rollouts of a chunk are sharded over that row's ``batch`` axis, and
    chunks never span processes, so no collective crosses a process.
    """
    rows = [[d for d in jax.devices() if d.process_index == p] for p in range(jax.process_count())]
    if len({len(r) for r in rows}) != 1:
        counts = ", ".join(f"process {p}: {len(r)}" for p, r in enumerate(rows))
        raise RunDirError(f"the processes have different numbers of devices ({counts}): give each the same number")
    return jax.sharding.Mesh(np.asarray(rows), ("process", "batch"))


class _ChunkQueue:
    """The chunks this process computes next: all of the plan (one process), or in a group one index at a time
    from the group's shared counter; ``items`` also takes back chunks whose claims went away unfinished."""

    def __init__(self, todo: list[int], group: Group | None) -> None:
        self.todo, self.group = todo, group
        self.items: list[int] = list(todo) if group is None else []
        self.drawn = group is None  # the shared counter is past the end of the plan

    def pending(self) -> bool:
        if not self.items and not self.drawn:
            assert self.group is not None
            i = self.group.take()
            if i < len(self.todo):
                self.items.append(self.todo[i])
            else:
                self.drawn = True
        return bool(self.items)


def _finish_group(group: Group, runner: _ChunkRunner, out: Path, log) -> None:
    """The end of a group's run: every process says it is done; process 0 waits for the live ones and checks."""
    log(f"process {group.rank} of {group.n}: {runner.computed} chunks computed")
    lost = group.finish(runner.computed)
    if group.rank != 0:
        return
    missing = [k for k in range(runner.n_chunks) if not chunk_path(out / CHUNKS, k).exists()]
    if lost and not missing:
        log(f"process(es) {', '.join(map(str, lost))} of {group.n} stopped early, after every chunk was written")
    elif lost:
        raise ProcessesLost(
            f"process(es) {', '.join(map(str, lost))} of {group.n} stopped before finishing: {len(missing)} of "
            f"{runner.n_chunks} chunks are missing in {out}; run the same command again (any number of processes) "
            "to compute them"
        )


def _wait_for_claims(runner, waiting: dict, queue: list, deadline, claim_wait_s, h: str):
    """One poll of the chunks other runs claimed: finished ones leave ``waiting``, abandoned ones join ``queue``."""
    if deadline is not None:
        time.sleep(0.5)
    chunks_dir = runner.out / CHUNKS
    for k in sorted(waiting):
        path = chunk_path(chunks_dir, k)
        owner = claim_owner(_claim_path(chunks_dir, k))
        if owner is None:
            del waiting[k]
            if path.exists() and check_chunk(path, _chunk_rows(k, runner.size, runner.n), h)[1] is None:
                runner.finished_elsewhere(k)
            else:
                queue.append(k)  # its claim went away unfinished: compute it here
    if deadline is None and waiting:
        deadline = time.monotonic() + (claim_wait_s if claim_wait_s is not None else math.inf)
        owners = ", ".join(f"{k} (pid {o['pid']} on {o['host']})" for k, o in sorted(waiting.items()))
        runner.log(f"waiting for chunks claimed by another run: {owners}")
    if waiting and time.monotonic() > deadline:
        names = ", ".join(f"{chunk_path(chunks_dir, k).name} (pid {o['pid']} on {o['host']})" for k, o in sorted(waiting.items()))
        raise ChunksClaimed(
            f"{runner.out}: chunks still claimed by another run: {names}; run the same command again once it has finished"
        )
    return deadline


class _ChunkRunner:
    """Computes and writes chunks: the compile (once), the stall limits, the progress bar and the time estimate."""

    def __init__(self, cfg: Config, out: Path, keys, values, case_idx, size: int, devices, log, progress: bool) -> None:
        self.cfg, self.out, self.keys, self.values, self.case_idx = cfg, out, keys, values, case_idx
        self.size, self.devices, self.log, self.progress = size, devices, log, progress
        self.n = len(case_idx)
        self.settings = settings_from_config(cfg, record=False)
        self.fn = batched_rollout(self.settings)
        self.base = params_from_config(cfg)
        mesh = jax.sharding.Mesh(np.asarray(devices), ("batch",))
        self.shard = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))
        self.compiled = None
        self.compile_s = 0.0
        self.walls: list[float] = []
        self.computed = 0
        self.bar = None
        self.done_rollouts = 0
        self.n_chunks = self.left = 0
        self.limits: tuple = (STALL_FACTOR, STALL_MIN_S, COMPILE_LIMIT_S)

    def _stalled(self, e: Stalled, what: str) -> ChunkStalled:
        finished = self.n_chunks - self.left
        return ChunkStalled(
            f"{e}; {finished} of {self.n_chunks} chunks are finished in {self.out}: "
            f"run the same command again to compute the rest ({what})"
        )

    def _compile(self, p) -> None:
        self.log(f"compiling the rollout (chunks of {self.size} rollouts; 20-60 s as a rule) ...")
        t0 = time.perf_counter()
        try:
            with heartbeat("compiling the rollout", self.log):
                self.compiled = call_with_limit(
                    compile_rollout,
                    self.fn,
                    p,
                    self.settings,
                    limit_s=self.limits[2],
                    what=f"compiling the rollout of {self.out}",
                )
        except Stalled as e:
            raise self._stalled(e, "compile") from None
        self.compile_s = time.perf_counter() - t0
        check_chunk_memory(self.compiled, self.devices, self.size)

    def run(self, k: int, h: str) -> None:
        """Compute chunk ``k`` and write it (with its rows, the config hash ``h`` and its checksum)."""
        size, n = self.size, self.n
        rows = np.arange(k * size, (k + 1) * size)
        valid = rows < n
        rows = np.where(valid, rows, n - 1)  # pad the last chunk (one compiled shape)
        p = params_for_rows(self.cfg, self.base, self.keys, self.values, self.case_idx, rows)
        p = jax.device_put(p, self.shard)
        first = self.compiled is None
        if first:
            self._compile(p)
        factor, min_s, _ = self.limits
        expected = float(np.median(self.walls)) if self.walls else self.compile_s
        t0 = time.perf_counter()
        try:
            summary = call_with_limit(
                run_chunk,
                self.compiled,
                p,
                limit_s=stall_limit_s(expected, factor, min_s),
                what=f"chunk {k} ({size} rollouts, expected {expected:.1f} s)",
            )
        except Stalled as e:
            raise self._stalled(e, f"stall limit: {factor:g} x the expected time, at least {min_s:g} s") from None
        wall = time.perf_counter() - t0
        self.walls.append(wall)
        write_chunk(
            self.out / CHUNKS,
            k,
            {f: np.asarray(getattr(summary, f))[valid] for f in summary._fields},
            rows[valid],
            h,
            wall_s=wall,
            compile_s=self.compile_s if first else 0.0,
            peak_bytes=peak_device_bytes(self.devices),
        )
        self.computed += 1
        self.left -= 1
        _log.debug("chunk %d written (%d rollouts, %.2f s)", k, int(valid.sum()), wall)
        if first and self.left:
            self.log(
                f"first chunk: {wall:.1f} s (compile {self.compile_s:.1f} s); estimated "
                f"{_eta_text(wall * self.left)} for the {self.left} chunks left, "
                f"{_eta_text(self.compile_s + wall * (self.left + 1))} for this run in all"
            )
        self._advance(int(valid.sum()))

    def finished_elsewhere(self, k: int) -> None:
        """Chunk ``k`` was written by another run."""
        self.left -= 1
        self._advance(len(_chunk_rows(k, self.size, self.n)))

    def _advance(self, rollouts: int) -> None:
        if self.bar is None:
            self.done_rollouts += rollouts
            self.bar = tqdm(
                total=self.n,
                initial=self.done_rollouts,
                unit=" rollouts",
                file=sys.stderr,
                disable=not self.progress,
                dynamic_ncols=True,
            )
        else:
            self.bar.update(rollouts)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


class Results(dict):
    """Per-rollout arrays (axis 0 = rollout, in design order); ``.manifest`` and ``.timings`` hold the rest."""

    manifest: dict
    timings: dict

    def to_dataframe(self):
        """The results as a pandas DataFrame, one row per rollout, units in ``.attrs["units"]`` (study/table.py)."""
        from .table import to_dataframe

        return to_dataframe(self, getattr(self, "manifest", None))


def load_results(out_dir) -> Results:
    """Reload a ``pushvs run`` directory: a dict of numpy arrays, one entry per rollout along axis 0.

    Entries: the swept axes by key (``"object.mu_c"``), ``case``, ``row`` and
    every Summary field (``converged``, ``failure``, ``t_converge``, ...).
    ``.manifest`` is the provenance (config, versions, devices);
    ``.timings`` the wall time per chunk.

    Every chunk is verified (``check_chunk``: it reads whole, its checksum,
    the manifest's config hash, its rows); chunks of the old format, without
    a checksum and config hash, are unverified and accepted (their rows are
    still checked).

    Raises:
        FileNotFoundError: naming the directory if it holds no run.
        ManifestCorrupt: the manifest or design file is damaged (one line, naming it).
        ChunkCorrupt: a chunk fails its checks (one line naming the file and what is wrong).
        ValueError: chunks are missing (an unfinished run).
        In each case running the same command again completes or repairs the run.
    """
    out = Path(out_dir)
    man_path = out / MANIFEST
    if not man_path.exists():
        raise FileNotFoundError(f"{out}: no {MANIFEST} (not a pushvs run directory)")
    manifest = _read_json(man_path, MANIFEST_KEYS)
    design_path = out / "design.npz"
    try:
        with np.load(design_path) as z:
            d = {f: z[f] for f in ("values", "case", "axes")}
    except Exception as e:
        raise ManifestCorrupt(
            f"{design_path}: damaged ({type(e).__name__}: {e}); run the same `pushvs run` command again to rewrite it"
        ) from None
    n_chunks, size, n = int(manifest["n_chunks"]), int(manifest["chunk"]), int(manifest["n_rollouts"])
    missing = [k for k in range(n_chunks) if not chunk_path(out / CHUNKS, k).exists()]
    if missing:
        raise ValueError(
            f"{out}: {len(missing)} of {n_chunks} chunks missing (first: {missing[0]}); "
            "run the same command again to finish the run"
        )
    parts, walls, comp, peaks, bad = [], [], 0.0, [], []
    for k in range(n_chunks):
        path = chunk_path(out / CHUNKS, k)
        z, problem = check_chunk(path, _chunk_rows(k, size, n), str(manifest["config_hash"]))
        if problem or z is None:
            bad.append(f"{path}: {problem}")
            continue
        parts.append({f: z[f] for f in z if not f.startswith("_")})
        walls.append(float(z["_wall_s"]))
        comp += float(z["_compile_s"]) if "_compile_s" in z else 0.0
        peaks.append(int(z["_peak_bytes"]) if "_peak_bytes" in z else -1)
    if bad:
        more = f" (and {len(bad) - 1} more bad chunks)" if len(bad) > 1 else ""
        raise ChunkCorrupt(f"{bad[0]}{more}; run the same `pushvs run` command again to recompute it")
    res = Results({f: np.concatenate([p[f] for p in parts]) for f in parts[0]})
    for j, key in enumerate([str(a) for a in d["axes"]]):
        res[key] = d["values"][:, j]
    res["case"] = d["case"]
    res.manifest = manifest
    res.timings = {
        "chunk_wall_s": np.asarray(walls),
        "total_wall_s": float(np.sum(walls)),
        "compile_s": comp,
        "peak_device_bytes": (max(peaks) if peaks and max(peaks) >= 0 else None),
    }
    return res


def run_study(
    cfg: Config,
    out_dir,
    *,
    file: str = "<config>",
    restart: bool = False,
    progress: bool = True,
    max_chunks: int | None = None,
    devices=None,
    log=print,
    stall_factor: float | None = STALL_FACTOR,
    stall_min_s: float = STALL_MIN_S,
    only: Sequence[str] | None = None,
) -> Path:
    """``run_sweep`` for a config with or without ``[sweep.variants]``; returns the directory.

    Without variants the run is ``out_dir`` itself.  With variants each is a
    run in ``out_dir/NAME`` and ``out_dir/study.json`` lists them; every
    variant's config is built (and validated) before the first rollout.
    ``only``: run these variants alone (``pushvs run --variant``; the study is
    the whole config's, so runs of other variants into the same directory,
    one after the other or side by side, complete it).  A name the config
    does not have is a ``ConfigError`` naming it, before any work.
    """
    out = Path(out_dir)
    check_writable(out)
    variants = variant_configs(cfg, file)
    if only is not None:
        names = [n for n, _ in variants]
        unknown = [n for n in only if n not in names]
        if unknown:
            have = ", ".join(str(n) for n in names) if names != [None] else "none (the config has no [sweep.variants])"
            raise ConfigError(file, "sweep.variants", f"no variant named {', '.join(map(repr, unknown))} (the config's: {have})")
    if variants[0][0] is None:
        return run_sweep(
            cfg,
            out,
            restart=restart,
            progress=progress,
            max_chunks=max_chunks,
            devices=devices,
            log=log,
            stall_factor=stall_factor,
            stall_min_s=stall_min_s,
        )
    if (out / MANIFEST).exists() and not restart:
        raise RunDirConflict(f"{out} holds a single run, this config has variants; use another --out or --restart")
    study = out / STUDY
    doc = {
        "config_hash": config_hash(cfg),
        "config": config_to_dict(cfg),
        "variants": [n for n, _ in variants],
        "figures": cfg.sweep.figures,
    }
    if study.exists() and not restart:
        old = _read_json(study)
        if old.get("config_hash") != doc["config_hash"]:
            raise RunDirConflict(
                f"{out} holds a study of a different config (hash {old.get('config_hash', '?')[:12]}, "
                f"this one {doc['config_hash'][:12]}); use another --out or --restart to start over"
            )
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(study, doc)
    for i, (name, vcfg) in enumerate(variants):
        if only is not None and name not in only:
            continue
        log(f"variant {i + 1}/{len(variants)}: {name}")
        run_sweep(
            vcfg,
            out / str(name),
            restart=restart,
            progress=progress,
            max_chunks=max_chunks,
            devices=devices,
            log=log,
            stall_factor=stall_factor,
            stall_min_s=stall_min_s,
        )
    return out


def load_study(out_dir, partial: bool = False, log=print) -> dict:
    """{variant name: Results} of a ``run_study`` directory ({None: Results} for a single run).

    partial: a study some of whose variants have not run (``pushvs run --variant``): the finished ones, the
    others named through ``log`` (FileNotFoundError when none has finished).
    """
    out = Path(out_dir)
    if not (out / STUDY).exists():
        return {None: load_results(out)}
    names = _read_json(out / STUDY, ("variants",))["variants"]
    if not partial:
        return {name: load_results(out / name) for name in names}
    studies, missing = {}, []
    for name in names:
        try:
            studies[name] = load_results(out / name)
        except (FileNotFoundError, ValueError) as e:
            missing.append(f"{name} ({e})")
    if not studies:
        raise FileNotFoundError(f"{out}: no variant of the study has finished ({'; '.join(missing)})")
    if missing:
        log(f"partial study: {len(studies)} of {len(names)} variants loaded; not finished: {'; '.join(missing)}")
    return studies
