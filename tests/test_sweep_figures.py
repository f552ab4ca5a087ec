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


def test_an_unknown_variant_exits_2_naming_it(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text('[sweep.axes]\n"gains.k_alpha" = [0.5]\n[sweep.variants.a]\n[sweep.variants.b]\n')
    assert main(["run", str(f), "--out", str(tmp_path / "o"), "--variant", "c", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "'c'" in err and "a, b" in err and not (tmp_path / "o" / "a").exists()


def test_full_flag_needs_a_full_table(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text('[sweep.axes]\n"gains.k_alpha" = [0.5]\n')
    assert main(["run", str(f), "--full", "--out", str(tmp_path / "o")]) == 2
    assert "sweep.full" in capsys.readouterr().err


def test_plot_of_a_directory_without_results_exit_2(tmp_path, capsys):
    assert main(["plot", str(tmp_path)]) == 2
    assert "manifest.json" in capsys.readouterr().err


CHUNK = 24  # rollouts per chunk of both studies below: one rollout program (settings and shapes) for the two


@pytest.fixture(scope="module")
def gains_study(tmp_path_factory):
    """The shipped gains sweep, cut to 216 rollouts and a 30 s horizon: the CPU-sized end-to-end run.

    In chunks of CHUNK (nine of 24; the results do not depend on the chunk size), the chunk size of the
    variants study below: its 6 rollouts then run padded to 24, not to the shipped 256, in the same program."""
    out = tmp_path_factory.mktemp("gains")
    axes = '{"gains.k_alpha" = {linspace = [0.2, 1.4, 6]}, "gains.k_phi" = {linspace = [0.05, 0.6, 6]}, "gains.k_rho" = [0.1, 0.3]}'
    rc = main(["run", str(ROOT / "sweeps" / "gains.toml"), "--out", str(out), "--no-progress",
               "--set", "run.horizon_s=30", "--set", f"sweep.axes={axes}", "--set", f"sweep.chunk={CHUNK}"])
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
    # A 30 s horizon and chunks of CHUNK, as in the gains study (module fixture): the variant with (22) is then
    # that study's rollout program (same settings and shapes) and is not compiled again.
    text = f"""
[run]
horizon_s = 30.0
[sweep]
figures = "pose_region"
chunk = {CHUNK}
[sweep.axes]
"start.x" = {{ linspace = [-2.0, 2.0, 3] }}
"start.y" = {{ linspace = [-8.0, -6.0, 2] }}
[sweep.variants.with_22]
[sweep.variants.without_22]
"control.choose_direction" = false
[[cases]]
start = [0.0, -6.0, 0.0]
"""
    f = tmp_path / "pose.toml"
    f.write_text(text)
    out = tmp_path / "o"
    # --variant: that variant alone (no figures: the study is not complete); then the whole study completes it
    assert main(["run", str(f), "--out", str(out), "--no-progress", "--variant", "without_22"]) == 0
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == ["without_22"]
    assert not (out / "figures").exists()
    assert main(["plot", str(out)]) == 2  # with_22 has not run: named, and --partial offered
    assert main(["plot", str(out), "--partial", "--out", str(tmp_path / "partial")]) == 0
    assert (tmp_path / "partial" / "pose_region.png").exists()
    done = {c.name: c.stat().st_mtime_ns for c in (out / "without_22" / "chunks").glob("*.npz")}
    assert done
    assert main(["run", str(f), "--out", str(out), "--no-progress"]) == 0
    assert {c.name: c.stat().st_mtime_ns for c in (out / "without_22" / "chunks").glob("*.npz")} == done  # not rerun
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


# --------------------------------------------------------------------------- figures from synthetic results
# (no rollout: the outcome classes and final-error maps of every kind, and results of the older format)

from pushvs_jax.study.config import config_from_dict, config_to_dict  # noqa: E402
from pushvs_jax.study.sweep import Results  # noqa: E402
from pushvs_jax.viz.classes import CLASS_NAMES, class_fractions, rollout_classes  # noqa: E402
from pushvs_jax.viz.sweeps import plot_results  # noqa: E402

SYNTHETIC_AXES = {
    "pose_region": '{"start.x" = {linspace = [-2, 2, 3]}, "start.y" = {linspace = [-8, -6, 2]}, "start.theta_deg" = [-30, 30]}',
    "camera": '{"camera.eye.z" = [6, 10], "camera.target.y" = [-6, -2, 0], "camera.focal_px" = [800, 1200]}',
    "friction": '{"object.mu_f" = [0.3, 0.6], "object.mu_c" = [0.2, 0.5, 0.9]}',
    "gains": '{"gains.k_alpha" = [0.4, 0.8, 1.2], "gains.k_phi" = [0.1, 0.3], "gains.k_rho" = [0.1, 0.2]}',
    "rectifier": '{"camera.noise_px" = [0.0, 0.2, 0.4], "camera.focal_px" = [800, 1600]}',
    "noise": '{"camera.noise_px" = [0.0, 0.3, 0.6]}',
    "auto": '{"gains.k_alpha" = [0.5, 0.8], "object.mu_c" = {uniform = [0.4, 0.9]}}',
}


def synthetic_results(kind, *, legacy=False, seed=0, samples=4):
    """Results of the shape ``load_results`` gives, drawn at random (every class present), and their config."""
    cfg = loads_config(f'[sweep]\nfigures = "{kind}"\nsamples = {samples}\naxes = {SYNTHETIC_AXES[kind]}\n')
    keys, values, case = design(cfg)
    n = len(case)
    rng = np.random.default_rng(seed)
    outcome = rng.choice(3, n, p=[0.5, 0.2, 0.3])
    phase = np.where(outcome == 2, rng.choice([1, 2], n), 0)
    failure = np.where(outcome == 2, rng.choice([3, 6, 8], n), 0)
    pos = np.where(outcome == 0, rng.uniform(0.001, 0.04, n), rng.uniform(0.06, 3.0, n))
    res = Results(
        converged=outcome == 0, failure=failure.astype(np.int32), final_pos_err=pos,
        final_ori_err=np.radians(np.where(outcome == 0, rng.uniform(0.05, 1.5, n), rng.uniform(2.5, 40.0, n))),
        t_converge=np.where(outcome == 0, 40.0, np.nan), t_failure=np.where(outcome == 2, 20.0, np.nan),
        delta=rng.uniform(-0.3, 0.3, n), rho0=np.full(n, 6.0), row=np.arange(n), case=case,
    )  # fmt: skip
    if not legacy:
        res.update(
            outcome=outcome.astype(np.int32), failure_phase=phase.astype(np.int32), t_stop=np.where(outcome < 2, 35.0, np.nan),
            strict_converged=(outcome == 0) & (rng.uniform(size=n) < 0.7), strict_failure=failure.astype(np.int32),
        )  # fmt: skip
    for j, k in enumerate(keys):
        res[k] = values[:, j]
    res.manifest = {"axes": keys, "config": config_to_dict(cfg)}
    return res, config_from_dict(config_to_dict(cfg), "<synthetic>")


def _check_class_data(drawn, studies):
    assert drawn["classes"], "the figures drew class maps"
    for m in drawn["classes"]:
        fr = np.asarray(m["fractions"], float)
        assert fr.shape[-1] == len(CLASS_NAMES)
        held = np.isfinite(fr).all(axis=-1)
        assert held.any()
        np.testing.assert_allclose(fr[held].sum(axis=-1), 1.0, atol=1e-12)
        assert (fr[held] >= 0).all()
    res = next(iter(studies.values()))
    total = np.bincount(rollout_classes(res), minlength=len(CLASS_NAMES))
    return total


@pytest.mark.parametrize("kind", list(SYNTHETIC_AXES))
def test_every_kind_draws_the_classes_and_the_final_errors(kind, tmp_path):
    res, cfg = synthetic_results(kind)
    studies = {None: res}
    drawn = plot_results(studies, cfg, tmp_path, log=lambda *_: None)
    _check_class_data(drawn, studies)
    names = {Path(p).stem for p in drawn["figures"]}
    main_name = {"auto": "success"}.get(kind, kind)
    assert main_name in names
    if kind != "auto":  # auto draws the classes in its own figure, as a row
        assert f"{kind}_classes" in names or f"{kind}_classes" in {m["figure"] for m in drawn["classes"]}
    if kind in ("pose_region", "friction", "gains"):
        assert f"{kind}_errors" in names
    for p in drawn["figures"]:
        assert Path(p).stat().st_size > 5_000, p
    # every row of the table has the rates of each class, which add up, and the strict grade's beside them
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["format"] == "outcome"
    assert summary["classes"]["converged"] == summary["converged"] == int(res["converged"].sum())
    assert summary["strict_converged"] == int(res["strict_converged"].sum())
    for r in summary["rows"]:
        assert r["success_rate"] + r["stopped_rate"] + r["failed_rate"] == pytest.approx(1.0)
        assert r["failed_early_rate"] + r["failed_endgame_rate"] == pytest.approx(r["failed_rate"])
        assert 0.0 <= r["strict_success_rate"] <= 1.0
    text = (tmp_path / "summary.md").read_text()
    assert "stopped outside tolerance" in text and "strict grade" in text and " stopped_rate |" in text


def test_class_map_fractions_are_each_cells_shares(tmp_path):
    res, cfg = synthetic_results("friction", samples=5)
    drawn = plot_results({None: res}, cfg, tmp_path, log=lambda *_: None)
    m = drawn["classes"][0]  # the first case's panel
    cls = rollout_classes(res)
    j, i = 1, 0  # the cell at mu_c = ys[1], mu_f = xs[0]
    idx = np.flatnonzero((res["case"] == 0) & np.isclose(res["object.mu_f"], m["xs"][i]) & np.isclose(res["object.mu_c"], m["ys"][j]))
    assert len(idx) == 5
    np.testing.assert_allclose(m["fractions"][j, i], class_fractions(cls[idx]))
    # a stopped run is its own class, not a success, even though its failure code is NONE
    stopped = res["outcome"] == 1
    assert stopped.any() and (res["failure"][stopped] == 0).all()
    assert (cls[stopped] == CLASS_NAMES.index("stopped_outside_tolerance")).all()


@pytest.mark.parametrize("kind", ["gains", "noise", "pose_region", "auto"])
def test_results_of_the_older_format_still_plot(kind, tmp_path):
    res, cfg = synthetic_results(kind, legacy=True)
    assert "outcome" not in res
    logged = []
    drawn = plot_results({None: res}, cfg, tmp_path, log=logged.append)
    total = _check_class_data(drawn, {None: res})
    # converged or failed (no phase recorded): the classes the older results can tell
    assert total[0] == res["converged"].sum() and total[-1] == (~res["converged"]).sum() and total[1:-1].sum() == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["format"] == "legacy" and "strict_converged" not in summary
    for r in summary["rows"]:
        assert r["success_rate"] + r["failed_rate"] == pytest.approx(1.0)
        assert "stopped_rate" not in r and "strict_success_rate" not in r
    assert "no `outcome` field" in (tmp_path / "summary.md").read_text()
    assert any("no `outcome` field" in line for line in logged)


def test_per_cell_reductions_equal_the_per_cell_numpy_calls():
    from pushvs_jax.viz.cells import cell_class_fractions, cell_mean, cell_median, cell_mode

    rng = np.random.default_rng(3)
    n = 400
    values = rng.normal(size=n)
    values[rng.uniform(size=n) < 0.2] = np.nan  # non-finite values are left out of the median
    values[:7] = np.inf
    keys = rng.choice([0, 3, 6, 8], n)
    cls = rng.choice(len(CLASS_NAMES), n)
    flags = rng.uniform(size=n) < 0.4
    # a 3 x 5 grid with cells of 0 (empty), 1, an even and an odd count, and one of non-finite values only
    owner = rng.integers(0, 15, n)
    owner[owner == 4] = 5
    owner[:7] = 9
    owner[(owner == 9) & np.isfinite(values)] = 10
    cells = [[np.flatnonzero(owner == j * 5 + i) for i in range(5)] for j in range(3)]
    sizes = {len(idx) for row in cells for idx in row}
    assert 0 in sizes and any(s % 2 == 0 and s > 0 for s in sizes) and any(s % 2 for s in sizes)

    def each(fn):
        return np.array([[fn(idx) if len(idx) else np.nan for idx in row] for row in cells])

    def median(idx):
        e = values[idx][np.isfinite(values[idx])]
        return np.median(e) if len(e) else np.nan

    def mode(idx):
        codes, counts = np.unique(keys[idx], return_counts=True)
        return codes[np.argmax(counts)]

    np.testing.assert_array_equal(cell_median(values, cells), each(median))
    assert np.isnan(cell_median(values, cells)[0, 4]) and np.isnan(cell_median(values, cells)[1, 4])  # empty; inf only
    np.testing.assert_array_equal(cell_mean(flags, cells), each(lambda idx: np.mean(flags[idx])))
    np.testing.assert_array_equal(cell_mode(keys, cells), each(mode))
    want = np.array([[class_fractions(cls[idx]) for idx in row] for row in cells])
    np.testing.assert_array_equal(cell_class_fractions(cls, cells), want)


@pytest.mark.parametrize("x_edges", [np.linspace(-6.0, 6.0, 121), np.geomspace(0.01, 10.0, 61)], ids=["uniform", "rectilinear"])
def test_a_fine_map_drawn_as_an_image_shows_what_the_mesh_shows(x_edges):
    """`grid_map` draws a fine grid (an image in vector files either way) with `pcolorfast`, not a mesh of its
    cells: the PNG is the mesh's, on a uniform grid and on a non-uniform one, masked cells included, but for
    the pixels on the cells' boundaries, which either may give to the cell on its side; each of those shows a
    colour that the mesh shows within one pixel of it."""
    import io

    from matplotlib.colors import LogNorm
    from matplotlib.figure import Figure
    from PIL import Image

    from pushvs_jax.viz.sweeps import grid_map

    y_edges = np.linspace(-11.0, -1.0, 51)
    rng = np.random.default_rng(1)
    values = np.ma.masked_invalid(np.where(rng.uniform(size=(50, len(x_edges) - 1)) < 0.05, np.nan, rng.lognormal(0, 2, (50, len(x_edges) - 1))))
    pictures = []
    for fine in (False, True):
        fig = Figure(figsize=(3, 2.5))
        ax = fig.add_subplot()
        grid_map(ax, x_edges, y_edges, values, fine=fine, cmap="magma_r", norm=LogNorm(1e-2, 1e2))
        ax.set_xlim(x_edges[0], x_edges[-1])
        ax.set_ylim(y_edges[0], y_edges[-1])
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=200)
        pictures.append(np.asarray(Image.open(buf).convert("RGB")).astype(int))
    mesh, image = pictures
    assert type(fig.axes[0].get_images()[0]).__name__ in ("AxesImage", "PcolorImage")
    assert mesh.shape == image.shape
    differ = np.abs(mesh - image).max(axis=-1) > 1  # one level of 255: the colour's rounding
    assert differ.mean() < 0.02, f"{differ.mean():.1%} of the pixels differ"
    for r, c in zip(*np.nonzero(differ), strict=True):
        near = mesh[max(r - 1, 0) : r + 2, max(c - 1, 0) : c + 2].reshape(-1, 3)
        assert (np.abs(near - image[r, c]).max(axis=-1) <= 1).any(), f"pixel {(r, c)} shows a colour the mesh does not show near it"
