"""pushvs bench runs at a tiny size and produces its table and file (no speed is asserted)."""

from __future__ import annotations

import json

from pushvs_jax.cli import main
from pushvs_jax.study.config import load_config
from pushvs_jax.tools.bench import format_table, run_bench


def test_bench_cli_tiny_produces_table_and_json(tmp_path, capsys):
    out = tmp_path / "bench.json"
    rc = main(["bench", "--backend", "ideal", "--sizes", "2", "--horizon-s", "0.2", "--repeats", "1", "--out", str(out),
               "--set", "run.dtype=float64"])  # the suite runs with x64 on (conftest)
    assert rc == 0
    r = capsys.readouterr()
    text = r.out
    assert "| kind | batch |" in text and "| ideal | 2 |" in text and f"written: {out}" in text
    # the progress lines are diagnostics, on stderr through the module's logger (pushvs -q silences them)
    assert "bench: ideal closed loop, batch 2, horizon 0.2 s" in r.err and "bench:" not in text, r
    res = json.loads(out.read_text())
    (row,) = res["rows"]
    assert row["kind"] == "ideal" and row["batch"] == 2 and row["run_s"] > 0 and row["rollouts_per_s"] > 0
    assert res["device"]["platform"] == "cpu" and res["versions"]["jax"]
    rc = main(["-q", "bench", "--backend", "ideal", "--sizes", "2", "--horizon-s", "0.2", "--repeats", "1", "--out",
               str(out), "--set", "run.dtype=float64"])
    assert rc == 0
    r = capsys.readouterr()
    assert "| ideal | 2 |" in r.out and f"written: {out}" in r.out and r.err == "", r


def test_bench_floor_and_c_engine_tiny():
    """The MJX physics floor and MuJoCo's C engine (the MJX closed loop is bench_loop, as for ideal)."""
    cfg = load_config(None, ["run.dtype=float64"])
    res = run_bench(cfg, backends=(), floor=True, sizes=(2,), horizon_s=0.2, repeats=1, log=lambda m: None)
    assert [r["kind"] for r in res["rows"]] == ["floor", "c_engine"]
    for r in res["rows"]:
        assert r["batch"] == 2 and r["run_s"] > 0 and r["physics_steps_per_s"] > 0
    c = res["rows"][1]
    assert c["threads"] >= 1 and 0 <= c["c_engine_accuracy_m"] < c["c_engine_travel_m"]
    assert "C engine (batch 2" in format_table(res)


def test_profile_pieces_tiny(tmp_path):
    """The profiler's pieces at a tiny size: a trace summed by kernel, the vision stages, the linear-algebra rates."""
    import jax
    import jax.numpy as jnp
    from pushvs_jax.tools.profiling import format_profile, linalg_rates, stage_rates, trace_kernels

    f = jax.jit(lambda x: jnp.sin(x) @ x.T)
    tr = trace_kernels(f, (jnp.ones((64, 64)),), str(tmp_path / "trace"))
    assert tr["wall_s"] > 0 and tr["kernels"] and tr["kernels"][0]["total_us"] >= tr["kernels"][-1]["total_us"]
    tr.update(what="a test function", frames=1)
    cfg = load_config(None, ["run.dtype=float64"])
    stages = stage_rates(cfg, 2, 3, repeats=1)
    assert [r["stage"] for r in stages] == ["camera", "homography", "vision"]
    assert all(r["frames_per_s"] > 0 for r in stages)
    lin = linalg_rates(16, repeats=1)
    assert {r["op"] for r in lin} >= {"eigh 9x9", "unrolled Cholesky solve 8x8"}
    assert next(r for r in lin if r["op"] == "unrolled Cholesky solve 8x8")["rel_err_vs_float64"] < 1e-5
    text = format_profile({"trace": tr, "stages": stages, "linalg": lin})
    assert "| kernel |" in text and "| stage (cumulative) |" in text and "problems/s" in text
