"""Writing results: every file of a run is written whole or not at all, and a Ctrl-C waits for it.

Each writer writes a temporary file beside the target, flushes it to disk and
renames it into place, inside ``runtime.protected_write`` (a first Ctrl-C
waits for the write; a second ends the process, which still leaves no broken
file: only a ``.tmp``, which the next run removes).  ``versions()`` is the
provenance recorded in every manifest.
"""

from __future__ import annotations

import json
import os
import platform
from pathlib import Path
from typing import Callable

import jax
import numpy as np

from .. import __version__
from ..runtime import protected_write

__all__ = ["write_atomic", "write_npz_atomic", "write_json_atomic", "versions"]


def write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    """``write(tmp)`` then rename ``tmp`` to ``path`` (``tmp`` = ``path`` + ".tmp")."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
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
    write_atomic(path, lambda tmp: Path(tmp).write_text(json.dumps(doc, indent=2)))


def versions() -> dict:
    """The versions of the package and of what it runs on (recorded in manifests)."""
    out = {"pushvs_jax": __version__, "jax": jax.__version__, "numpy": np.__version__, "python": platform.python_version()}
    try:
        import jaxlib

        out["jaxlib"] = jaxlib.__version__
    except Exception:  # pragma: no cover
        pass
    try:
        import mujoco

        out["mujoco"] = mujoco.__version__
    except Exception:  # pragma: no cover
        pass
    return out
