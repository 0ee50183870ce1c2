"""The primal-dual interior point's rules, shared by the planar and spatial solvers wherever
an arm has joint limits (the IPOPT scheme without its filter and line search).

The log barrier -mu sum log c_j of the slacks c >= 0 is added to the Lagrangian of eq 7;
Newton runs on the perturbed KKT conditions grad L - G^T z = 0, h = 0, z_j c_j = mu. The
barrier parameter falls superlinearly each time the subproblem is solved to MU_SOLVED mu
(`next_barrier`), steps keep c > 0 and z > 0 (`fraction_to_boundary`) and z_j c_j stays
within a factor Z_SPREAD of mu (`clip_multipliers`).
"""

import jax
import jax.numpy as jnp

MU_DECREASE, MU_POWER, MU_SOLVED = 0.2, 1.5, 10.0  # IPOPT's kappa_mu, theta_mu, kappa_eps
Z_SPREAD = 1e10  # z_j c_j is kept within [mu / spread, mu * spread] (IPOPT's kappa_Sigma)
TWO_PI = 2 * jnp.pi
ACTIVE_TOL = 1e-6  # rad: a limit this close to a solution is active (`active_in_limits`)


def next_barrier(mu_rel, error_at_mu, tol):
    """mu / moment_scale for the next step: decreased (min(0.2 mu, mu^1.5), not below tol / 10)
    once the barrier subproblem is solved, i.e. its scaled KKT error is <= MU_SOLVED mu."""
    solved = error_at_mu <= MU_SOLVED * mu_rel
    return jnp.where(solved, jnp.maximum(tol / 10, jnp.minimum(MU_DECREASE * mu_rel,
                                                               mu_rel ** MU_POWER)), mu_rel)


def boundary_tau(mu_rel):
    """The fraction-to-boundary parameter tau = max(0.99, 1 - mu)."""
    return jnp.maximum(0.99, 1.0 - mu_rel)


def fraction_to_boundary(value, step, tau):
    """Largest alpha in (0, 1] with value + alpha step >= (1 - tau) value (value > 0)."""
    ratio = jnp.where(step < 0, -tau * value / jnp.where(step < 0, step, -1.0), jnp.inf)
    return jnp.minimum(1.0, jnp.min(ratio, initial=jnp.inf))


def halve_until(alpha, ok, halvings: int = 30):
    """The step alpha halved until ok(alpha) (at most `halvings` times): constraints that
    are nonlinear in the step may be violated where their linearisation is not."""
    return jax.lax.while_loop(lambda s: ~ok(s[0]) & (s[1] < halvings),
                              lambda s: (0.5 * s[0], s[1] + 1), (alpha, 0))[0]


def clip_multipliers(z, mu, slack, mask):
    """Bound multipliers with z_j c_j within [mu / Z_SPREAD, mu Z_SPREAD]; 0 where unset."""
    return jnp.where(mask, jnp.clip(z, mu / (Z_SPREAD * slack), Z_SPREAD * mu / slack), 0.0)


def into_box(theta, lo, hi, margin):
    """Joint angles (..., n) strictly inside [lo, hi]: each theta_i is shifted by a multiple of
    2 pi to the representative nearest to [lo_i, hi_i], then clipped at least
    min(margin, (hi_i - lo_i) / 4) inside; joints with no limit at all are wrapped to
    [-pi, pi). The posture need not reach its target any more."""
    fin_lo, fin_hi = jnp.isfinite(lo), jnp.isfinite(hi)
    safe_lo, safe_hi = jnp.where(fin_lo, lo, 0.0), jnp.where(fin_hi, hi, 0.0)
    above = safe_lo + jnp.mod(theta - safe_lo, TWO_PI)  # representative in [lo, lo + 2 pi)
    # above hi: take the nearer of hi (from above) and lo (from below, one turn down)
    above = jnp.where((above > hi) & (above - hi > safe_lo - (above - TWO_PI)),
                      above - TWO_PI, above)
    below = safe_hi - jnp.mod(safe_hi - theta, TWO_PI)  # representative in (hi - 2 pi, hi]
    inside = (fin_lo | fin_hi) & (theta >= lo) & (theta <= hi)  # its own nearest (range >= 2 pi)
    theta = jnp.where(inside, theta, jnp.where(fin_lo, above, jnp.where(
        fin_hi, below, (theta + jnp.pi) % TWO_PI - jnp.pi)))
    inset = jnp.minimum(margin, (hi - lo) / 4)
    return jnp.clip(theta, lo + inset, hi - inset)


def uniform_in_limits(key, limits, n_seeds):
    """Joint angles (n_seeds, n) uniform over the limits (n, 2): over [lo, hi] (at most a 2 pi
    window from lo), from lo or up to hi over 2 pi where one side is unset, and over
    [-pi, pi] where both are."""
    lo, hi = limits[:, 0], limits[:, 1]
    start = jnp.where(jnp.isfinite(lo), lo, jnp.where(jnp.isfinite(hi), hi - TWO_PI, -jnp.pi))
    width = jnp.minimum(hi - start, TWO_PI)
    return jax.random.uniform(key, (n_seeds, limits.shape[0]), minval=start, maxval=start + width)


def free_joints(limits):
    """(n,) bool: joints with neither limit (returned wrapped to [-pi, pi))."""
    return ~jnp.isfinite(limits[:, 0]) & ~jnp.isfinite(limits[:, 1])


def active_in_limits(theta, limits, tol):
    """Which limits the joint angles theta (..., n) meet: (..., n, 2) bool [lower, upper],
    where a finite bound lies within tol rad."""
    return jnp.isfinite(limits) & (jnp.abs(jnp.asarray(theta)[..., None] - limits) <= tol)
