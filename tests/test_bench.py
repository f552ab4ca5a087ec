"""pushvs bench runs at a tiny size and produces its table and file (no speed is asserted)."""

from __future__ import annotations

import json

from pushvs_jax.cli import main


def test_bench_tiny_produces_table_and_json(tmp_path, capsys):
    out = tmp_path / "bench.json"
    rc = main(["bench", "--backend", "all", "--sizes", "2", "--horizon-s", "0.2", "--repeats", "1", "--out", str(out),
               "--set", "run.dtype=float64"])  # the suite runs with x64 on (conftest)
    assert rc == 0
    text = capsys.readouterr().out
    assert "| kind | batch |" in text and "closed loop / floor time" in text and "C engine throughput" in text
    res = json.loads(out.read_text())
    kinds = [r["kind"] for r in res["rows"]]
    assert kinds == ["ideal", "mjx", "floor", "c_engine"]
    for r in res["rows"]:
        assert r["batch"] == 2 and r["run_s"] > 0 and r["rollouts_per_s"] > 0
    assert res["rows"][3]["c_engine_accuracy_m"] >= 0 and res["versions"]["mujoco"]
    assert res["device"]["platform"] == "cpu"
