"""Synthetic scenes for the tests: a box seen by a pinhole camera (ground truth side)."""

from __future__ import annotations

import numpy as np
import jax.numpy as jnp

from pushvs_jax.sim.camera import look_at, project

HALF = np.array([0.5, 0.4])  # the default box, 1.0 x 0.8 m
TOP_Z = 0.5
L_WORLD = float(np.sqrt(4 * HALF[0] * HALF[1]))


def box_outline(n=4, half=HALF):
    """Top-face features in the body frame, CCW from the rear-left corner.

    n=4: corners; n=8: corners and edge midpoints, in boundary order.
    """
    a, b = half
    c = np.array([[-a, -b], [a, -b], [a, b], [-a, b]])
    if n == 4:
        return c
    mid = (c + np.roll(c, -1, axis=0)) / 2
    out = np.empty((8, 2))
    out[0::2], out[1::2] = c, mid
    return out


def features_world(pose, n=4, half=HALF, z=TOP_Z):
    x, y, th = pose
    c, s = np.cos(th), np.sin(th)
    P = box_outline(n, half) @ np.array([[c, s], [-s, c]]) + [x, y]
    return np.c_[P, np.full(len(P), z)]


def true_state(pose, delta=0.0):
    """(rho, alpha, phi) of the object at pose for the direction delta, target at 0."""
    x, y, th = pose
    rho = np.hypot(x, y)
    beta = np.arctan2(x, -y)
    alpha = np.angle(np.exp(1j * (th + delta - beta)))
    return rho, alpha, th


def camera(eye, target=(0.0, -4.0, 0.0), focal=1000.0, width=1280, height=960, cx=None, cy=None, dtype=jnp.float64):
    return look_at(jnp.asarray(eye, dtype), jnp.asarray(target, dtype), focal_px=jnp.asarray(focal, dtype),
                   width=width, height=height, cx=cx, cy=cy)


def observe_px(cam, pose, n=4, dtype=np.float64):
    px, vis = project(cam, jnp.asarray(features_world(pose, n), cam.R.dtype))
    return np.asarray(px, dtype), np.asarray(vis)


def random_camera(rng, dtype=jnp.float64):
    """A camera above the floor looking at the workspace (the paper's kind of set-up)."""
    height = rng.uniform(5, 14)
    dist = rng.uniform(6, 16)
    yaw = rng.uniform(-0.6, 0.6)
    target = np.array([rng.uniform(-1.5, 1.5), rng.uniform(-6, -2), 0.0])
    eye = target + np.array([dist * np.sin(yaw), -dist * np.cos(yaw), height])
    return camera(eye, target, focal=rng.uniform(700, 1500), cx=640 + rng.uniform(-60, 60),
                  cy=480 + rng.uniform(-60, 60), dtype=dtype)


def wrap(a):
    return np.angle(np.exp(1j * np.asarray(a)))
