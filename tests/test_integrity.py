"""Results that cannot be silently wrong: chunks that verify themselves, a damaged manifest in one line, two runs into
one directory that share the chunks, and an --out that is checked before any work (issue 16).

Every run here shares one compiled program (``compiled`` below): the config's shapes never change, so the tests
compile once.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import jax
import numpy as np
import pytest

from pushvs_jax import cli, load_results
from pushvs_jax.study import sweep as sweep_module
from pushvs_jax.study.config import loads_config
from pushvs_jax.study.sweep import run_sweep

SWEEP = """
[run]
horizon_s = 1.0
[sweep]
seed = 3
samples = 6
chunk = 2
[[cases]]
start = [4.0, -6.0, -50.0]
[sweep.axes]
"object.mu_c" = { uniform = [0.2, 0.8] }
"""
OTHER = SWEEP.replace("seed = 3", "seed = 4")  # another config of the same shapes: another hash, other rows' values
N_CHUNKS = 3

GROUP = pytest.mark.xdist_group("integrity")


@pytest.fixture(scope="module")
def compiled():
    """The one compiled rollout of these tests (filled by the first run)."""
    return {}


@pytest.fixture(autouse=True)
def shared_compile(compiled, monkeypatch):
    real = sweep_module.compile_rollout

    def compile_once(fn, p, settings=None):
        # shared only where it is the same program: one function, the same input shapes (a test of another
        # config or chunk size compiles its own; sharing it regardless made such a test depend on the order)
        shapes = (fn, tuple((a.shape, a.dtype) for a in jax.tree.leaves(p)))
        if compiled.get("key") not in (None, shapes):
            return real(fn, p, settings)
        if "program" not in compiled:
            compiled["program"] = real(fn, p, settings)
        compiled["key"] = shapes
        compiled["calls"] = compiled.get("calls", 0) + 1
        return compiled["program"]

    monkeypatch.setattr(sweep_module, "compile_rollout", compile_once)


@pytest.fixture(scope="module")
def true_run(tmp_path_factory, compiled):
    out = tmp_path_factory.mktemp("true")
    mp = pytest.MonkeyPatch()
    real = sweep_module.compile_rollout

    def keep(fn, p, settings=None):
        compiled["program"] = real(fn, p, settings)
        compiled["key"] = (fn, tuple((a.shape, a.dtype) for a in jax.tree.leaves(p)))
        return compiled["program"]

    mp.setattr(sweep_module, "compile_rollout", keep)
    try:
        run_sweep(loads_config(SWEEP), out, progress=False, log=lambda m: None)
    finally:
        mp.undo()
    return out


def _copy(true_run, tmp_path) -> Path:
    out = tmp_path / "run"
    shutil.copytree(true_run, out)
    return out


def _chunk(out, k) -> Path:
    return out / "chunks" / f"chunk_{k:05d}.npz"


def _assert_same(a, b):
    assert sorted(a) == sorted(b)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def _resume(out, cfg_text=SWEEP):
    lines: list[str] = []
    run_sweep(loads_config(cfg_text), out, progress=False, log=lines.append)
    return "\n".join(lines)


@GROUP
def test_a_swapped_chunk_is_named_refused_and_recomputed(true_run, tmp_path):
    """A chunk replaced by a valid copy of its neighbour was accepted (wrong rows, a wrong success rate)."""
    out = _copy(true_run, tmp_path)
    shutil.copy(_chunk(out, 0), _chunk(out, 1))
    with pytest.raises(ValueError, match=r"chunk_00001\.npz: holds rows 0\..1, not rows 2\..3") as e:
        load_results(out)
    assert "run the same `pushvs run` command again" in str(e.value) and "\n" not in str(e.value)
    log = _resume(out)
    assert "chunk_00001.npz: holds rows 0..1" in log and "recomputing it" in log
    _assert_same(load_results(out), load_results(true_run))


@GROUP
def test_a_truncated_chunk_is_named_refused_and_recomputed(true_run, tmp_path):
    out = _copy(true_run, tmp_path)
    data = _chunk(out, 2).read_bytes()
    _chunk(out, 2).write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match=r"chunk_00002\.npz: unreadable, truncated or damaged"):
        load_results(out)
    assert "chunk_00002.npz: unreadable" in _resume(out)
    _assert_same(load_results(out), load_results(true_run))


def _payload_offsets(path) -> list[int]:
    """The file offsets of the first data byte of every array in an (uncompressed) .npz file."""
    import zipfile

    raw = path.read_bytes()
    out = []
    with zipfile.ZipFile(path) as z:
        for info in z.infolist():
            start = info.header_offset + 30 + int.from_bytes(raw[info.header_offset + 26 : info.header_offset + 28], "little")
            start += int.from_bytes(raw[info.header_offset + 28 : info.header_offset + 30], "little")
            with z.open(info) as f:
                version = np.lib.format.read_magic(f)
                read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
                read(f)
                header_len = f.tell()
            out.append(start + header_len)
    return out


@GROUP
@pytest.mark.parametrize("which", [0, 7, 15, -1])
def test_a_bit_flipped_array_is_refused(true_run, tmp_path, which):
    """A flipped bit in any array's data is caught (zip CRC or the chunk's checksum) and named in one line."""
    out = _copy(true_run, tmp_path)
    offsets = _payload_offsets(_chunk(out, 1))
    data = bytearray(_chunk(out, 1).read_bytes())
    data[offsets[which]] ^= 0x10
    _chunk(out, 1).write_bytes(bytes(data))
    with pytest.raises(ValueError, match=r"chunk_00001\.npz: ") as e:
        load_results(out)
    assert "\n" not in str(e.value)


@GROUP
@pytest.mark.parametrize("where", [0.3, 0.5, 0.7, 0.9])
def test_a_bit_flipped_anywhere_never_changes_the_results_silently(true_run, tmp_path, where):
    """A flip anywhere in the file is refused, naming the chunk, unless it hit zip bookkeeping that no reader
    uses (a central-directory entry's file attributes, say), when the results are exactly the true run's."""
    out = _copy(true_run, tmp_path)
    data = bytearray(_chunk(out, 1).read_bytes())
    data[int(len(data) * where)] ^= 0x10
    _chunk(out, 1).write_bytes(bytes(data))
    try:
        res = load_results(out)
    except ValueError as e:
        assert "chunk_00001.npz: " in str(e) and "\n" not in str(e)
    else:
        _assert_same(res, load_results(true_run))


@GROUP
def test_a_bit_flipped_chunk_is_recomputed(true_run, tmp_path):
    out = _copy(true_run, tmp_path)
    data = bytearray(_chunk(out, 1).read_bytes())
    data[len(data) // 2] ^= 0x01
    _chunk(out, 1).write_bytes(bytes(data))
    assert "chunk_00001.npz: " in _resume(out)
    _assert_same(load_results(out), load_results(true_run))


@GROUP
def test_a_chunk_of_another_config_is_named_refused_and_recomputed(true_run, tmp_path):
    other = tmp_path / "other"
    run_sweep(loads_config(OTHER), other, progress=False, log=lambda m: None, max_chunks=1)
    out = _copy(true_run, tmp_path)
    shutil.copy(_chunk(other, 0), _chunk(out, 0))  # the same rows, of another config
    with pytest.raises(ValueError, match=r"chunk_00000\.npz: from another config"):
        load_results(out)
    assert "chunk_00000.npz: from another config" in _resume(out)
    _assert_same(load_results(out), load_results(true_run))


@GROUP
def test_old_format_chunks_still_load_and_are_not_recomputed(true_run, tmp_path, compiled):
    """Chunks written before they carried a config hash and a checksum: unverified, accepted."""
    out = _copy(true_run, tmp_path)
    for k in range(N_CHUNKS):
        with np.load(_chunk(out, k)) as z:
            arrays = {f: z[f] for f in z.files if f not in ("_config_hash", "_sha256")}
        with open(_chunk(out, k), "wb") as f:
            np.savez(f, **arrays)
    _assert_same(load_results(out), load_results(true_run))
    calls = compiled.get("calls", 0)
    assert "3 chunks already done" in _resume(out)
    assert compiled.get("calls", 0) == calls  # nothing recomputed


@GROUP
def test_a_damaged_manifest_is_one_line_exit_2(true_run, tmp_path, capsys):
    out = _copy(true_run, tmp_path)
    (out / "manifest.json").write_text('{"config_hash": "ab')
    with pytest.raises(ValueError, match=r"manifest\.json: damaged \(not valid JSON"):
        load_results(out)
    assert cli.main(["plot", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "manifest.json: damaged" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err
    # a bad chunk through the command line: one line too
    (out / "manifest.json").write_text((true_run / "manifest.json").read_text())
    _chunk(out, 1).write_bytes(b"PK\x03\x04 not a chunk")
    assert cli.main(["plot", str(out)]) == 2
    err = capsys.readouterr().err
    assert "chunk_00001.npz: unreadable" in err and len(err.strip().splitlines()) == 1, err


@GROUP
def test_a_run_rewrites_a_damaged_manifest_and_keeps_the_chunks(true_run, tmp_path, compiled):
    out = _copy(true_run, tmp_path)
    (out / "manifest.json").write_text("not json at all")
    calls = compiled.get("calls", 0)
    log = _resume(out)
    assert "manifest.json: damaged" in log and "3 chunks already done" in log
    assert compiled.get("calls", 0) == calls
    _assert_same(load_results(out), load_results(true_run))


def _claim(out, k, pid):
    path = out / "chunks" / f"chunk_{k:05d}.claim"
    path.write_text(f'{{"pid": {pid}, "host": "{socket.gethostname()}"}}')
    return path


@GROUP
def test_a_chunk_claimed_by_a_live_run_is_skipped(true_run, tmp_path):
    """Two runs into one directory: the second leaves the first's chunk alone (it computed everything before)."""
    out = _copy(true_run, tmp_path)
    for k in range(N_CHUNKS):
        _chunk(out, k).unlink()
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
    try:
        _claim(out, 1, other.pid)
        lines: list[str] = []
        with pytest.raises(ValueError, match=rf"chunk_00001\.npz \(pid {other.pid} on "):
            run_sweep(loads_config(SWEEP), out, progress=False, log=lines.append, claim_wait_s=1.0)
        assert sorted(p.name for p in (out / "chunks").glob("*.npz")) == ["chunk_00000.npz", "chunk_00002.npz"]
        assert any("waiting for chunks claimed by another run: 1 (pid" in m for m in lines), lines
    finally:
        other.kill()
        other.wait()
    # its process is gone: the claim is stale, the next run takes it over
    _resume(out)
    assert not list((out / "chunks").glob("*.claim"))
    _assert_same(load_results(out), load_results(true_run))


@GROUP
def test_a_stale_claim_is_taken_over(true_run, tmp_path):
    out = _copy(true_run, tmp_path)
    _chunk(out, 2).unlink()
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    _claim(out, 2, gone.pid)
    _resume(out)
    assert not list((out / "chunks").glob("*.claim"))
    _assert_same(load_results(out), load_results(true_run))


@GROUP
def test_a_claimed_chunk_finished_by_the_other_run_is_waited_for(true_run, tmp_path):
    out = _copy(true_run, tmp_path)
    done = _chunk(out, 1).read_bytes()
    _chunk(out, 1).unlink()
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
    claim = _claim(out, 1, other.pid)

    def finish_it(m):  # the other run writes its chunk and removes its claim while this one waits
        if m.startswith("waiting for chunks"):
            _chunk(out, 1).write_bytes(done)
            claim.unlink()

    try:
        run_sweep(loads_config(SWEEP), out, progress=False, log=finish_it, claim_wait_s=30.0)
    finally:
        other.kill()
        other.wait()
    _assert_same(load_results(out), load_results(true_run))


def _cli_run(tmp_path, out, monkeypatch):
    cfg = tmp_path / "c.toml"
    cfg.write_text(SWEEP)

    def no_compile(fn, p, settings=None):
        raise AssertionError("compiled: --out was not checked before the work")

    monkeypatch.setattr(sweep_module, "compile_rollout", no_compile)
    return cli.main(["run", str(cfg), "--out", str(out), "--no-plots", "--no-progress"])


@GROUP
def test_two_writers_of_one_file_side_by_side_each_rename_their_own(tmp_path):
    """Two runs into one directory write its study.json at once (``pushvs run --variant``): a write that
    starts while another is between writing and renaming its temporary file leaves both whole.  With one
    temporary name for both, the second rename took the first writer's file and the first one failed."""
    from pushvs_jax.study.io import write_atomic, write_json_atomic

    path = tmp_path / "study.json"

    def first(tmp):
        tmp.write_text('{"writer": 1}')
        write_json_atomic(path, {"writer": 2})  # the other run's whole write, in the middle of this one

    write_atomic(path, first)
    assert path.read_text() == '{"writer": 1}'  # the last rename wins, and neither failed
    assert sorted(p.name for p in tmp_path.iterdir()) == ["study.json"]


def test_a_file_as_out_exits_2_before_any_work(tmp_path, monkeypatch, capsys):
    f = tmp_path / "results.txt"
    f.write_text("keep me")
    assert _cli_run(tmp_path, f, monkeypatch) == 2
    err = capsys.readouterr().err
    assert f"error: --out {f}: a file, not a directory" in err and len(err.strip().splitlines()) == 1, err
    assert f.read_text() == "keep me"
    assert _cli_run(tmp_path, f / "sub", monkeypatch) == 2  # under a file: not writable
    err = capsys.readouterr().err
    assert "not writable" in err and "Traceback" not in err, err


@GROUP
@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root writes into read-only directories")
def test_a_read_only_out_exits_2_before_any_work(tmp_path, monkeypatch, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        assert _cli_run(tmp_path, ro / "run", monkeypatch) == 2
        assert "not writable" in capsys.readouterr().err
    finally:
        ro.chmod(0o755)


def test_a_chunk_that_does_not_fit_is_refused_with_a_chunk_that_does(monkeypatch):
    """The compiled program's memory (XLA's estimate) against the device's free memory; nothing allocated.
    CPU devices, which report none, are held to the host's available memory, shared among them."""
    # the arguments are resident already: not part of what a call needs (10 GiB here, not 11)
    mem = SimpleNamespace(argument_size_in_bytes=1 << 30, output_size_in_bytes=6 << 30, temp_size_in_bytes=4 << 30, alias_size_in_bytes=0)
    program = SimpleNamespace(memory_analysis=lambda: mem)
    gpu = SimpleNamespace(platform="gpu", memory_stats=lambda: {"bytes_limit": 8 << 30, "bytes_in_use": 3 << 30})
    with pytest.raises(ValueError, match=r"sweep\.chunk=4096: .*10\.00 GiB .* 5\.00 GiB free: set --set sweep\.chunk=1638 "):
        sweep_module.check_chunk_memory(program, [gpu], 4096)
    roomy = SimpleNamespace(platform="gpu", memory_stats=lambda: {"bytes_limit": 80 << 30, "bytes_in_use": 0})
    sweep_module.check_chunk_memory(program, [roomy], 4096)  # fits
    cpu = SimpleNamespace(platform="cpu", memory_stats=lambda: None)
    monkeypatch.setattr(sweep_module, "host_available_bytes", lambda: 24 << 30)
    sweep_module.check_chunk_memory(program, [cpu], 4096)  # 10 GiB of 24: fits
    with pytest.raises(ValueError, match=r"the host \(shared by 4 CPU device\(s\)\) has 6\.00 GiB free"):
        sweep_module.check_chunk_memory(program, [cpu] * 4, 4096)  # 10 GiB each of 24 / 4
    monkeypatch.setattr(sweep_module, "host_available_bytes", lambda: None)
    sweep_module.check_chunk_memory(program, [cpu], 4096)  # nothing known: skipped


@GROUP
def test_progress_is_a_tqdm_bar_with_a_compile_line_and_an_estimate(true_run, tmp_path, capsys):
    out = _copy(true_run, tmp_path)
    for k in (1, 2):
        _chunk(out, k).unlink()
    lines: list[str] = []
    t0 = time.monotonic()
    run_sweep(loads_config(SWEEP), out, progress=True, log=lines.append)
    assert time.monotonic() - t0 < 300
    text = "\n".join(lines)
    assert "compiling the rollout" in text and "first chunk:" in text and "estimated" in text and "1 chunks left" in text
    err = capsys.readouterr().err
    assert "6/6" in err and "rollouts/s" in err, err  # tqdm: count, rate (and ETA while running)


def test_a_chunk_of_a_million_on_the_cpu_is_refused_before_it_allocates(tmp_path, capsys):
    """The issue's reproduction: a chunk of 10^6 on the CPU allocated ~31 GB after its compile and died with a
    traceback.  Now XLA's estimate (about 45 kB per rollout) is held to the host's memory first: exit 2, one
    line with both numbers and a chunk that fits, and nothing written (peak memory of the run: about 1.3 GB)."""
    from pushvs_jax.cli import main
    from pushvs_jax.study.sweep import host_available_bytes

    host = host_available_bytes()
    if host is None or host > 40 << 30:
        pytest.skip("needs a host with less than 40 GiB available (a million rollouts need about 42 GiB)")
    smoke = Path(__file__).resolve().parents[1] / "sweeps" / "smoke.toml"
    out = tmp_path / "big"
    rc = main(["run", str(smoke), "--set", "sweep.chunk=1000000", "--set", "run.horizon_s=2", "--out", str(out),
               "--no-plots", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "sweep.chunk=1000000" in err and "GiB" in err and "set --set sweep.chunk=" in err and "Traceback" not in err
    assert not list((out / "chunks").glob("*.npz"))
