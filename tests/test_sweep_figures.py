"""Sweep studies end to end: variants, --full, figures and summary tables, pushvs plot."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pushvs_jax import load_results, load_study
from pushvs_jax.cli import main
from pushvs_jax.study.config import dump_toml, full_size, load_config, loads_config, variant_configs
from pushvs_jax.study.sweep import design

# One worker runs the module (pytest --dist loadgroup): its module fixtures and compiled
# functions are built once instead of once per worker.
# one worker (shared sweeps); the module fixtures run whole sweeps: the heavy time limit (tests/README.md)
pytestmark = [pytest.mark.xdist_group("sweep_figures"), pytest.mark.timeout(1200)]

ROOT = Path(__file__).resolve().parents[1]
SWEEPS = sorted((ROOT / "sweeps").glob("*.toml"))


@pytest.mark.parametrize("path", SWEEPS, ids=lambda p: p.stem)
def test_every_sweep_config_loads_at_both_sizes(path):
    cfg = load_config(path)
    for _, v in variant_configs(cfg, str(path)):
        assert v.sweep.variants == ()
    n_cpu = len(design(cfg)[2])
    if path.stem == "throughput":  # the 10,000-rollout CPU benchmark, large on purpose
        assert n_cpu == 10_000
    else:
        assert 0 < n_cpu <= 1000, f"{path.name}: the CPU-sized default should stay small ({n_cpu} rollouts)"
    if cfg.sweep.full:
        assert len(design(full_size(cfg))[2]) > n_cpu
    assert loads_config(dump_toml(cfg)) == cfg


def test_variants_and_full_round_trip_and_apply():
    text = """
[sweep]
figures = "pose_region"
[sweep.axes]
"start.x" = { linspace = [-2, 2, 3] }
[sweep.variants.a]
[sweep.variants.b]
"control.choose_direction" = false
"camera.eye" = [6.0, -18.0, 11.0]
[sweep.full]
samples = 3
[sweep.full.axes]
"start.x" = { linspace = [-2, 2, 30] }
"start.y" = [-5, -4]
"""
    cfg = loads_config(text)
    assert loads_config(dump_toml(cfg)) == cfg
    (na, a), (nb, b) = variant_configs(cfg)
    assert (na, nb) == ("a", "b")
    assert a.control.choose_direction and not b.control.choose_direction
    assert b.camera.eye == (6.0, -18.0, 11.0) and a.camera.eye == cfg.camera.eye
    f = full_size(cfg)
    assert f.sweep.samples == 3
    assert dict((k, args) for k, _, args in f.sweep.axes) == {"start.x": (-2.0, 2.0, 30.0), "start.y": (-5.0, -4.0)}
    assert len(design(f)[2]) == 3 * 30 * 2 * 3  # cases x x x y x samples


@pytest.mark.parametrize("body, key, words", [
    ('[sweep.variants.a]\n"control.nope" = 1', "sweep.variants.a", "unknown key"),
    ('[sweep.variants.a]\n"control.choose_direction" = "yes"', "sweep.variants.a", "true or false"),
    ('[sweep.variants.a]\n"sweep.samples" = 2', "sweep.variants.a", "cannot change the sweep"),
    ('[sweep.variants."a/b"]', "sweep.variants", "directory name"),
    ('[sweep.full]\nsample = 2', "sweep.full", "unknown key"),
    ('[sweep.full.axes]\n"run.horizon_s" = [1]', "sweep.full", "cannot be swept"),
    ('[sweep]\nfigures = "heatmap"', "sweep.figures", "expected one of"),
])
def test_bad_study_keys_exit_2(tmp_path, capsys, body, key, words):
    f = tmp_path / "bad.toml"
    f.write_text(body + "\n")
    assert main(["run", str(f), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and key in err and words in err, err
    assert not (tmp_path / "o").exists()


def test_full_flag_needs_a_full_table(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text('[sweep.axes]\n"gains.k_alpha" = [0.5]\n')
    assert main(["run", str(f), "--full", "--out", str(tmp_path / "o")]) == 2
    assert "sweep.full" in capsys.readouterr().err


def test_plot_of_a_directory_without_results_exit_2(tmp_path, capsys):
    assert main(["plot", str(tmp_path)]) == 2
    assert "manifest.json" in capsys.readouterr().err


@pytest.fixture(scope="module")
def gains_study(tmp_path_factory):
    """The shipped gains sweep, cut to 216 rollouts and a 30 s horizon: the CPU-sized end-to-end run."""
    out = tmp_path_factory.mktemp("gains")
    axes = '{"gains.k_alpha" = {linspace = [0.2, 1.4, 6]}, "gains.k_phi" = {linspace = [0.05, 0.6, 6]}, "gains.k_rho" = [0.1, 0.3]}'
    rc = main(["run", str(ROOT / "sweeps" / "gains.toml"), "--out", str(out), "--no-progress",
               "--set", "run.horizon_s=30", "--set", f"sweep.axes={axes}"])
    assert rc == 0
    return out


def test_cpu_sized_sweep_end_to_end_writes_figures_and_table(gains_study):
    res = load_results(gains_study)
    assert len(res["converged"]) == 6 * 6 * 2 * 3
    figs = gains_study / "figures"
    for ext in ("png", "pdf"):
        p = figs / f"gains.{ext}"
        assert p.exists() and p.stat().st_size > 10_000, p
    assert (figs / "gains.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (figs / "gains.pdf").read_bytes()[:5] == b"%PDF-"
    summary = json.loads((figs / "summary.json").read_text())
    assert summary["rollouts"] == len(res["converged"]) and summary["converged"] == int(res["converged"].sum())
    rows = {r["k_rho"]: r for r in summary["rows"]}
    assert set(rows) == {0.1, 0.3}
    for kr, r in rows.items():
        m = np.isclose(res["gains.k_rho"], kr)
        assert r["success_rate"] == pytest.approx(res["converged"][m].mean())
        assert r["cells"] == 36
        # the map's success counts per cell are what the table compares with the conditions
        assert 0 <= r["cells_ok_empirical"] <= 36 and 0 <= r["cells_ok_corrected"] <= 36
    assert "| k_rho |" in (figs / "summary.md").read_text()


def test_plot_redraws_from_saved_results_only(gains_study, tmp_path, monkeypatch):
    import pushvs_jax.loop as loop
    import pushvs_jax.study.sweep as sweep

    def boom(*a, **k):
        raise AssertionError("pushvs plot must not run rollouts")

    monkeypatch.setattr(loop, "batched_rollout", boom)
    monkeypatch.setattr(sweep, "batched_rollout", boom)
    assert main(["plot", str(gains_study), "--out", str(tmp_path)]) == 0
    assert (tmp_path / "gains.pdf").exists()
    a = json.loads((tmp_path / "summary.json").read_text())
    b = json.loads((gains_study / "figures" / "summary.json").read_text())
    assert a == b
    assert main(["plot", str(gains_study), "--out", str(tmp_path / "auto"), "--kind", "auto"]) == 0
    assert (tmp_path / "auto" / "success.png").exists()


def test_study_with_variants_runs_each_into_its_directory(gains_study, tmp_path):
    # A 30 s horizon and chunks of 256, as in the gains study (module fixture): the variant with (22) is then
    # that study's rollout program (same settings and shapes) and is not compiled again.
    text = """
[run]
horizon_s = 30.0
[sweep]
figures = "pose_region"
chunk = 256
[sweep.axes]
"start.x" = { linspace = [-2.0, 2.0, 3] }
"start.y" = { linspace = [-8.0, -6.0, 2] }
[sweep.variants.with_22]
[sweep.variants.without_22]
"control.choose_direction" = false
[[cases]]
start = [0.0, -6.0, 0.0]
"""
    f = tmp_path / "pose.toml"
    f.write_text(text)
    out = tmp_path / "o"
    assert main(["run", str(f), "--out", str(out), "--no-progress"]) == 0
    studies = load_study(out)
    assert list(studies) == ["with_22", "without_22"]
    for name, res in studies.items():
        assert len(res["converged"]) == 6
        assert res.manifest["config"]["control"]["choose_direction"] == (name == "with_22")
    # without (22) delta is 0; with it, the off-axis starts push off the face normal
    assert np.all(studies["without_22"]["delta"] == 0)
    assert np.any(studies["with_22"]["delta"] != 0)
    assert (out / "figures" / "pose_region.png").exists() and (out / "figures" / "pose_region.pdf").exists()
    # a second run with the same config does nothing new; a changed one is refused
    assert main(["run", str(f), "--out", str(out), "--no-progress", "--no-plots"]) == 0
    f.write_text(text.replace("horizon_s = 30.0", "horizon_s = 31.0"))
    assert main(["run", str(f), "--out", str(out), "--no-progress"]) == 2
