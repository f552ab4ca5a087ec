"""A command's output, each line stamped with the seconds since the command started: where a run's wall time goes
between the lines it prints (start-up, compile, chunks, loading, figures, exit).

    python benchmarks/timeline.py -- pushvs run sweeps/million.toml --full --no-progress --compile-cache DIR

``pushvs`` at the head of the command is this Python's ``-m pushvs_jax.cli`` (the package it imports).  Its
standard output and error are merged in the order they were written (unbuffered); the last line is the exit
status and the time to it.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time


def command_after_dashes(description: str, argv: list[str] | None, what: str = "the command") -> list[str]:
    """The words after ``--`` on a benchmark's command line (``argv``, else ``sys.argv``); a usage error if none."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("command", nargs=argparse.REMAINDER, help=f"{what}, after --")
    words = ap.parse_args(argv).command
    cmd = words[1:] if words[:1] == ["--"] else words
    if not cmd:
        ap.error(f"no command given ({what}, after --)")
    return cmd


def main(argv: list[str] | None = None) -> int:
    cmd = command_after_dashes(__doc__.splitlines()[0], argv)
    if cmd[0] == "pushvs":
        cmd = [sys.executable, "-m", "pushvs_jax.cli", *cmd[1:]]
    t0 = time.perf_counter()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env) as p:
        assert p.stdout is not None
        for line in p.stdout:
            print(f"{time.perf_counter() - t0:8.2f}  {line.rstrip()}", flush=True)
    print(f"{time.perf_counter() - t0:8.2f}  exit status {p.returncode}", flush=True)
    return p.returncode


if __name__ == "__main__":
    sys.exit(main())
