"""The vision pipeline (observe), the rectifier modes over a sequence of frames, and eq. (22)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import scenes as S
from pushvs_jax import Gains, choose_direction
from pushvs_jax.vision import RectifierLevel, RectifierMode, VisionStatus, initial_rectifier_state, observe

CAM = S.camera((3.0, -16.0, 9.0))
TGT = jnp.asarray(S.observe_px(CAM, (0.0, 0.0, 0.0))[0])


def run_sequence(mode, poses):
    rect = initial_rectifier_state(jnp.float64)
    step = jax.jit(lambda c, r: observe(TGT, c, r, mode))
    outs = []
    for p in poses:
        cur, vis = S.observe_px(CAM, p)
        assert vis.all()
        out = step(jnp.asarray(cur), rect)
        rect = out.rectifier
        outs.append(out)
    return outs


TRANSLATION_THEN_TURN = [(0.0, 0.0, 0.0)] + [(2.0, -11.0 + i, 0.0) for i in range(2)] + [(2.0, -8.0, 0.9), (1.5, -7.0, 0.3), (1.0, -5.0, 0.0)]


@pytest.mark.parametrize("mode", list(RectifierMode))
def test_modes_over_a_push(mode):
    outs = run_sequence(mode, TRANSLATION_THEN_TURN)
    # Frame 0: at the target, H = I: nothing known yet, vision degenerate.
    assert int(outs[0].status) == VisionStatus.DEGENERATE
    # Pure translation: the horizon only.
    assert int(outs[1].status) == VisionStatus.AFFINE_ONLY
    assert int(outs[1].rectifier.level) == RectifierLevel.AFFINE
    # Once the object has turned, the similarity rectifier is there; HELD and FUSED keep it
    # through the later frames with little rotation, PER_FRAME falls back to its last good one.
    for out, pose in zip(outs[3:], TRANSLATION_THEN_TURN[3:]):
        assert int(out.status) == VisionStatus.OK
        rho, alpha, phi = S.true_state(pose)
        assert abs(S.wrap(float(out.state.phi_bar) - phi)) < 1e-8
        assert abs(S.wrap(float(out.state.alpha_bar) - alpha)) < 1e-8


def test_observe_vmaps_over_frames_and_flags_nan():
    poses = [(1.0, -3.0, 0.6), (-2.0, -7.0, -0.9)]
    curs = jnp.asarray(np.stack([S.observe_px(CAM, p)[0] for p in poses]))
    rect = initial_rectifier_state(jnp.float64)
    out = jax.jit(jax.vmap(lambda c: observe(TGT, c, rect, RectifierMode.PER_FRAME)))(curs)
    assert np.all(np.asarray(out.status) == VisionStatus.OK)
    bad = curs[0].at[1, 0].set(jnp.nan)
    out = jax.jit(lambda c: observe(TGT, c, rect, RectifierMode.PER_FRAME))(bad)
    assert int(out.status) == VisionStatus.DEGENERATE
    assert np.isfinite(float(out.state.rho_bar))


def test_direction_choice_paper_poses():
    """Eq. (22) over the paper's start poses gives the directions of a reference check: +43, +10, -29 deg."""
    g = Gains(k_rho=0.1, k_alpha=0.65, k_phi=0.3, k_omega=2.0)
    expect = [43.0, 10.4, -29.1]
    for (x, y, th), e in zip([(4, -6, -50), (2, -11, 0), (-3, -8, 40)], expect):
        pose = (x, y, np.deg2rad(th))
        rho, a0, phi = S.true_state(pose, 0.0)
        ch = jax.jit(choose_direction, static_argnums=())(g, rho / S.L_WORLD, a0, phi)
        assert bool(ch.feasible)
        assert abs(np.rad2deg(float(ch.delta)) - e) < 0.2
        assert abs(float(ch.alpha_bar)) <= np.pi / 2 and abs(float(ch.psi_bar)) <= np.pi / 2


def test_direction_choice_reports_infeasible():
    g = Gains(k_rho=0.1, k_alpha=0.65, k_phi=0.3, k_omega=2.0)
    never = lambda delta: -1.0 + 0.0 * delta
    ch = choose_direction(g, 5.0, 0.3, 0.2, constraints=(never,))
    assert not bool(ch.feasible)
    # A constraint narrows the choice: forbid the unconstrained optimum's neighbourhood.
    free = choose_direction(g, 5.0, 0.3, 0.2)
    away = lambda delta: jnp.abs(delta - free.delta) - 0.3
    ch = choose_direction(g, 5.0, 0.3, 0.2, constraints=(away,))
    assert bool(ch.feasible) and abs(float(ch.delta - free.delta)) >= 0.3 - 1e-9


def test_direction_choice_evaluates_a_grid_constraint_over_its_grid():
    """A GridConstraint's ``over`` decides the grid (the same choice as its ``at`` mapped), ``at`` the refinement."""
    from pushvs_jax.control import GridConstraint, box_polygon, cone_margin, cone_margins

    g = Gains(k_rho=0.1, k_alpha=0.65, k_phi=0.3, k_omega=2.0)
    box = box_polygon()
    for mu, state in ((0.6, (5.0, 0.9, 0.2)), (0.2, (3.0, -1.2, 0.5)), (0.6, (4.0, 2.5, -0.4))):
        at = lambda d, mu=mu: cone_margin(box, d, mu)
        over = lambda grid, mu=mu: cone_margins(box, grid, mu)
        plain = choose_direction(g, *state, constraints=(at,))
        fused = choose_direction(g, *state, constraints=(GridConstraint(at, over),))
        assert bool(fused.feasible) == bool(plain.feasible)
        np.testing.assert_allclose(fused.delta, plain.delta, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fused.value, plain.value, rtol=1e-12)
    # the grid comes from ``over`` alone: one that admits nothing leaves no admissible direction
    blocked = GridConstraint(at, lambda grid: -1.0 + 0.0 * grid)
    assert bool(choose_direction(g, 5.0, 0.9, 0.2, constraints=(at,)).feasible)
    assert not bool(choose_direction(g, 5.0, 0.9, 0.2, constraints=(blocked,)).feasible)


def test_direction_choice_vmaps_and_grads():
    g = Gains(k_rho=0.1, k_alpha=0.65, k_phi=0.3, k_omega=2.0)
    rho = jnp.array([3.0, 5.0, 8.0])
    out = jax.vmap(lambda r: choose_direction(g, r, 0.4, -0.3))(rho)
    assert out.delta.shape == (3,)
    # delta is an argmin (no gradient wanted), but V at the choice is differentiable in the gains.
    dv = jax.grad(lambda kr: choose_direction(g._replace(k_rho=kr), 5.0, 0.4, -0.3).value)(0.1)
    assert np.isfinite(float(dv))
