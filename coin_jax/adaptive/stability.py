"""Tip-over stability of the mobile base (paper III.A): eq 20 margin, eq 21 displacement,
eq 22-23 inertial disturbances. Pure JAX; every function broadcasts over leading batch axes.

Conventions (docs/design.md): x forward, y up, z lateral (= x cross y), gravity along -y. Moments
and forces are normalised by g (moments in kg m, forces in kg-force); accelerations are in
m/s^2 and are divided by `GRAVITY` where they become moments.

The paper's frame 0 sits on the tipping axis; coin_jax's arm frame has its origin at the arm's
base joint, so every lever arm below is taken from `pivot`, the front contact, in that frame.
Moments are 3-vectors, as in eq 1 and 20, but a planar robot tips about the lateral axis
through the front contact, so only their z-component matters: a positive z-moment about the
pivot presses the rear wheel down (stabilising), a negative one lifts it (tilting).
"""

import jax.numpy as jnp

GRAVITY = 9.81      # m/s^2
G_HAT = (0.0, -1.0, 0.0)  # gravity per unit g (eta normalised by g)
Z_HAT = (0.0, 0.0, 1.0)   # the tipping axis direction: moments are measured about +z


def skew(v):
    """The cross-product matrix v~ with v~ w = v x w, shape (..., 3, 3)."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    o = jnp.zeros_like(x)
    return jnp.stack([jnp.stack([o, -z, y], -1), jnp.stack([z, o, -x], -1),
                      jnp.stack([-y, x, o], -1)], -2)


def planar_to_3d(v):
    """(..., 2) in the x-y plane -> (..., 3) with z = 0."""
    return jnp.concatenate([v, jnp.zeros_like(v[..., :1])], -1)


def rotation_z(angle):
    """0R_n for a planar frame turned by `angle` about z, shape (..., 3, 3)."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    o, i = jnp.zeros_like(c), jnp.ones_like(c)
    return jnp.stack([jnp.stack([c, -s, o], -1), jnp.stack([s, c, o], -1),
                      jnp.stack([o, o, i], -1)], -2)


def base_moment(base_mass, base_com, pivot, eta_b=None):
    """Stabilising side of eq 20: M0 0l_c0 x 0g + 0eta_b about the pivot, (..., 3).

    base_com, pivot: (..., 2) in the arm frame; eta_b: (..., 3) external moment on the base
    (the base's own inertial moment, `base_inertial_moment`, enters here).
    """
    lever = planar_to_3d(base_com - pivot)
    m = jnp.asarray(base_mass)[..., None] * jnp.cross(lever, jnp.asarray(G_HAT))
    return m if eta_b is None else m + eta_b


def arm_moment(link_masses, com_positions, pivot, eta_ext=None):
    """Eq 1 about the pivot: sum_i (G_i - pivot) x M_i g + eta_ext, (..., 3).

    com_positions: (..., n, 2) link centres of mass G_i in the arm frame; eta_ext: (..., 3),
    the summed external moments of eq 22 (e.g. `inertial_moment`).
    """
    lever = planar_to_3d(com_positions - pivot[..., None, :])
    m = jnp.sum(link_masses[..., None] * jnp.cross(lever, jnp.asarray(G_HAT)), -2)
    return m if eta_ext is None else m + eta_ext


def wrench_moment(tip, pivot, frame_angle, force_n, moment_n=None):
    """Eq 20's [dP~ 0R_n, 0R_n] [nF_eff; n eta_eff] about the pivot, (..., 3).

    tip: (..., 2) end-effector position dP in the arm frame; frame_angle: orientation of frame
    n (the last link's absolute angle); force_n, moment_n: (..., 3) the sensor's wrench in
    frame n (kg-force, kg m).
    """
    r = rotation_z(frame_angle)
    m = jnp.cross(planar_to_3d(tip - pivot), jnp.einsum("...ij,...j->...i", r, force_n))
    return m if moment_n is None else m + jnp.einsum("...ij,...j->...i", r, moment_n)


def stability_margin(base_m, arm_m, wrench_m):
    """Eq 20 as a scalar: stabilising minus tilting moment about the tipping axis (kg m).

    stabilising = z . (M0 l_c0 x g + eta_b);  tilting = -z . (eta(q) + [dP~R, R][F; eta_eff]).
    The robot tips over when the margin is negative; eq 20 holds when margin > delta_eta.
    """
    z = jnp.asarray(Z_HAT)
    return jnp.sum(base_m * z, -1) + jnp.sum((arm_m + wrench_m) * z, -1)


def condition_holds(margin, delta_eta):
    """Eq 20: stabilising - delta_eta > tilting."""
    return margin > delta_eta


# ----------------------------------------------------------------------------- eq 21
def min_norm_lever_arm(force, moment):
    """Eq 21 without the inverse: the lever arm r of smallest norm with r x F = moment.

    F~ is rank 2 (F~ F = 0), so eq 21 has no inverse; the system r x F = c is solvable iff
    c is orthogonal to F, and then r = (F x c)/|F|^2 is its minimum-norm solution (any
    r + s F also solves it). For a planar F and a z-moment c this always holds, so the
    result is exact. A zero force returns r = 0 (nothing to balance with).
    """
    f2 = jnp.sum(force * force, -1, keepdims=True)
    safe = jnp.where(f2 > 0, f2, 1.0)
    return jnp.where(f2 > 0, jnp.cross(force, moment) / safe, 0.0)


def balancing_displacement(margin, delta_eta, force_0):
    """Scalar balance about the tipping axis: the forward base travel d that makes the margin
    delta_eta exactly, the arm's moment held fixed (eq 21's assumption).

    The object stays put, so moving the base forward by d moves the load's point of
    application by -d x relative to the pivot and changes the margin by
    z . (-d x) x F = -d F_y. Hence d = (margin - delta_eta) / F_y (F_y < 0 for a weight).
    A load with F_y = 0 cannot be balanced by moving along x: d = 0.
    """
    fy = force_0[..., 1]
    ok = jnp.abs(fy) > 0
    return jnp.where(ok, (margin - delta_eta) / jnp.where(ok, fy, 1.0), 0.0)


# ----------------------------------------------------------------------------- eq 22-23
def second_difference(x_k, x_km1, x_km2, period):
    """Backward (causal) finite difference (x_k - 2 x_{k-1} + x_{k-2}) / T^2: what a
    controller sampling absolute encoders at period T can compute (Fig 8). It is the central
    second derivative at t_{k-1}: O(T^2) there, O(T) as an estimate at t_k."""
    return (x_k - 2 * x_km1 + x_km2) / period ** 2


def rod_inertia(link_masses, link_lengths):
    """I_Gi about the lateral axis for slender uniform rods, M l^2 / 12 (kg m^2): the arm
    model carries no inertia, so this is the assumption of the inertial terms."""
    return link_masses * link_lengths ** 2 / 12


def inertial_moment_linear(link_masses, com_positions, pivot, com_accel, base_accel):
    """Eq 23, per link: M_i d_Gi x (a_Gi + a_b), (..., n, 3), in kg m^3/s^2 (not normalised).

    com_positions, com_accel: (..., n, 2) in the base frame (a_Gi relative to the base);
    base_accel: (..., 2) the base's acceleration (what an IMU reads once gravity is removed).
    """
    lever = planar_to_3d(com_positions - pivot[..., None, :])
    accel = planar_to_3d(com_accel + base_accel[..., None, :])
    return link_masses[..., None] * jnp.cross(lever, accel)


def inertial_moment_angular(link_inertia, angle_accel):
    """Eq 23, per link: I_Gi q''_i about z for revolute joints, (..., n, 3). In the plane the
    rotation 0R_{i-1} leaves the z-axis fixed and q_i is the absolute angle, so the term is
    I_Gi q''_i z."""
    v = link_inertia * angle_accel
    return jnp.stack([jnp.zeros_like(v), jnp.zeros_like(v), v], -1)


def inertial_moment(link_masses, link_inertia, com_positions, pivot, com_accel, base_accel,
                    angle_accel):
    """eta_ext of eq 22 summed over the links (eta_per = 0), normalised by g, (..., 3).

    Sign: eq 23 is the rate of change of the links' angular momentum about the pivot; the
    d'Alembert inertial moment that adds to the gravity moment of eq 1 is its negative, so
    a base accelerating forward presses the rear down and a braking one tilts the robot.
    """
    lin = inertial_moment_linear(link_masses, com_positions, pivot, com_accel, base_accel)
    ang = inertial_moment_angular(link_inertia, angle_accel)
    return -jnp.sum(lin + ang, -2) / GRAVITY


def base_inertial_moment(base_mass, base_com, pivot, base_accel):
    """The base's own d'Alembert moment -M0 l_c0 x a_b / g (kg m, (..., 3)), passed to
    `base_moment` as eta_b (the paper's external moment on the base)."""
    lever = planar_to_3d(base_com - pivot)
    return -jnp.asarray(base_mass)[..., None] * jnp.cross(lever, planar_to_3d(base_accel)) \
        / GRAVITY
