"""The ideal plant's non-holonomic point (ideal_step's pivot_y): G (the paper) or the contact line."""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp
import numpy as np
import pytest

from pushvs_jax.control import box_polygon, pushing_points
from pushvs_jax.sim.ideal import IdealState, faces_of, ideal_step
from pushvs_jax.sim.scene import direction


def _setup(delta=0.0):
    poly = box_polygon(0.5, 0.4)
    pp = pushing_points(poly, delta, 0.6)
    faces = faces_of(poly, pp.edges, delta)
    st = IdealState(pose=jnp.array([1.0, -3.0, 0.3]), heading=jnp.full((2,), 0.3 + delta), r=pp.r)
    return st, faces


def test_pivot_zero_is_the_paper_plant():
    st, faces = _setup()
    a, ia = ideal_step(st, 0.0, jnp.array([0.2, 0.3]), jnp.zeros(2), faces, 0.02)
    b, ib = ideal_step(st, 0.0, jnp.array([0.2, 0.3]), jnp.zeros(2), faces, 0.02, pivot_y=0.0)
    for x, y in zip(jax.tree.leaves((a, ia)), jax.tree.leaves((b, ib))):
        np.testing.assert_array_equal(x, y)


def test_contact_line_pivot_no_contact_slip_and_sideways_centre():
    """Robots heading along d, pivot on the contact line: the contacts do not slide along the face, and
    G moves sideways at pivot_y * omega (to the right of d) while the pivot moves along d."""
    st, faces = _setup()
    pivot = float(jnp.mean(st.r[:, 1]))
    speed = jnp.array([0.2, 0.3])
    nxt, info = ideal_step(st, 0.0, speed, jnp.zeros(2), faces, 1e-4, pivot_y=pivot)
    np.testing.assert_allclose(nxt.r, st.r, atol=1e-15)
    th = float(st.pose[2])
    d = np.asarray(direction(th))
    e = np.array([d[1], -d[0]])
    vel = (np.asarray(nxt.pose[:2]) - np.asarray(st.pose[:2])) / 1e-4
    assert float(info.w_obj) == pytest.approx(0.1 / 0.5, rel=1e-12)
    assert vel @ e == pytest.approx(pivot * float(info.w_obj), rel=1e-3)
    assert vel @ d == pytest.approx(float(info.v_obj), rel=1e-3)
    # With G as the pivot the same commands slide the contacts at -r_y omega.
    nxt0, _ = ideal_step(st, 0.0, speed, jnp.zeros(2), faces, 1e-4)
    assert np.all(np.abs(np.asarray(nxt0.r - st.r)[:, 0]) > 1e-7)
