"""Tilting moment of the arm about its base joint (paper eq 1, 4-6), normalised by g."""

import jax.numpy as jnp

from .arm import PlanarArm
from .kinematics import com_positions


def moment_coefficients(arm: PlanarArm):
    """A_i = M_i l_Gi + (sum_{k>i} M_k) l_i, and A_n = M_n l_Gn (eq 5)."""
    masses_beyond = jnp.cumsum(arm.link_masses[..., ::-1], -1)[..., ::-1] - arm.link_masses
    return arm.link_masses * arm.com_offsets + masses_beyond * arm.link_lengths


def tilting_moment(arm: PlanarArm, q):
    """eta(q) = sum_i A_i cos q_i (eq 6), in kg m (multiply by g for N m)."""
    return jnp.sum(moment_coefficients(arm) * jnp.cos(q), -1)


def tilting_moment_direct(arm: PlanarArm, q):
    """eta as the plain sum of M_i x_Gi (eq 1 in the plane): the reference for eq 4-6."""
    return jnp.sum(arm.link_masses * com_positions(arm, q)[..., 0], -1)
