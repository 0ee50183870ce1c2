"""Angle conventions shared by planar and spatial arms."""

import jax.numpy as jnp


def wrap_angle(a):
    """Wrap to [-pi, pi)."""
    return (a + jnp.pi) % (2 * jnp.pi) - jnp.pi


def angle_gap(a):
    """|wrap_angle(a)|, in [0, pi], by rounding to whole turns: no floating-point modulo,
    which XLA:CPU does not vectorise (10x slower in the warm starts' posture comparisons)."""
    return jnp.abs(a - 2 * jnp.pi * jnp.round(a / (2 * jnp.pi)))
