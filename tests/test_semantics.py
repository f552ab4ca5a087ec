"""The semantics of a rollout (docs/results.md, "Semantics"): the controller stops from the image, a robot that
cannot pull backs off and pushes again, and the outcome is graded against the user's tolerance, the strict grade
(the earlier evaluation) beside it."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pushvs_jax.control import box_polygon, pushing_points
from pushvs_jax.failures import Failure, Outcome, Phase
from pushvs_jax.loop import LoopSettings, RolloutParams, batched_rollout
from pushvs_jax.sim.ideal import IdealState, faces_of, friction_radius, ideal_step, make_plant, regain_twist, two_contact_twist

C2 = 0.1  # m^2, a friction radius squared for the twist tests


def test_both_robots_pushing_is_the_papers_twist():
    u, rx = jnp.array([0.2, 0.3]), jnp.array([-0.25, 0.25])
    tw = regain_twist(u, rx, jnp.array([True, True]), C2)
    v2, w2 = two_contact_twist(u, rx)
    assert float(tw.v) == pytest.approx(float(v2)) and float(tw.w) == pytest.approx(float(w2))
    assert tw.active.tolist() == [True, True]


def test_one_robot_pushing_alone_turns_the_object_as_a_single_pusher():
    """The right robot alone (the left one separated): v = u / (1 + x^2 / c^2), omega = x v / c^2."""
    u, rx = jnp.array([-0.1, 0.2]), jnp.array([-0.25, 0.25])
    tw = regain_twist(u, rx, jnp.array([False, True]), C2)
    v = 0.2 / (1 + 0.0625 / C2)
    assert float(tw.v) == pytest.approx(v) and float(tw.w) == pytest.approx(0.25 * v / C2)
    assert tw.active.tolist() == [False, True]
    # A robot backing off while touching separates (the object does not follow it back) ...
    tw = regain_twist(u, rx, jnp.array([True, True]), C2)
    assert tw.active.tolist() == [False, True] and float(tw.v) == pytest.approx(v)
    # ... and no robot pushing leaves the object at rest.
    tw = regain_twist(jnp.array([-0.1, 0.0]), rx, jnp.array([True, True]), C2)
    assert float(tw.v) == 0 and float(tw.w) == 0 and tw.active.tolist() == [False, False]


def test_a_stopped_robot_the_object_would_run_into_holds_it():
    """Far-apart contacts (x_L x_R < -c^2): pushed alone at the right, the object's point under the stopped left
    robot would move back into it, so both contacts hold: the paper's pivot about the stopped robot."""
    u, rx = jnp.array([0.0, 0.2]), jnp.array([-0.5, 0.5])
    tw = regain_twist(u, rx, jnp.array([True, True]), C2)
    v2, w2 = two_contact_twist(u, rx)
    assert tw.active.tolist() == [True, True]
    assert float(tw.v) == pytest.approx(float(v2)) and float(tw.w) == pytest.approx(float(w2))


def test_friction_radius_of_a_square_and_a_strip():
    """The mean distance from the centre: 0.3826 a for a square of side a; a / 4 for a thin strip of length a."""
    assert float(friction_radius(jnp.array([1.0, 1.0, 0.5]))) == pytest.approx(0.3826, abs=2e-3)
    assert float(friction_radius(jnp.array([1.0, 1e-6, 0.5]))) == pytest.approx(0.25, abs=2e-3)


def _ideal(max_gap=0.1, max_gap_frames=50):
    settings = LoopSettings.paper(max_gap=max_gap, max_gap_frames=max_gap_frames)
    p = jax.tree.map(lambda x: x[0], RolloutParams.paper())
    poly = box_polygon(0.5, 0.4)
    pp = pushing_points(poly, 0.0, 0.6)
    plant = make_plant(p, settings, jnp.array([0.0, -3.0, 0.0]), jnp.zeros(()), pp, faces_of(poly, pp.edges, 0.0))
    return plant, jax.jit(plant.step)


def test_a_robot_backs_off_and_pushes_again():
    """Asked to pull, the left robot drives back and separates; driven forward, it closes the gap and pushes
    again, and the contact was never lost."""
    plant, step = _ideal()
    s = plant.state0
    for _ in range(3):  # 0.3 s back at 0.1 m/s while the right robot pushes
        s, on_face, code = step(s, jnp.array([-0.1, 0.1]), jnp.zeros(2))
        assert int(code) == Failure.NONE
    assert float(s.gap[0]) > 0.02 and float(s.gap[1]) == 0 and on_face.tolist() == [False, True]
    assert float(plant.robot_poses(s)[0, 1]) < float(plant.robot_poses(plant.state0)[0, 1]) - 0.02  # it moved back
    for _ in range(20):
        s, on_face, code = step(s, jnp.array([0.4, 0.1]), jnp.zeros(2))
        assert int(code) == Failure.NONE
        if bool(on_face[0]):
            break
    assert on_face.tolist() == [True, True] and float(s.gap[0]) == 0 and float(s.separated_s[0]) == 0


@pytest.mark.parametrize("limit", ["far", "long"])
def test_a_contact_that_cannot_be_regained_is_lost(limit):
    plant, step = _ideal(max_gap=0.05, max_gap_frames=50) if limit == "far" else _ideal(max_gap=10.0, max_gap_frames=3)
    s, codes = plant.state0, []
    for _ in range(5):  # 0.5 s back at 0.2 m/s: 0.1 m behind, and separated for 5 frames
        s, _, code = step(s, jnp.array([-0.2, 0.1]), jnp.zeros(2))
        codes.append(int(code))
    assert codes[0] == Failure.NONE and codes[-1] == Failure.CONTACT_LOST, codes


def test_strict_keeps_the_papers_plant():
    """Under "strict" the plant has no gaps: the same commands give the twist of both contacts."""
    poly = box_polygon(0.5, 0.4)
    pp = pushing_points(poly, 0.0, 0.6)
    st = IdealState(pose=jnp.array([1.0, -3.0, 0.0]), heading=jnp.zeros(2), r=pp.r)
    nxt, info = ideal_step(st, 0.0, jnp.array([0.0, 0.2]), jnp.zeros(2), faces_of(poly, pp.edges, 0.0), 0.02)
    v2, w2 = two_contact_twist(jnp.array([0.0, 0.2]), pp.r[:, 0])
    assert float(info.v_obj) == pytest.approx(float(v2)) and float(info.w_obj) == pytest.approx(float(w2))
    assert nxt.gap is None and info.touching.tolist() == [True, True]


# ------------------------------------------------------------------ closed loop, one compile

# The first two start 1.6 m from the target and slide a contact off its face within 10 s (the method's
# failure this close); the next four are 3 m away, noise-free; the last two are the first two of those, noisy.
STARTS = [(0.6, -1.5, 10.0), (-0.5, -1.6, -12.0), (1.0, -3.0, -20.0), (-1.0, -3.0, 15.0), (0.0, -3.0, 0.0)]
STARTS += [(1.5, -2.5, -30.0), (1.0, -3.0, -20.0), (-1.0, -3.0, 15.0)]
NOISE = [0.0] * 6 + [0.4, 0.4]


@pytest.fixture(scope="module")
def near_pushes():
    """Eight short pushes (45 s), noise-free and noisy, under the default semantics."""
    settings = LoopSettings.paper(n_frames=450)
    p = RolloutParams.paper(starts=[(x, y, math.radians(t)) for x, y, t in STARTS], seed=3)
    p = p._replace(noise_px=jnp.asarray(NOISE, jnp.float32))
    s = batched_rollout(settings)(p).summary
    return {k: np.asarray(v) for k, v in s._asdict().items()}, settings


def test_noise_free_pushes_stop_by_themselves_within_the_tolerance(near_pushes):
    s, settings = near_pushes
    for i in (2, 3, 4, 5):
        assert s["outcome"][i] == Outcome.CONVERGED, Failure(int(s["ended_by"][i])).name
        assert 30 < s["t_stop"][i] < 45 and s["t_converge"][i] == s["t_stop"][i]
        assert s["final_pos_err"][i] < settings.pos_tol and s["final_ori_err"][i] < settings.ori_tol
        assert s["failure"][i] == Failure.NONE and s["failure_phase"][i] == Phase.NONE
        # no event of the strict semantics either; its criterion, 1 % of rho_0 = 3.2 cm, is not reached before
        # the controller stops (rho_bar < 0.04 L: 3.2 cm here), so the strict grade is not_converged
        assert s["strict_failure"][i] in (Failure.NONE, Failure.NOT_CONVERGED)
    for i in (0, 1):  # a contact slid off its face: lost under both semantics, early
        assert s["outcome"][i] == Outcome.FAILED and s["failure"][i] == Failure.CONTACT_LOST
        assert s["failure_phase"][i] == Phase.EARLY and s["strict_failure"][i] == Failure.CONTACT_LOST


def test_the_grade_follows_the_final_pose(near_pushes):
    """Within the tolerance is converged, whatever happened on the way; failed has a failure and a phase."""
    s, settings = near_pushes
    within = (s["final_pos_err"] < settings.pos_tol) & (s["final_ori_err"] < settings.ori_tol)
    assert np.array_equal(s["outcome"] == Outcome.CONVERGED, within)
    failed = s["outcome"] == Outcome.FAILED
    assert np.array_equal(s["failure"] != Failure.NONE, failed)
    assert np.array_equal(s["failure_phase"] != Phase.NONE, failed)
    stopped_out = s["outcome"] == Outcome.STOPPED_OUTSIDE_TOLERANCE
    assert np.all(np.isfinite(s["t_stop"][stopped_out]))


def test_an_endgame_pull_is_not_a_lost_contact(near_pushes):
    """With noise the robots are asked to pull near the target; the strict grade calls that contact_lost, the
    default semantics back off and push again until the controller stops them near the target."""
    s, _ = near_pushes
    noisy = np.asarray(NOISE) > 0
    pulled = noisy & (s["n_pull"] > 20) & (s["strict_failure"] == Failure.CONTACT_LOST)
    assert pulled.sum() == 2, (s["n_pull"], s["strict_failure"])
    assert np.all(s["outcome"][pulled] != Outcome.FAILED), s["outcome"]
    assert np.all(np.isfinite(s["t_stop"][pulled])) and np.all(s["final_pos_err"][pulled] < 0.05)
    assert np.all(s["ended_by"][pulled] == Failure.NONE)
