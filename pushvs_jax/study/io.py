"""Writing results: every file of a run is written whole or not at all, and a Ctrl-C waits for it.

Each writer writes a temporary file beside the target, flushes it to disk and
renames it into place, inside ``runtime.protected_write`` (a first Ctrl-C
waits for the write; a second ends the process, which still leaves no broken
file: only a ``.tmp``, which the next run removes).  ``versions()`` is the
provenance recorded in every manifest, ``peak_device_bytes()`` the device
memory a run records beside its timings.

``arrays_digest()`` is the checksum a chunk carries of its own contents, and
``claim()`` / ``release()`` the claim files by which two runs into one
directory share its chunks instead of both computing every one.
"""

from __future__ import annotations

import fcntl
import hashlib
import itertools
import json
import os
import platform
import socket
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import NamedTuple

import jax
import jaxlib
import numpy as np

from .._version import __version__
from ..runtime import protected_write

__all__ = [
    "ProgramMemory",
    "arrays_digest",
    "claim",
    "claim_owner",
    "peak_device_bytes",
    "program_memory",
    "release",
    "versions",
    "write_atomic",
    "write_json_atomic",
    "write_npz_atomic",
]


_WRITES = itertools.count()


def write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    """``write(tmp)`` then rename ``tmp`` to ``path``.

    ``tmp`` is ``path`` + ".PID.N.tmp", one name per write: two runs writing the same file side by side (the
    study.json of ``pushvs run --variant`` processes into one directory) each rename their own whole file, the
    last one winning; with one shared name the first rename took the other's file from under it.
    """
    path = Path(path)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.{next(_WRITES)}.tmp")
    with protected_write():
        write(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)


def write_npz_atomic(path: Path, arrays: dict, *, compressed: bool = False) -> None:
    """``arrays`` as an .npz file at ``path``, atomically."""
    save = np.savez_compressed if compressed else np.savez

    def write(tmp):
        with open(tmp, "wb") as f:
            save(f, **arrays)

    write_atomic(path, write)


def write_json_atomic(path: Path, doc: dict) -> None:
    """``doc`` as indented JSON at ``path``, atomically."""

    def write(tmp: Path) -> None:
        Path(tmp).write_text(json.dumps(doc, indent=2))

    write_atomic(path, write)


def versions() -> dict:
    """The versions of the package and of what it runs on (recorded in manifests)."""
    out = {
        "pushvs_jax": __version__,
        "jax": jax.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "jaxlib": jaxlib.__version__,
    }
    try:
        import mujoco  # here, not at the top: importing the package (and `pushvs --help`) need not load MuJoCo

        out["mujoco"] = mujoco.__version__
    except Exception:  # pragma: no cover
        pass
    return out


class ProgramMemory(NamedTuple):
    """A compiled program's device memory by XLA's own accounting (bytes)."""

    arguments: int
    outputs: int
    temporaries: int
    aliased: int  # outputs that reuse an argument's buffer (donated), counted in both above

    @property
    def beyond_arguments(self) -> int:
        """What a call adds beyond its (resident) arguments: outputs and temporaries, less the aliased."""
        return self.outputs + self.temporaries - self.aliased

    @property
    def total(self) -> int:
        """Arguments, outputs and temporaries, less the aliased."""
        return self.arguments + self.beyond_arguments


def program_memory(compiled) -> ProgramMemory | None:
    """``compiled.memory_analysis()`` as a ProgramMemory; None where the backend has no memory analysis."""
    try:
        m = compiled.memory_analysis()
        return ProgramMemory(
            int(m.argument_size_in_bytes), int(m.output_size_in_bytes), int(m.temp_size_in_bytes), int(m.alias_size_in_bytes)
        )
    except Exception:  # pragma: no cover - backend without a memory analysis
        return None


def peak_device_bytes(devices: Iterable) -> int:
    """The largest peak memory in use over the devices so far (bytes); -1 where the backend reports none (CPU).

    Args:
        devices: JAX devices (e.g. ``jax.devices()``).

    Returns:
        The device's high-water mark of this process (it never decreases), or -1.
    """
    best = -1
    for d in devices:
        try:
            stats = d.memory_stats() or {}
        except Exception:  # pragma: no cover - backend without memory stats
            stats = {}
        best = max(best, int(stats.get("peak_bytes_in_use", -1)))
    return best


def arrays_digest(arrays: dict) -> str:
    """The sha256 (hex) of named arrays: every name, dtype, shape and byte, in name order.

    A chunk stores it as its ``_sha256`` entry, computed over every other entry:
    a changed byte anywhere in the data makes it differ.
    """
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(np.asarray(arrays[name]))
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True


def claim_owner(path: Path) -> dict | None:
    """The owner ``{"pid", "host"}`` of the live claim at ``path``, or None if there is none or it is stale.

    A claim is stale when it names this host and a process that no longer
    runs (or the file is unreadable: a claim cut off while written).  A claim
    of another host is taken as live: its process cannot be checked from here.
    """
    try:
        doc = json.loads(Path(path).read_text())
        pid, host = int(doc["pid"]), str(doc["host"])
    except FileNotFoundError:
        return None
    except Exception:
        return None  # a damaged claim file
    if host == socket.gethostname() and (pid == os.getpid() or not _pid_alive(pid)):
        return None  # this process's own claim (left by an earlier call) or a dead process's
    return {"pid": pid, "host": host}


def claim(path: Path, lock: Path, tag: dict | None = None) -> dict | None:
    """Claim the work of ``path`` (a claim file) for this process; None on success, else the live owner.

    Claims are made under an exclusive ``flock`` of the file ``lock`` (one
    per directory of claims), so two processes never both take one (a stale
    claim included); the claim file holds this process's pid and host, and
    ``tag`` (e.g. its process id in a group) for whoever reads it.
    """
    path = Path(path)
    with open(lock, "a") as f:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX)
        try:
            owner = claim_owner(path)
            if owner is not None:
                return owner
            tmp = path.with_name(path.name + f".{os.getpid()}.tmp")
            tmp.write_text(json.dumps({"pid": os.getpid(), "host": socket.gethostname(), **(tag or {})}))
            os.replace(tmp, path)
            return None
        finally:
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)


def release(path: Path) -> None:
    """Remove this process's claim at ``path`` (nothing if it is gone or another's)."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
        if int(doc["pid"]) == os.getpid() and doc["host"] == socket.gethostname():
            path.unlink()
    except Exception:
        pass
