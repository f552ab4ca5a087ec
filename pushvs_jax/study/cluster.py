"""Several processes, one sweep: ``jax.distributed`` for ``pushvs run`` (docs/distributed.md).

``resolve_spec`` finds the process group of this process: from the flags
(``--coordinator HOST:PORT --num-processes N --process-id I``), else from the
environment (``PUSHVS_COORDINATOR``, ``PUSHVS_NUM_PROCESSES``,
``PUSHVS_PROCESS_ID``), else from SLURM (``SLURM_NTASKS`` > 1 and
``SLURM_PROCID``; the coordinator is then left to ``jax.distributed``'s own
SLURM detection: the first node of ``SLURM_STEP_NODELIST``, a port derived from
``SLURM_JOB_ID``).  None: one process, today's behaviour exactly.

``start`` initialises ``jax.distributed`` (before any JAX computation), with
CPU collectives through gloo and JAX's recoverable mode, so that a process
that dies does not take the others down: they finish their chunks and the
run reports what is missing.  ``Group`` is what the sweep driver uses of the
coordinator's key-value store: process 0's plan of the run (config hash and
the chunks to compute) handed to the others, a shared counter from which
every process takes its next chunk, and the end of the run (each process says
it is done; process 0 waits for every process that is still alive).
"""

from __future__ import annotations

import json
import os
import socket
import time
from collections.abc import Mapping
from typing import NamedTuple

import jax

__all__ = [
    "ENV_COORDINATOR",
    "ENV_NUM_PROCESSES",
    "ENV_PROCESS_ID",
    "ClusterError",
    "CoordinatorUnavailable",
    "DistributedSpec",
    "Group",
    "Plan",
    "ProcessesLost",
    "leave",
    "resolve_spec",
    "start",
]

ENV_COORDINATOR = "PUSHVS_COORDINATOR"
ENV_NUM_PROCESSES = "PUSHVS_NUM_PROCESSES"
ENV_PROCESS_ID = "PUSHVS_PROCESS_ID"
COORDINATOR_TIMEOUT_S = 300  # how long a process waits for the coordinator and for every process to join
HEARTBEAT_TIMEOUT_S = 100  # a process silent this long counts as dead (jax.distributed's default)
PLAN_WAIT_S = 3600  # how long the others wait for process 0 to check the chunks on disk (a resume reads them all)


class ClusterError(ValueError):
    """A process group that cannot be formed as given (a bad flag or environment variable, a config mismatch)."""


class CoordinatorUnavailable(ClusterError):
    """The coordinator did not answer, or not every process joined, within the timeout."""


class ProcessesLost(RuntimeError):
    """Processes of the group stopped before finishing their chunks; the finished chunks are on disk."""


class DistributedSpec(NamedTuple):
    """This process's place in a group: coordinator ``HOST:PORT`` (None: from SLURM), size, rank, and where from."""

    coordinator: str | None
    num_processes: int
    process_id: int
    source: str  # "flags", "environment" or "SLURM"


def _int(text, what: str) -> int:
    try:
        return int(str(text).strip())
    except ValueError:
        raise ClusterError(f"{what}={text!r}: not an integer") from None


def _check(spec: DistributedSpec, names: tuple[str, str, str]) -> DistributedSpec:
    coord, n_name, id_name = names
    if spec.num_processes < 1:
        raise ClusterError(f"{n_name}={spec.num_processes}: the number of processes must be at least 1")
    if not 0 <= spec.process_id < spec.num_processes:
        raise ClusterError(
            f"{id_name}={spec.process_id} is out of range for {n_name}={spec.num_processes} "
            f"(process ids run from 0 to {spec.num_processes - 1})"
        )
    if spec.coordinator is not None:
        host, _, port = spec.coordinator.rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise ClusterError(f"{coord}={spec.coordinator!r}: give the coordinator as HOST:PORT (e.g. node01:12345)")
    return spec


def resolve_spec(
    coordinator: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
    env: Mapping[str, str] | None = None,
) -> DistributedSpec | None:
    """The process group from the flags, else the environment, else SLURM; None for a single process.

    Raises ``ClusterError`` (naming the flag or variable) for an incomplete or
    impossible group: a process id out of range, a malformed coordinator.
    """
    env = os.environ if env is None else env
    flags = (coordinator, num_processes, process_id)
    if any(f is not None for f in flags):
        if num_processes is None or process_id is None or (coordinator is None and num_processes > 1):
            raise ClusterError("--coordinator, --num-processes and --process-id go together: give all three")
        names = ("--coordinator", "--num-processes", "--process-id")
        spec = _check(DistributedSpec(coordinator, num_processes, process_id, "flags"), names)
    elif any(k in env for k in (ENV_COORDINATOR, ENV_NUM_PROCESSES, ENV_PROCESS_ID)):
        missing = [k for k in (ENV_COORDINATOR, ENV_NUM_PROCESSES, ENV_PROCESS_ID) if k not in env]
        if missing:
            raise ClusterError(
                f"{', '.join(missing)} not set: {ENV_COORDINATOR}, {ENV_NUM_PROCESSES} and {ENV_PROCESS_ID} go together"
            )
        n, i = _int(env[ENV_NUM_PROCESSES], ENV_NUM_PROCESSES), _int(env[ENV_PROCESS_ID], ENV_PROCESS_ID)
        names = (ENV_COORDINATOR, ENV_NUM_PROCESSES, ENV_PROCESS_ID)
        spec = _check(DistributedSpec(env[ENV_COORDINATOR], n, i, "environment"), names)
    elif _int(env.get("SLURM_NTASKS", "1"), "SLURM_NTASKS") > 1 and "SLURM_PROCID" in env:
        n, i = _int(env["SLURM_NTASKS"], "SLURM_NTASKS"), _int(env["SLURM_PROCID"], "SLURM_PROCID")
        spec = _check(DistributedSpec(None, n, i, "SLURM"), ("coordinator", "SLURM_NTASKS", "SLURM_PROCID"))
    else:
        return None
    return spec if spec.num_processes > 1 else None


def start(spec: DistributedSpec, timeout_s: float = COORDINATOR_TIMEOUT_S, heartbeat_s: float = HEARTBEAT_TIMEOUT_S) -> float:
    """Initialise ``jax.distributed`` for ``spec``; returns the seconds it took (every process has joined then).

    Must run before any JAX computation.  ``CoordinatorUnavailable`` names the
    coordinator when it does not answer, or the group does not fill, within
    ``timeout_s``.
    """
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.config.update("jax_enable_recoverability", True)  # a dead process does not abort the others
    t0 = time.perf_counter()
    where = spec.coordinator or "the coordinator of the SLURM job"
    if spec.coordinator is not None and spec.process_id != 0:
        _wait_for_coordinator(spec, timeout_s)  # JAX aborts the process (no exception) when it cannot connect
    try:
        jax.distributed.initialize(
            spec.coordinator,
            spec.num_processes,
            spec.process_id,
            initialization_timeout=max(1, int(timeout_s)),
            heartbeat_timeout_seconds=max(1, int(heartbeat_s)),
        )
        jax.devices()  # the global device list: every process has joined
    except Exception as e:  # jax raises XlaRuntimeError (DEADLINE_EXCEEDED, UNAVAILABLE) or RuntimeError
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise CoordinatorUnavailable(
            f"process {spec.process_id} of {spec.num_processes}: {where} did not answer, or not every process "
            f"joined, within {timeout_s:g} s ({first}); start all {spec.num_processes} processes with the same "
            f"coordinator address (it is process 0's host), or raise --coordinator-timeout-s"
        ) from None
    return time.perf_counter() - t0


def _wait_for_coordinator(spec: DistributedSpec, timeout_s: float) -> None:
    """Return once the coordinator's port accepts a connection; ``CoordinatorUnavailable`` after ``timeout_s``."""
    assert spec.coordinator is not None
    host, _, port = spec.coordinator.rpartition(":")
    end = time.monotonic() + timeout_s
    while True:
        try:
            with socket.create_connection((host.strip("[]"), int(port)), timeout=min(5.0, timeout_s)):
                return
        except OSError as e:
            if time.monotonic() > end:
                raise CoordinatorUnavailable(
                    f"process {spec.process_id} of {spec.num_processes}: the coordinator {spec.coordinator} did not "
                    f"answer within {timeout_s:g} s ({e.strerror or e}); start process 0 there (it hosts the "
                    "coordinator), check the address, or raise --coordinator-timeout-s"
                ) from None
            time.sleep(0.2)


def _client():
    from jax._src import distributed  # the client of jax.distributed: its key-value store and liveness

    client = distributed.global_state.client
    if client is None:
        raise ClusterError("jax.distributed is not initialised (start the run through pushvs run --coordinator ...)")
    return client


class Plan(NamedTuple):
    """What process 0 hands every process at the start of a run: the config hash and the chunks to compute."""

    config_hash: str
    todo: list[int]


class Group:
    """One ``run_sweep`` call of a process group, keyed ``pushvs/<serial>/...`` in the coordinator's store.

    Every process of the group makes the same sequence of ``run_sweep`` calls
    (the variants of a study, in order), so the serial names the same run in
    each.
    """

    serial = 0

    def __init__(self, timeout_s: float = COORDINATOR_TIMEOUT_S) -> None:
        Group.serial += 1
        self.prefix = f"pushvs/{Group.serial}"
        self.client = _client()
        self.n, self.rank = jax.process_count(), jax.process_index()
        self.timeout_ms = int(timeout_s * 1000)

    def publish(self, plan: Plan) -> None:
        """Process 0: the plan of this run, once the run directory is ready."""
        self.client.key_value_set(f"{self.prefix}/plan", json.dumps(plan._asdict()))

    def plan(self, config_hash: str, wait_s: float | None = None) -> Plan:
        """The plan process 0 published (waiting for it); ``ClusterError`` if its config differs from this one."""
        wait_ms = int(PLAN_WAIT_S * 1000 if wait_s is None else wait_s * 1000)
        try:
            doc = json.loads(self.client.blocking_key_value_get(f"{self.prefix}/plan", wait_ms))
        except Exception as e:
            raise CoordinatorUnavailable(
                f"process {self.rank}: process 0 published no plan of the run within {wait_ms / 1000:g} s ({e})"
            ) from None
        plan = Plan(str(doc["config_hash"]), [int(k) for k in doc["todo"]])
        if plan.config_hash != config_hash:
            raise ClusterError(
                f"process {self.rank}: its config (hash {config_hash[:12]}) differs from process 0's "
                f"(hash {plan.config_hash[:12]}): start every process with the same CONFIG, --set and --full"
            )
        return plan

    def take(self) -> int:
        """The next index into the plan's chunk list (0, 1, 2, ... over all processes, each index once)."""
        return int(self.client.key_value_increment(f"{self.prefix}/next", 1)) - 1

    def finish(self, computed: int) -> list[int]:
        """Say this process is done and wait for every other live process to say so; the processes lost.

        ``get_live_nodes`` returns once every process still alive has called
        it (a dead one drops out after the heartbeat timeout); a process that
        did not say it was done before that stopped early.
        """
        self.client.key_value_set(f"{self.prefix}/done/{self.rank}", str(computed))
        self.client.get_live_nodes(list(range(self.n)))
        done = {int(k.rsplit("/", 1)[1]) for k, _ in self.client.key_value_dir_get(f"{self.prefix}/done/")}
        return [i for i in range(self.n) if i not in done]


def leave(rank: int) -> None:
    """Leave the group in order: the others disconnect first, process 0 (the coordinator) waits for them.

    A process whose coordinator went away first would be aborted by JAX on
    its way out; this keeps every exit clean.
    """
    if rank != 0:
        jax.distributed.shutdown()
        return
    client = _client()
    client.get_live_nodes(list(range(jax.process_count())))  # returns once every other process has disconnected
    jax.distributed.shutdown()
