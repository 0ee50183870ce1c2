"""Angle conventions shared by planar and spatial arms."""

import jax.numpy as jnp


def wrap_angle(a):
    """Wrap to [-pi, pi)."""
    return (a + jnp.pi) % (2 * jnp.pi) - jnp.pi
