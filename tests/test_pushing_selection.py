"""control.selection: the direction and the two pushing points chosen together by a margin
(control.pushing_points = "margin"), on pure geometry and in one short closed loop."""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from pushvs_jax.control import (
    PAPER_GAINS,
    angular_speed_margin,
    box_polygon,
    choose_direction,
    choose_pushing,
    cone_margin,
    pair_margins,
    pushing_points,
)
from pushvs_jax.loop import LoopSettings, PushingRule, RolloutParams, rollout, start_view

L = math.sqrt(0.8)  # the shapes of sweeps/shapes.toml, in units of their size L
SHAPES = {
    "box": np.asarray(box_polygon(0.5, 0.4)) / L,
    "triangle": np.array([[-0.6798, -0.3925], [0.6798, -0.3925], [0.0, 0.785]]) / L,
    "pentagon": np.array([[-0.3409, -0.4692], [0.3409, -0.4692], [0.5516, 0.1792], [0.0, 0.58], [-0.5516, 0.1792]]) / L,
    "bar": np.array([[-1.0, -0.2], [1.0, -0.2], [1.0, 0.2], [-1.0, 0.2]]) / L,
}
GRID = jnp.linspace(-jnp.pi, jnp.pi, 360, endpoint=False)  # 1 deg: the tests' grid (the loop's is 1440)
MIN_OFFSET, MIN_MARGIN = 0.2, 0.2


@functools.cache
def _chooser():
    return jax.jit(
        lambda poly, rho, a0, phi, mu: choose_pushing(
            PAPER_GAINS, rho, a0, phi, poly, mu, directions=GRID, min_offset=MIN_OFFSET, min_margin=MIN_MARGIN
        )
    )


@jax.jit
def _margins(poly, rho, a0, phi, mu, delta, w):
    return pair_margins(PAPER_GAINS, rho, a0, phi, poly, mu, delta, w, min_offset=MIN_OFFSET, min_margin=MIN_MARGIN)


@pytest.mark.parametrize("name", list(SHAPES))
def test_the_chosen_pair_is_a_scored_candidate_with_the_documented_margins(name):
    poly = jnp.asarray(SHAPES[name])
    rho, a0, phi, mu = 7.0, 0.3, math.radians(30.0), 0.6
    c = _chooser()(poly, rho, a0, phi, mu)
    assert bool(c.feasible)
    assert float(c.delta) in set(np.asarray(GRID).tolist())
    m = _margins(poly, rho, a0, phi, mu, c.delta, MIN_OFFSET)
    assert np.min(np.abs(np.asarray(m.ws) - float(c.w))) == 0.0  # w is one of the candidates
    assert float(c.w) >= MIN_OFFSET
    pp = pushing_points(poly, c.delta, mu, w=c.w)
    assert bool(pp.feasible) and float(pp.w) == float(c.w)
    np.testing.assert_array_less(-1e-12, np.asarray(pp.cone_margins))
    np.testing.assert_allclose(np.asarray(c.cone), np.asarray(pp.cone_margins) / (1 - 1 / math.sqrt(1 + mu * mu)), rtol=1e-9)
    # rate = 1 - r |omega0| / v0, r by (24): the (23) margin v0/r - |omega0| over the capacity v0/r
    alpha = a0 + float(c.delta)
    v0 = PAPER_GAINS.k_rho * rho * math.cos(alpha)
    w0 = PAPER_GAINS.k_phi * phi - PAPER_GAINS.k_alpha * alpha
    rn = np.linalg.norm(np.asarray(pp.r), axis=1)
    r = rn[0] if w0 > 0 else rn[1]
    assert float(c.rate) == pytest.approx(1 - r * abs(w0) / v0, rel=1e-9)
    assert float(c.rate) == pytest.approx(float(angular_speed_margin(v0, w0, rn[0], rn[1])) * r / v0, rel=1e-9)
    # the margin is the least of the terms, and the pair ranks by V among those meeting min_margin
    assert float(c.margin) == pytest.approx(min(float(c.rate), *np.asarray(c.room), *np.asarray(c.cone)))
    if int(c.tier) == 2:
        assert float(c.margin) >= MIN_MARGIN


@pytest.mark.parametrize("name", list(SHAPES))
def test_the_wide_stance_takes_the_widest_admissible_offset(name):
    """widest = f (control.margin_stance = "wide"): the same direction, and at it the widest admissible candidate
    offset up to f of the half-width; the default takes the narrowest there (its margins grow toward the centre)."""
    poly = jnp.asarray(SHAPES[name])
    rho, a0, phi, mu = 7.0, 0.3, math.radians(10.0), 0.6
    narrow = _chooser()(poly, rho, a0, phi, mu)
    wide = jax.jit(
        lambda poly: choose_pushing(
            PAPER_GAINS, rho, a0, phi, poly, mu, directions=GRID, min_offset=MIN_OFFSET, min_margin=MIN_MARGIN, widest=0.9
        )
    )(poly)
    assert float(wide.delta) == float(narrow.delta) and int(wide.tier) == int(narrow.tier) == 2
    m = _margins(poly, rho, a0, phi, mu, wide.delta, MIN_OFFSET)
    ws, W = np.asarray(m.ws), float(m.W)
    ok = np.asarray(m.admissible) & (ws <= 0.9 * W)
    assert ok.any() and float(wide.w) == ws[ok].max()
    assert float(wide.width_fraction) <= 0.9
    assert float(wide.margin) == pytest.approx(float(np.asarray(m.margin)[ws == ws[ok].max()][0]), rel=1e-12)
    assert float(narrow.w) == pytest.approx(MIN_OFFSET)  # the narrowest admissible offset
    assert float(wide.w) > float(narrow.w)


def test_the_room_margin_is_the_net_turn_slide_on_the_contacts_face():
    # The box pushed along its rear face's normal: each contact slides along that face by r_y * phi (t.e = 1).
    poly = jnp.asarray(SHAPES["box"])
    phi = math.radians(20.0)
    m = _margins(poly, 7.0, 0.0, phi, 0.6, 0.0, MIN_OFFSET)
    half, r_y = 0.5 / L, -0.4 / L
    slide = r_y * -phi  # > 0: toward the face's end at +x
    room_right, room_left = half - MIN_OFFSET, half + MIN_OFFSET
    np.testing.assert_allclose(np.asarray(m.room[0]), [1 - slide / room_left, 1 - slide / room_right], rtol=1e-9)


def test_the_margin_rule_finds_a_pair_where_the_offset_rule_slides_off_its_face():
    # A 45 deg turn to make: (22) then half the half-width puts a contact near a vertex it slides past.
    poly = jnp.asarray(SHAPES["box"])
    rho, a0, phi, mu = 7.0, 0.3, math.radians(45.0), 0.6
    d = choose_direction(PAPER_GAINS, rho, a0, phi, (lambda x: cone_margin(poly, x, mu),))
    pp = pushing_points(poly, d.delta, mu)
    off = _margins(poly, rho, a0, phi, mu, d.delta, pp.w)
    assert float(off.margin[0]) < 0 and bool(off.admissible[0])
    c = _chooser()(poly, rho, a0, phi, mu)
    assert int(c.tier) == 2 and float(c.margin) >= MIN_MARGIN
    assert float(c.value) >= float(d.value)  # it pays with a larger V (22)


def test_an_admissible_pair_with_a_negative_margin_is_feasible():
    """Tier 1 (admissible, margin below min_margin) is feasible however negative its margin: a 120 deg turn that
    every contact's face is too short for.  The tier was once read back from the packed score, which took a
    margin below -0.5 for tier 0 and so flagged such a start NO_FEASIBLE_PUSHING_POINTS."""
    c = _chooser()(jnp.asarray(SHAPES["box"]), 3.0, 0.0, math.radians(120.0), 0.6)
    assert float(c.margin) < -0.5
    assert bool(c.feasible) and int(c.tier) == 1


def test_no_admissible_pair_is_a_flag_not_an_exception():
    # A triangle under a very narrow cone: only its three face normals are pushable, and none passes (21).
    poly = jnp.asarray(SHAPES["triangle"])
    c = _chooser()(poly, 5.0, math.radians(-10.0), math.pi / 2, 1e-3)
    assert not bool(c.feasible) and int(c.tier) == 0
    assert bool(_chooser()(poly, 5.0, 0.0, 0.0, 1e-3).feasible)  # the same cone from a start it can push


TWO_STARTS = [(4.0, -6.0, math.radians(-40.0)), (-3.0, -8.0, math.radians(30.0))]


def test_the_loop_pushes_at_the_pairs_the_selection_picked():
    s = LoopSettings.paper(pushing_points="margin", n_frames=20, dtype="float64")
    assert s.pushing_points == PushingRule.MARGIN
    p = RolloutParams.paper(starts=TWO_STARTS, dtype=jnp.float64)

    def one(q):
        model, contacts = start_view(q, s)
        return model.choice, model.pp, contacts.pp, rollout(q, s).summary

    choice, pp_bar, pp_true, summary = jax.jit(jax.vmap(one))(p)
    np.testing.assert_array_equal(np.asarray(pp_bar.w), np.asarray(choice.w))
    assert np.all(np.asarray(choice.w) >= s.min_offset) and np.all(np.asarray(pp_bar.feasible))
    np.testing.assert_allclose(np.asarray(summary.delta), np.asarray(choice.delta), atol=1e-12)
    assert np.all(np.asarray(pp_true.feasible))
    assert np.all(np.isfinite(np.asarray(summary.final_pos_err)))
    assert np.all(np.asarray(summary.failure) != 2)  # not NO_FEASIBLE_PUSHING_POINTS


def test_with_face_normals_the_margin_rule_pushes_along_one_of_them():
    """direction_set = "face_normals" (the sticking law's): the margin rule scores the face normals of the
    controller's polygon only, so both contacts it picks are on the pushed face, whose inward normal is the
    motion direction d = (-sin delta, cos delta)."""
    s = LoopSettings.paper(pushing_points="margin", direction_set="face_normals", n_frames=2, dtype="float64")
    p = RolloutParams.paper(starts=TWO_STARTS, dtype=jnp.float64)

    def one(q):
        model, _ = start_view(q, s)
        return model.choice, model.pp

    choice, pp_bar = jax.jit(jax.vmap(one))(p)
    delta = np.asarray(choice.delta)
    d = np.stack([-np.sin(delta), np.cos(delta)], axis=-1)  # (B, 2)
    cos = np.einsum("bkj,bj->bk", np.asarray(pp_bar.normals), d)
    np.testing.assert_allclose(cos, 1.0, atol=1e-9)
    assert np.all(np.asarray(pp_bar.edges)[:, 0] == np.asarray(pp_bar.edges)[:, 1])
    assert np.all(np.asarray(choice.feasible)) and np.all(np.asarray(pp_bar.feasible))
    np.testing.assert_array_equal(np.asarray(pp_bar.w), np.asarray(choice.w))
    assert np.all(np.asarray(choice.w) >= s.min_offset)
