"""Planar forward kinematics (paper eq 2) and angle conventions.

All functions take absolute link angles q (shape (..., n), from the x-axis) unless named
otherwise, and broadcast over leading batch axes.
"""

import jax.numpy as jnp

from .arm import PlanarArm


def forward_kinematics(arm: PlanarArm, q):
    """End-effector position P = sum_i l_i (cos q_i, sin q_i), shape (..., 2) (eq 2)."""
    return jnp.stack([jnp.sum(arm.link_lengths * jnp.cos(q), -1),
                      jnp.sum(arm.link_lengths * jnp.sin(q), -1)], -1)


def joint_positions(arm: PlanarArm, q):
    """Positions of the base joint, every joint and the tip: shape (..., n + 1, 2)."""
    steps = arm.link_lengths[..., None] * jnp.stack([jnp.cos(q), jnp.sin(q)], -1)
    zero = jnp.zeros_like(steps[..., :1, :])
    return jnp.concatenate([zero, jnp.cumsum(steps, -2)], -2)


def com_positions(arm: PlanarArm, q):
    """Centre of mass G_i of every link, shape (..., n, 2)."""
    proximal = joint_positions(arm, q)[..., :-1, :]
    direction = jnp.stack([jnp.cos(q), jnp.sin(q)], -1)
    return proximal + arm.com_offsets[..., None] * direction


def jacobian(arm: PlanarArm, q):
    """dP/dq, shape (..., 2, n): column i is l_i (-sin q_i, cos q_i)."""
    return jnp.stack([-arm.link_lengths * jnp.sin(q), arm.link_lengths * jnp.cos(q)], -2)


def absolute_to_relative(q):
    """theta_1 = q_1, theta_i = q_i - q_{i-1} (joint angles of a real arm)."""
    return jnp.concatenate([q[..., :1], jnp.diff(q, axis=-1)], -1)


def relative_to_absolute(theta):
    return jnp.cumsum(theta, -1)
