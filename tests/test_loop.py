"""The closed loop on the ideal plant: the paper's pushes, est vs true state, camera independence,
failure codes, and one compilation per batch."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from pushvs_jax import loop
from pushvs_jax.control import Gains, lyapunov
from pushvs_jax.failures import Failure
from pushvs_jax.loop import batched_rollout
from pushvs_jax.study.config import load_config
from pushvs_jax.study.experiment import params_from_config, run_cases, settings_from_config

L = math.sqrt(0.8)

# The tests of the paper's pushes (60 s, fused) run on one worker (pytest --dist loadgroup), together with
# tests/test_cli.py::test_reproduce_paper_writes_its_files (the same settings): their rollout is compiled once.
PAPER_GROUP = pytest.mark.xdist_group("paper_60s")


@pytest.fixture(scope="module")
def paper():
    cfg = load_config(overrides=["run.horizon_s=60", "rectifier.mode=fused"])
    summary, traj, _ = run_cases(cfg)
    return cfg, summary, traj


@PAPER_GROUP
def test_paper_pushes_converge_noise_free(paper):
    _cfg, s, traj = paper
    assert np.all(s["converged"]), [Failure(int(f)).name for f in s["failure"]]
    assert np.all(s["failure"] == Failure.NONE)
    assert np.all(s["t_converge"] < 60)
    # Contact kept and no pulling: every valid sample has both contacts, every commanded speed >= 0.
    v = traj["valid"]
    assert np.all(traj["contact"][v])
    assert np.all(traj["robot_cmd"][..., 0][v] >= 0)
    assert np.all(s["min_push_speed"] >= 0) and np.all(s["n_pull"] == 0)
    # The direction choice (22) under the friction cones (mu_c = 0.6, 2 deg safety): about +29, +10, -29 deg.
    np.testing.assert_allclose(np.rad2deg(s["delta"]), [28.9, 10.4, -28.7], atol=0.5)


@PAPER_GROUP
def test_estimated_state_matches_ground_truth(paper):
    """float32, noise-free: where rho > 2 % of rho_0, alpha_bar and phi_bar within 2e-3 rad, rho_bar / rho constant to 1e-3."""
    cfg, s, traj = paper
    for c in range(len(cfg.cases)):
        v = traj["valid"][c]
        est, tru = traj["est_state"][c][v], traj["true_state"][c][v]
        far = tru[:, 0] > 0.02 * s["rho0"][c]
        d_alpha = np.angle(np.exp(1j * (est[far, 1] - tru[far, 1])))
        d_phi = np.angle(np.exp(1j * (est[far, 2] - tru[far, 2])))
        assert np.max(np.abs(d_alpha)) < 2e-3, c
        assert np.max(np.abs(d_phi)) < 2e-3, c
        ratio = est[far, 0] / tru[far, 0]
        assert np.ptp(ratio) / np.mean(ratio) < 1e-3, c
        assert abs(np.mean(ratio) * L - 1) < 1e-2  # rho_bar = rho / L, L = sqrt(area) of the top face


@PAPER_GROUP
def test_lyapunov_non_increasing_along_rollouts(paper):
    """V of the implemented loop ("contacts" plant: k only rescales time) never increases on the rollouts."""
    cfg, _s, traj = paper
    g = Gains(cfg.gains.k_rho, cfg.gains.k_alpha, cfg.gains.k_phi, cfg.gains.k_omega)
    for c in range(len(cfg.cases)):
        v = traj["valid"][c]
        x = traj["est_state"][c][v]
        V = np.asarray(jax.vmap(lambda st: lyapunov(g, 1.0 / L, st, plant="contacts"))(jnp.asarray(x)))
        # Sampled at 5 Hz with a zero-order hold at 10 Hz: allow float32 rounding only.
        assert np.all(np.diff(V) <= 1e-4 * V[0]), (c, np.max(np.diff(V)))
        assert V[-1] < 1e-2 * V[0]


@PAPER_GROUP
def test_start_view_is_the_rollouts_start(paper):
    """loop.start_view alone makes the choice the rollouts made: their delta and pushing points."""
    cfg, s, _traj = paper
    settings = settings_from_config(cfg, record=False)
    model, contacts = jax.jit(jax.vmap(lambda q: loop.start_view(q, settings)))(params_from_config(cfg))
    np.testing.assert_allclose(np.asarray(model.delta), s["delta"], atol=1e-6)
    assert np.all(np.asarray(model.feasible))
    # The true contacts are the controller's, in metres (its polygon is in units of L; noise-free, the same box).
    np.testing.assert_allclose(np.asarray(contacts.pp.w), L * np.asarray(model.pp.w), rtol=1e-4)


@PAPER_GROUP
def test_moving_the_camera_leaves_the_trajectory_unchanged(paper):
    _cfg, s, traj = paper
    cfg2 = load_config(overrides=["run.horizon_s=60", "rectifier.mode=fused", "camera.eye=[-7.0,-16.0,8.0]",
                                  "camera.target=[0.5,-5.0,0.0]", "camera.focal_px=800"])
    s2, traj2, _ = run_cases(cfg2)
    assert np.all(s2["converged"])
    v = traj["valid"] & traj2["valid"]
    diff = np.abs(traj["object_pose"] - traj2["object_pose"])[v]
    assert np.max(diff[:, :2]) < 5e-3  # m, float32 through two different rectifications
    assert np.max(diff[:, 2]) < 1e-3  # rad
    np.testing.assert_allclose(s2["t_converge"], s["t_converge"], atol=0.2)


@pytest.mark.parametrize("mode", ["fused", "held"])
def test_noisy_pushes_with_a_constant_rectifier(mode):
    """0.1 px noise, 8 features per image: est_state within a few mrad of the truth.

    In fused mode (calibration views plus the rollout's own well-posed frames)
    all three pushes converge.  In held mode (the calibration rectifier alone)
    the first push loses contact: the robots' headings inherit the held
    rectifier's bias, (28) has no lateral feedback, and near the target the
    bias in alpha_bar leaves phi off by (k_alpha / k_phi) times it, so a robot
    must pull (README: findings).
    """
    cfg = load_config(overrides=["run.horizon_s=80", f"rectifier.mode={mode}", "camera.noise_px=0.1",
                                 "object.features=corners+midpoints",
                                 # the earlier evaluation, whose findings the docstring states: its strict grade
                                 "control.contact_semantics=strict", "convergence.stop=ground_truth"])
    s, traj, _ = run_cases(cfg)
    outcome = [Failure(int(f)) for f in s["strict_failure"]]
    if mode == "fused":
        assert np.all(s["strict_converged"]), outcome
    else:
        assert outcome[1:] == [Failure.NONE, Failure.NONE] and outcome[0] == Failure.CONTACT_LOST, outcome
    for c in range(len(cfg.cases)):
        v = traj["valid"][c]
        est, tru = traj["est_state"][c][v], traj["true_state"][c][v]
        far = tru[:, 0] > 0.2 * s["rho0"][c]
        err = np.abs(np.angle(np.exp(1j * (est[far, 1:] - tru[far, 1:]))))
        # The vision tests measured ~1e-3 rad per 0.1 px for a held/fused rectifier; allow 2 deg.
        assert np.median(err) < 0.02 and np.max(err) < 0.05, (c, np.median(err), np.max(err))


def _failure_batch(strict: bool):
    """One batch, one compilation, a constructed case per failure code, under the paper's reading (the strict
    semantics and the ground-truth stop, where every code is terminal); the codes are the strict grade's."""
    cases = "cases=[[4,-6,-50],[0,0,0],[0,-6,135],[4,-6,-50],[4,-6,-50],[0,-8,0],[30,-6,0]]"
    cfg = load_config(overrides=[cases, "run.horizon_s=10", "rectifier.mode=per_frame", "control.choose_direction=false",
                                 "control.contact_semantics=strict", "convergence.stop=ground_truth",
                                 f"control.strict_angular_speed={'true' if strict else 'false'}"], validate=False)
    p = params_from_config(cfg)
    start = p.start.at[0].set(jnp.nan)  # case 0: NaN start
    mu_c = p.mu_c.at[3].set(0.02)  # case 3: cones narrower than the safety angle
    gains = p.gains._replace(k_alpha=p.gains.k_alpha.at[4].set(6.0))  # case 4: omega far beyond v / r
    p = p._replace(start=start, mu_c=mu_c, gains=gains)
    s, _, _ = batched_rollout(settings_from_config(cfg, record=False))(p)
    return [Failure(int(f)) for f in s.strict_failure], np.asarray(s.t_strict_failure)


def test_failure_codes():
    got, t = _failure_batch(strict=False)
    assert got == [
        Failure.NUMERICAL,  # NaN start
        Failure.VISION_DEGENERATE,  # starts at the target: H = I, nothing to rectify, per-frame mode
        Failure.FORWARD_MOTION,  # alpha = 135 deg with delta = 0: v < 0
        Failure.NO_FEASIBLE_PUSHING_POINTS,  # mu_c = 0.02
        Failure.CONTACT_LOST,  # k_alpha = 6: a robot must pull
        Failure.NOT_CONVERGED,  # 10 s horizon
        Failure.OUT_OF_VIEW,  # starts outside the image
    ]
    assert t[0] == 0 and t[3] == 0 and t[6] == 0 and np.isnan(t[5])
    assert 1.5 < t[1] < 3.0  # after the 2 s grace time


def test_angular_speed_failure_when_strict():
    got, _t = _failure_batch(strict=True)
    assert got[4] == Failure.ANGULAR_SPEED
    assert got[5] == Failure.NOT_CONVERGED  # the paper's gains keep (23) on this push


def test_a_batch_of_1000_compiles_once():
    cfg = load_config(overrides=["run.horizon_s=1.0"])
    settings = settings_from_config(cfg, record=False)
    base = params_from_config(cfg)
    n = 1000
    rng = np.random.default_rng(0)
    starts = np.c_[rng.uniform(-3, 3, n), rng.uniform(-10, -5, n), rng.uniform(-0.8, 0.8, n)]
    p = jax.tree.map(lambda x: jnp.broadcast_to(x[0], (n, *x.shape[1:])), base)
    p = p._replace(start=jnp.asarray(starts, jnp.float32), key=jax.random.split(jax.random.PRNGKey(1), n),
                   gains=p.gains._replace(k_rho=jnp.asarray(rng.uniform(0.05, 0.15, n), jnp.float32)))
    fn = batched_rollout(settings)
    p2 = p._replace(noise_px=jnp.full((n,), 0.3, jnp.float32))
    events = []  # (call, event) of the rollout's traces and XLA compiles, seen through jax's own compile events
    call = [0]

    def listener(name, _secs, fun_name=None, **_):
        if fun_name in ("rollout", "jit(rollout)") and name.endswith(("jaxpr_trace_duration", "backend_compile_duration")):
            events.append((call[0], name.split("/")[-1]))

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        s1, _, _ = fn(p)
        call[0] = 1
        s2, _, _ = fn(p2)
        jax.block_until_ready((s1, s2))
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)
    # One XLA compile for both batches; the second batch (other values, same shapes) neither traces nor compiles.
    # (The rollout is traced as an inner jit under the batch's: batched_rollout.)
    assert [e for e in events if e[1] == "backend_compile_duration"] == [(0, "backend_compile_duration")]
    assert events and all(c == 0 for c, _ in events)
    assert s1.failure.shape == (n,)


TURNING = ["control.reference_point=estimated", "gains.feedforward=true", "control.feedforward_rate=measured",
           "control.direction_set=face_normals", "control.max_curvature=0.4", "robots.offset_fraction=0.9",
           "control.ideal_pivot=contact_line"]


def test_face_normal_push_with_a_curvature_bound_converges_on_case0():
    """case0 under the bounded-curvature settings of docs/mjx_plant.md: the side face (delta = 90 deg) is pushed,
    the turn stays within the bound, both contacts are kept and no robot pulls."""
    cfg = load_config(overrides=["cases=[[4,-6,-50]]", "run.horizon_s=60", *TURNING])
    s, traj, _ = run_cases(cfg)
    assert bool(s["converged"][0]), Failure(int(s["failure"][0])).name
    np.testing.assert_allclose(np.rad2deg(s["delta"][0]), 90.0, atol=1e-3)
    v = traj["valid"][0]
    assert np.all(traj["contact"][0][v])
    assert s["min_push_speed"][0] >= 0 and s["n_pull"][0] == 0
    v_cmd, w_cmd = traj["cmd"][0][v].T
    assert np.all(np.abs(w_cmd) <= 0.4 * np.abs(v_cmd) + 1e-6)


@pytest.mark.parametrize("field,bad,allowed", [("direction_set", "faces", "'any', 'face_normals'"),
                                               ("feedforward_rate", "image", "'command', 'measured'"),
                                               ("contact_speeds", "normals", "'paper', 'normal'"),
                                               ("reference_point", "centre", "'centroid', 'contact_line', 'estimated'"),
                                               ("ideal_pivot", "center", "'centroid', 'contact_line'"),
                                               ("feature_kind", "corner", "'corners', 'corners+midpoints'"),
                                               ("dtype", "float16", "'float32', 'float64'"),
                                               ("vision_kernels", "fast", "'auto', 'fused', 'fused-barrier', 'fused-dlt', 'library'"),
                                               ("backend", "mujoco", "'ideal', 'mjx'")])
def test_unknown_options_fail_at_construction(field, bad, allowed):
    """A typo in a static option fails when the settings are made (before any tracing), naming the allowed values."""
    cfg = load_config(overrides=["cases=[[4,-6,-50]]", "run.horizon_s=1"])
    with pytest.raises(ValueError, match=field) as err:
        dataclasses.replace(settings_from_config(cfg), **{field: bad})
    assert allowed in str(err.value)
    with pytest.raises(ValueError, match=field):
        loop.LoopSettings.paper(**{field: bad})


def test_settings_take_strings_or_enums_alike():
    a = loop.LoopSettings.paper(direction_set="face_normals", reference_point="estimated")
    b = loop.LoopSettings.paper(direction_set=loop.DirectionSet.FACE_NORMALS, reference_point=loop.ReferencePoint.ESTIMATED)
    assert a == b and hash(a) == hash(b)
    assert isinstance(a.direction_set, loop.DirectionSet)
    # The kernel style is a setting: two styles, two compile-cache keys.
    assert loop.LoopSettings.paper(vision_kernels="fused") != loop.LoopSettings.paper(vision_kernels="library")


def test_paper_constructors_match_the_config():
    """LoopSettings.paper() and RolloutParams.paper() give what the paper's config gives, without a TOML file."""
    cfg = load_config()
    assert loop.LoopSettings.paper() == settings_from_config(cfg, record=False)
    got, want = loop.RolloutParams.paper(), params_from_config(cfg)
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_first_failure_lowest_code_wins_unless_a_priority_is_given():
    from pushvs_jax.failures import MJX_PRIORITY, first_failure

    t, f = jnp.array(True), jnp.array(False)
    assert int(first_failure({Failure.CONTACT_LOST: t, Failure.OUT_OF_VIEW: t, Failure.NUMERICAL: f})) == Failure.OUT_OF_VIEW
    assert int(first_failure({Failure.CONTACT_LOST: f, Failure.OUT_OF_VIEW: f})) == Failure.NONE
    # The MJX plant reports the cause first: a tipped box has also lost its contacts.
    events = {Failure.NUMERICAL: f, Failure.TIPPED: t, Failure.PENETRATION: f, Failure.SLIDING: t, Failure.CONTACT_LOST: t}
    assert int(first_failure(events, priority=MJX_PRIORITY)) == Failure.TIPPED
    assert int(first_failure(events)) == Failure.CONTACT_LOST
    with pytest.raises(ValueError, match="priority"):
        first_failure(events, priority=MJX_PRIORITY[:-1])
    assert all(isinstance(Failure(c).message, str) and Failure(c).message for c in Failure)


def test_the_kernel_style_setting_reaches_the_traced_rollout():
    """vision_kernels is part of the settings (the compile-cache key) and shapes the traced program."""
    p = jax.tree.map(lambda x: x[0], loop.RolloutParams.paper())
    progs = {k: str(jax.make_jaxpr(lambda q, k=k: loop.rollout(q, loop.LoopSettings.paper(n_frames=2, vision_kernels=k)))(p))
             for k in ("fused", "library")}
    assert progs["fused"] != progs["library"]
    assert "eigh" in progs["library"] and "eigh" not in progs["fused"]


@pytest.mark.parametrize("field,bad,why", [("frame_gate", 0.0, r"\(0, 1\]"), ("n_frames", 0, ">= 1"),
                                           ("cone_safety_deg", 90.0, r"\[0, 90\)"), ("mjx_speed_cap", 0.0, "> 0")])
def test_out_of_range_settings_fail_at_construction(field, bad, why):
    with pytest.raises(ValueError, match=f"{field} must .*{why}"):
        loop.LoopSettings.paper(**{field: bad})


def _scans(closed) -> list[tuple[int, int]]:
    """(length, unroll) of every scan in a traced program, nested ones included."""
    out = []

    def walk(jaxpr):
        for e in jaxpr.eqns:
            if e.primitive.name == "scan":
                out.append((e.params["length"], e.params["unroll"]))
            for v in e.params.values():
                for sub in v if isinstance(v, (tuple, list)) else (v,):
                    inner = getattr(sub, "jaxpr", sub)
                    if hasattr(inner, "eqns"):
                        walk(inner)

    walk(closed.jaxpr)
    return out


def test_direction_search_unrolled_writes_out_the_cone_offsets_loop():
    # run.direction_search reaches eq. (22)'s search: "loop" keeps the 34 candidate offsets a loop, "unrolled"
    # writes it out (control.cone_margins' values agree to an ulp: tests/test_contacts.py)
    cfg = load_config("sweeps/million.toml")
    p = jax.tree.map(lambda x: x[0], params_from_config(cfg))
    offsets = 1 + 33  # the desired offset and the grid of cone_margins' default n_candidates
    for key, unroll in (("loop", 1), ("unrolled", offsets)):
        s = settings_from_config(load_config("sweeps/million.toml", [f"run.direction_search={key}"]), record=False)
        scans = _scans(jax.make_jaxpr(lambda q, s=s: loop.loop_start(q, s).carry)(p))
        assert (offsets, unroll) in scans, (key, scans)
