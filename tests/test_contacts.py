"""Tests of the pushing-point geometry and friction-cone feasibility."""

import jax

jax.config.update("jax_enable_x64", True)

import math

import jax.numpy as jnp
import numpy as np
import pytest

from pushvs_jax.control.contacts import (
    box_direction_intervals,
    box_polygon,
    cone_margin,
    cone_margins,
    edge_normals,
    face_direction_intervals,
    pushing_points,
    rear_contact,
    regular_polygon,
)

BOX = box_polygon()  # 1.0 m × 0.8 m, half-extents (0.5, 0.4)


def test_box_polygon_and_normals():
    np.testing.assert_allclose(BOX, [[-0.5, -0.4], [0.5, -0.4], [0.5, 0.4], [-0.5, 0.4]])
    n, c = edge_normals(BOX)
    np.testing.assert_allclose(n, [[0, -1], [1, 0], [0, 1], [-1, 0]], atol=1e-15)
    np.testing.assert_allclose(c, [0.4, 0.5, 0.4, 0.5])


@pytest.mark.parametrize("mu", [1e-3, 0.1, 0.5, 2.0])
def test_box_delta0_symmetric_and_feasible(mu):
    p = pushing_points(BOX, 0.0, mu)
    assert bool(p.feasible) and float(p.margin) > 0
    np.testing.assert_allclose(p.points[:, 1], [-0.4, -0.4], atol=1e-15)  # on the rear face
    np.testing.assert_allclose(p.points[0, 0], -p.points[1, 0], atol=1e-15)  # symmetric
    assert float(p.w) == pytest.approx(0.25)  # 0.5 · W, W = a
    np.testing.assert_allclose(p.r, [[-0.25, -0.4], [0.25, -0.4]], atol=1e-15)
    np.testing.assert_allclose(p.normals, [[0, 1], [0, 1]], atol=1e-15)
    assert float(p.margin) == pytest.approx(1 - 1 / math.sqrt(1 + mu * mu), rel=1e-9)
    assert p.edges.tolist() == [0, 0]


def test_box_configured_offset_is_clipped():
    p = pushing_points(BOX, 0.0, 0.5, w=0.1)
    assert float(p.w) == pytest.approx(0.1)
    p = pushing_points(BOX, 0.0, 0.5, w=5.0)  # clipped to W, then kept off the corner
    assert bool(p.feasible) and 0.4 < float(p.w) < 0.5 - 0.02 * math.hypot(0.5, 0.4) + 1e-12


def test_box_43deg_needs_mu_093():
    """DESIGN: the paper's first push, 43° off the face normal, needs μ ≥ tan 43° ≈ 0.93."""
    delta = math.radians(43.0)
    for mu in (0.5, 0.9):
        p = pushing_points(BOX, delta, mu)
        assert not bool(p.feasible) and float(p.margin) < 0
        assert float(cone_margin(BOX, delta, mu)) < 0
    p = pushing_points(BOX, delta, 0.5)
    # best it can do is the 43° face: margin cos 43° − cos(atan 0.5)
    assert float(p.margin) == pytest.approx(math.cos(delta) - 1 / math.sqrt(1.25), abs=1e-12)
    p = pushing_points(BOX, delta, 0.95)
    assert bool(p.feasible)
    assert p.edges.tolist() == [0, 0]  # both on the y = −b face
    # the centre line leaves the box through the bottom face only near G's
    # projection: the rear corner is at lateral offset a cos δ − b sin δ
    assert float(p.w) < 0.5 * math.cos(delta) - 0.4 * math.sin(delta)
    np.testing.assert_allclose(p.r[:, 0], [-p.w, p.w], atol=1e-14)


def test_box_feasible_set_matches_intervals():
    for mu in (0.3, 0.5, 0.95, 1.1, 3.0):
        iv = np.asarray(box_direction_intervals(0.5, 0.4, mu))
        lo, hi, ok = face_direction_intervals(BOX, mu)
        assert np.all(np.asarray(ok))
        np.testing.assert_allclose(np.stack([lo, hi], -1), iv, atol=1e-12)
        deltas = jnp.linspace(-math.pi, math.pi, 721)[:-1]
        m = np.asarray(jax.jit(jax.vmap(lambda d: cone_margin(BOX, d, mu)))(deltas))
        dd = np.asarray(deltas)
        inside = np.zeros_like(dd, dtype=bool)
        near = np.zeros_like(dd, dtype=bool)
        for l, h in iv:
            for off in (-2 * math.pi, 0.0, 2 * math.pi):
                inside |= (dd >= l + off) & (dd <= h + off)
                near |= (np.abs(dd - l - off) < 0.03) | (np.abs(dd - h - off) < 0.03)
        assert np.array_equal((m >= 0)[~near], inside[~near]), mu


def test_hexagon_pointy_rear_needs_tan30():
    # vertex (0, −1) at the rear: the two rear faces are ±30° off the motion direction
    hexa = regular_polygon(6, 1.0, rotation=-math.pi / 2)
    p = pushing_points(hexa, 0.0, 0.5)
    assert not bool(p.feasible)
    assert float(p.margin) == pytest.approx(math.cos(math.pi / 6) - 1 / math.sqrt(1.25), abs=1e-12)
    p = pushing_points(hexa, 0.0, 0.7)
    assert bool(p.feasible)
    assert p.edges[0] != p.edges[1]  # one contact on each rear face
    np.testing.assert_allclose(p.points[0], p.points[1] * np.array([-1, 1]), atol=1e-14)
    np.testing.assert_allclose(p.normals[0] @ np.array([0, 1.0]), math.cos(math.pi / 6), atol=1e-12)
    # single-face intervals miss this pair (it straddles the rear vertex) ...
    lo, hi, ok = face_direction_intervals(hexa, 0.7)
    covers0 = np.asarray(ok) & (np.asarray(lo) < -1e-9) & (np.asarray(hi) > 1e-9)
    assert not covers0.any()
    # ... and the general check finds it
    assert float(cone_margin(hexa, 0.0, 0.7)) > 0


def test_hexagon_flat_rear_avoids_vertices():
    hexa = regular_polygon(6, 1.0, rotation=0.0)  # rear face y = −√3/2, |x| ≤ 1/2
    # lateral half-width W = 1 (vertices at x = ±1), desired w = 0.5 lands on a corner
    p = pushing_points(hexa, 0.0, 0.3)
    assert bool(p.feasible) and bool(p.clear)
    dist = np.min(np.linalg.norm(np.asarray(p.points)[:, None] - np.asarray(hexa)[None], axis=-1))
    assert dist >= 0.02 - 1e-12
    np.testing.assert_allclose(p.points[:, 1], [-math.sqrt(3) / 2] * 2, atol=1e-12)
    assert 0.4 < float(p.w) < 0.5  # closest clear feasible offset
    # with enough friction a slanted face (60° off) is allowed and w = 0.5 is still a corner
    assert float(cone_margin(hexa, 0.0, 0.3)) == pytest.approx(1 - 1 / math.sqrt(1.09), abs=1e-12)


def test_rear_contact_line_entry():
    pt, i, n_in = rear_contact(BOX, 0.0, 0.1)
    np.testing.assert_allclose(pt, [0.1, -0.4], atol=1e-15)
    assert int(i) == 0
    pt, i, _ = rear_contact(BOX, math.pi / 2, 0.1)  # moving along −x: rear face x = +a
    assert int(i) == 1
    np.testing.assert_allclose(pt[0], 0.5, atol=1e-15)


def test_jit_vmap_grad():
    f = jax.jit(jax.vmap(lambda d, mu: pushing_points(BOX, d, mu), in_axes=(0, None)))
    deltas = jnp.linspace(-0.3, 0.3, 5)
    out = f(deltas, 0.5)
    assert out.points.shape == (5, 2, 2) and out.feasible.shape == (5,)
    assert bool(jnp.all(out.feasible))
    # infeasible under jit is a flag, not an exception
    out = f(jnp.array([math.radians(43.0), math.radians(80.0)]), 0.1)
    assert not bool(jnp.any(out.feasible))
    # vmap over polygons of the same size
    polys = jnp.stack([box_polygon(0.5, 0.4), box_polygon(0.3, 0.6)])
    m = jax.jit(jax.vmap(lambda P: cone_margin(P, 0.2, 0.5)))(polys)
    np.testing.assert_allclose(m, math.cos(0.2) - 1 / math.sqrt(1.25), atol=1e-12)
    # d(margin)/dδ on one face is −sin(δ − ψ)
    g = jax.jit(jax.grad(lambda d: cone_margin(BOX, d, 0.5)))(0.2)
    assert float(g) == pytest.approx(-math.sin(0.2), abs=1e-9)
    g = jax.jit(jax.grad(lambda d: pushing_points(BOX, d, 0.5).r[0, 1]))(0.0)
    assert np.isfinite(float(g))


def test_input_validation():
    with pytest.raises(ValueError, match="polygon"):
        pushing_points(jnp.ones((4, 3)), 0.0, 0.5)
    with pytest.raises(ValueError, match="delta"):
        pushing_points(BOX, jnp.zeros(2), 0.5)
    with pytest.raises(ValueError, match="mu_c"):
        cone_margin(BOX, 0.0, jnp.ones(2))
    with pytest.raises(ValueError, match="counter-clockwise"):
        pushing_points(BOX[::-1], 0.0, 0.5)
    with pytest.raises(ValueError, match="inside"):
        pushing_points(BOX + 1.0, 0.0, 0.5)


# A box, the shapes of the shapes sweep and an irregular pentagon (CCW, G inside).
GRID_POLYGONS = {
    "box": BOX,
    "triangle": regular_polygon(3, 0.6),
    "pentagon": regular_polygon(5, 0.5, 0.3),
    "bar": box_polygon(1.5, 0.1),
    "irregular": jnp.array([[0.5, -0.3], [0.7, 0.4], [-0.2, 0.6], [-0.6, -0.1], [0.0, -0.5]]),
}


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_cone_margins_are_cone_margin_at_each_direction(dtype):
    # The fused form that the direction search of (22) evaluates over its grid gives cone_margin's
    # values to rounding (its operations are the same; XLA fuses the mapped form differently, an ulp).
    grid = jnp.linspace(-jnp.pi, jnp.pi, 720, endpoint=False, dtype=dtype)
    mapped = jax.jit(lambda P, g, mu, wf: jax.vmap(lambda d: cone_margin(P, d, mu, width_fraction=wf))(g))
    fused = jax.jit(lambda P, g, mu, wf: cone_margins(P, g, mu, width_fraction=wf))
    eps = float(jnp.finfo(dtype).eps)
    for name, poly in GRID_POLYGONS.items():
        poly = jnp.asarray(poly, dtype)
        for mu, wf in ((0.3, 0.5), (1.2, 0.9)):
            a, b = mapped(poly, grid, mu, wf), fused(poly, grid, mu, wf)
            assert b.shape == grid.shape and b.dtype == dtype
            np.testing.assert_allclose(b, a, rtol=0, atol=8 * eps, err_msg=f"{name}, mu {mu}, fraction {wf}")
            if mu < 1:  # a narrow cone: the comparison covers admissible and inadmissible directions
                assert float(jnp.min(a)) < 0 < float(jnp.max(a)), name
    # a desired offset w (clipped to the half-width), a coarse grid of offsets and a wide vertex clearance,
    # where each candidate and the clearance decide some directions' margins
    for name in ("irregular", "triangle"):
        poly = jnp.asarray(GRID_POLYGONS[name], dtype)
        for kw in (
            {"w": 0.05},
            {"w": 10.0},
            {"w": 0.31, "n_candidates": 3, "vertex_clearance": 0.3},
            {"n_candidates": 5, "vertex_clearance": 0.6},
        ):
            a = jax.vmap(lambda d: cone_margin(poly, d, 0.6, **kw))(grid)
            np.testing.assert_allclose(cone_margins(poly, grid, 0.6, **kw), a, rtol=0, atol=8 * eps, err_msg=f"{name} {kw}")


def test_cone_margins_unrolled_is_the_loop_to_an_ulp():
    # run.direction_search = "unrolled" writes the offsets' loop out: the same operations, the values to an ulp
    # (XLA compiles the written-out loop as one program and may contract its products and sums differently)
    grid = jnp.linspace(-jnp.pi, jnp.pi, 160, endpoint=False, dtype=jnp.float32)
    for name in ("irregular", "triangle"):
        poly = jnp.asarray(GRID_POLYGONS[name], jnp.float32)
        loop = jax.jit(lambda P, g: cone_margins(P, g, 0.6, n_candidates=9))(poly, grid)
        unrolled = jax.jit(lambda P, g: cone_margins(P, g, 0.6, n_candidates=9, unroll=True))(poly, grid)
        assert float(jnp.min(loop)) < 0 < float(jnp.max(loop)), name
        np.testing.assert_allclose(
            np.asarray(unrolled), np.asarray(loop), rtol=0, atol=float(jnp.finfo(jnp.float32).eps), err_msg=name
        )


def test_cone_margins_input_validation():
    with pytest.raises(ValueError, match="deltas must have shape"):
        cone_margins(BOX, jnp.zeros((3, 2)), 0.5)
    with pytest.raises(ValueError, match="n_candidates"):
        cone_margins(BOX, jnp.zeros(3), 0.5, n_candidates=0)
