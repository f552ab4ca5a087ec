"""The batch driver: design, chunked and resumable runs, the sharded path, the CLI."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from pushvs_jax import load_results
from pushvs_jax.cli import main
from pushvs_jax.study.config import ConfigError, loads_config
from pushvs_jax.study.sweep import RunDirConflict, design, run_sweep

# float64, which the sharded test needs (see there): every run of the module is then one rollout program.
SWEEP = """
[run]
horizon_s = 4.0
dtype = "float64"
[sweep]
seed = 3
samples = 2
chunk = 4
[sweep.axes]
"gains.k_alpha" = [0.5, 0.8]
"object.mu_c" = { uniform = [0.4, 0.9] }
"camera.noise_px" = { normal = [0.1, 0.02] }
[[cases]]
start = [4.0, -6.0, -50.0]
[[cases]]
start = [-3.0, -8.0, 40.0]
"""
N = 2 * 2 * 2  # cases x k_alpha x samples

# The tests that run SWEEP's rollout program share a worker (pytest --dist loadgroup): it is compiled once.
SWEEP_GROUP = pytest.mark.xdist_group("sweep")


def test_design_order_and_draws():
    cfg = loads_config(SWEEP)
    keys, values, case = design(cfg)
    assert keys == ["gains.k_alpha", "camera.noise_px", "object.mu_c"]
    assert values.shape == (N, 3) and case.tolist() == [0, 0, 0, 0, 1, 1, 1, 1]
    assert values[:, 0].tolist() == [0.5, 0.5, 0.8, 0.8] * 2
    assert np.all((values[:, 2] >= 0.4) & (values[:, 2] <= 0.9)) and len(set(values[:, 2])) == N
    k2, v2, _ = design(loads_config(SWEEP))
    np.testing.assert_array_equal(values, v2)  # reproducible from the seed
    _, v3, _ = design(loads_config(SWEEP.replace("seed = 3", "seed = 4")))
    assert not np.array_equal(values[:, 2], v3[:, 2])


@pytest.mark.parametrize("bad, key", [
    ('"run.horizon_s" = [1, 2]', "sweep.axes"),
    ('"object.mu_c" = { uniform = [0.9, 0.4] }', "sweep.axes"),
    ('"object.mu_c" = { linspace = [0, 1] }', "sweep.axes"),
    ('"object.mu_c" = { gauss = [0, 1] }', "sweep.axes"),
])
def test_bad_axes_are_refused(bad, key):
    text = SWEEP.split("[sweep.axes]")[0] + "[sweep.axes]\n" + bad + "\n"
    with pytest.raises(ConfigError) as e:
        loads_config(text)
    assert e.value.key.startswith(key)


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("full")
    run_sweep(loads_config(SWEEP), out, progress=False, log=lambda *a: None)
    return out


@SWEEP_GROUP
def test_results_reload(full_run):
    res = load_results(full_run)
    assert len(res["converged"]) == N and res["row"].tolist() == list(range(N))
    assert res["gains.k_alpha"].shape == (N,) and res["case"].shape == (N,)
    assert res.manifest["n_rollouts"] == N and "jax" in res.manifest["versions"]
    assert res.timings["chunk_wall_s"].shape == (2,)
    assert not any(k.startswith("_") for k in res)


@SWEEP_GROUP
def test_resume_gives_the_uninterrupted_result(full_run, tmp_path):
    cfg = loads_config(SWEEP)
    run_sweep(cfg, tmp_path, progress=False, max_chunks=1, log=lambda *a: None)  # "killed" after one chunk
    assert sorted(p.name for p in (tmp_path / "chunks").iterdir()) == ["chunk_00000.npz"]
    (tmp_path / "chunks" / "chunk_00001.npz.tmp").write_bytes(b"half-written")  # a chunk cut off mid-write
    with pytest.raises(ValueError, match="chunks missing"):
        load_results(tmp_path)
    first = np.load(tmp_path / "chunks" / "chunk_00000.npz")["t_failure"].copy()
    run_sweep(cfg, tmp_path, progress=False, log=lambda *a: None)
    assert sorted(p.name for p in (tmp_path / "chunks").iterdir()) == ["chunk_00000.npz", "chunk_00001.npz"]
    a, b = load_results(full_run), load_results(tmp_path)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    np.testing.assert_array_equal(np.load(tmp_path / "chunks" / "chunk_00000.npz")["t_failure"], first)  # not redone


@SWEEP_GROUP
def test_restart_starts_over_with_the_same_config(full_run, tmp_path):
    """--restart discards the results in --out even when the config is unchanged (it kept them before)."""
    cfg = loads_config(SWEEP)
    run_sweep(cfg, tmp_path, progress=False, max_chunks=1, log=lambda *a: None)
    chunk0 = tmp_path / "chunks" / "chunk_00000.npz"
    before = chunk0.stat().st_mtime_ns
    lines = []
    run_sweep(cfg, tmp_path, progress=False, restart=True, log=lines.append)
    assert chunk0.stat().st_mtime_ns != before, "chunk 0 was kept"
    assert any("0 chunks already done" in line for line in lines), lines


@SWEEP_GROUP
def test_changed_config_is_refused(full_run, tmp_path):
    run_sweep(loads_config(SWEEP), tmp_path, progress=False, max_chunks=1, log=lambda *a: None)
    with pytest.raises(RunDirConflict, match="different config"):
        run_sweep(loads_config(SWEEP.replace("seed = 3", "seed = 5")), tmp_path, progress=False, log=lambda *a: None)
    cfg_file = tmp_path / "s.toml"
    cfg_file.write_text(SWEEP.replace("seed = 3", "seed = 5"))
    assert main(["run", str(cfg_file), "--out", str(tmp_path), "--no-progress"]) == 2
    assert main(["run", str(cfg_file), "--out", str(tmp_path), "--no-progress", "--restart"]) == 0
    assert load_results(tmp_path).manifest["config"]["sweep"]["seed"] == 5


def test_cli_bad_axis_exit_2(tmp_path, capsys):
    cfg_file = tmp_path / "bad.toml"
    cfg_file.write_text('[sweep.axes]\n"run.dtype" = [1]\n')
    assert main(["run", str(cfg_file), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "sweep.axes" in err and "cannot be swept" in err
    assert not (tmp_path / "o").exists()


@SWEEP_GROUP
def test_sharded_on_4_cpu_devices_matches_one_device(tmp_path):
    """float64, so that the comparison is tight: in float32 a 2-row shard and an 8-row batch
    vectorise differently and the noisy closed loop amplifies the rounding (0.8 % seen in one
    final orientation); in float64 the same rows agree to 1e-9."""
    text = SWEEP
    one = tmp_path / "one"
    run_sweep(loads_config(text), one, progress=False, log=lambda *a: None)
    script = textwrap.dedent(f"""
        import os
        os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"
        from pushvs_jax.xla_flags import apply_cpu_compile_flags
        apply_cpu_compile_flags()  # the code generation of this process (conftest): only the sharding differs
        import jax
        jax.config.update("jax_enable_x64", True)
        assert len(jax.devices()) == 4, jax.devices()
        from pushvs_jax.study.config import loads_config
        from pushvs_jax.study.sweep import run_sweep
        run_sweep(loads_config({text!r}), {str(tmp_path / "four")!r}, progress=False)
    """)
    env = dict(os.environ)
    env.pop("XLA_FLAGS", None)
    r = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    res4, res1 = load_results(tmp_path / "four"), load_results(one)
    assert len(res4.manifest["devices"]) == 4 and len(res1.manifest["devices"]) == 1
    for k in res1:
        if res1[k].dtype.kind == "f":
            np.testing.assert_allclose(res4[k], res1[k], rtol=1e-9, atol=1e-12, err_msg=k)
        else:
            np.testing.assert_array_equal(res4[k], res1[k], err_msg=k)


@SWEEP_GROUP
def test_marker_noise_is_separate_from_feature_noise(tmp_path):
    """camera.marker_noise_px noises the robots' markers alone: with it at 0 the markers are exact
    and the run equals one with feature noise only; sweeping it changes the outcome.

    4 s, float64, chunks of 4: the run without marker noise is then SWEEP's rollout program (same settings
    and shapes), compiled once on the worker of the module's runs."""
    text = """
[run]
horizon_s = 4.0
dtype = "float64"
[camera]
noise_px = 0.0
[sweep]
chunk = 4
[sweep.axes]
"camera.marker_noise_px" = [0.0, 3.0]
[[cases]]
start = [2.0, -11.0, 0.0]
"""
    run_sweep(loads_config(text), tmp_path / "m", progress=False, log=lambda *a: None)
    r = load_results(tmp_path / "m")
    plain = tmp_path / "p"
    run_sweep(loads_config(text.replace('"camera.marker_noise_px" = [0.0, 3.0]', '"gains.k_alpha" = [0.65]')), plain,
              progress=False, log=lambda *a: None)
    p = load_results(plain)
    # marker noise 0 and feature noise 0: the noise-free rollout, to the last bit
    assert r["final_pos_err"][0] == p["final_pos_err"][0] and r["max_drift"][0] == p["max_drift"][0]
    # 3 px on the markers (0.2 m apart) alone makes the robots' headings, hence the contacts' drift, differ
    assert r["max_drift"][1] != r["max_drift"][0]
    assert r["final_ori_err"][1] != r["final_ori_err"][0]
