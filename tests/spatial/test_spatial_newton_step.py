"""The structured spatial Newton step against the dense step it replaced, finite-difference KKT checks, and flat (wrist-roll) joints.

The reference is the dense solver of commit 0237a93 copied below (its closed-form
derivatives with (n, 3, 3) suffix sums, SVD of J, eigvalsh of Z^T W Z, an (n+3) LU), so it
shares no code with the solver under test but FK (`joint_frames`, tested against matrix
exponentials in test_spatial.py), `moment_scale` and the interior point's rules
(`core.interior`).

Compile budget: one lane count (LANES) and three joint counts (4, 7, 11) for both solvers, the
chains batched along the lanes (chain arrays are traced), and one 5-joint wrist-roll chain."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from coin_jax import spatial as sp
from coin_jax import Solution, SolverOptions, Status, wrap_angle
from coin_jax.core.solution import COLD_MU0, MULTISTART_OPTIONS
from coin_jax.core.interior import (MU_DECREASE as _MU_DECREASE, MU_POWER as _MU_POWER,
                                    MU_SOLVED as _MU_SOLVED, Z_SPREAD as _Z_SPREAD, into_box)
from coin_jax.core.interior import fraction_to_boundary as _fraction_to_boundary
from coin_jax.spatial import newton as snewton

ETA_TOL = 1e-8          # x moment_scale: same optimum as the reference
Q_TOL = 1e-6            # rad, wrapped: same posture as the reference
FD_TOL = 1e-6           # x moment_scale: central-difference gradient of L at an optimum
FD_STEP = 1e-5          # rad
H_TOL = 1e-9            # m: |h| at a converged task
EIG_TOL = 1e-12         # x max |entry|: `_min_eig` against eigvalsh
LANES = 24              # tasks per batch: one compiled shape per joint count
# random and perturbed starts, so the multistart's barrier: from WARM_MU0 one far start of n = 4
# presses into its limits until the dense step overflows (nonfinite), where ours refuses that
# step (singular, the module doc of spatial/newton.py)
OPTIONS = SolverOptions(tol=1e-10, max_iter=40, max_step=0.5, mu0=COLD_MU0)
# random starts, as the multistart's: from the warm barrier 11 of the 2,304 wide-block lanes
# converged where the plain vmap's did not, or the reverse (round-off grows on the way in)
RANDOM_START = SolverOptions(mu0=COLD_MU0)
NAME = "random"         # one name: names are static pytree metadata


# ------------------------------------------------------------ the dense reference (0237a93)
def _ref_derivatives(chain, q, lam, target, axis):
    rots, origins = sp.joint_frames(chain, q)
    a = jnp.einsum("nij,nj->ni", rots, chain.axes)
    coms = origins + jnp.einsum("nij,nj->ni", rots, chain.link_coms)
    tip = origins[-1] + rots[-1] @ chain.tip_xyz
    w = jnp.cross(jnp.array([0.0, 1.0, 0.0]), axis.direction)
    c = chain.link_masses[:, None] * w
    c_tip = lam + jnp.cross(axis.direction, chain.tip_force)
    s_link = jnp.einsum("ni,nj->nij", coms, c).at[-1].add(jnp.outer(tip, c_tip))
    f_link = c.at[-1].add(c_tip)
    s_j = jnp.cumsum(s_link[::-1], 0)[::-1]
    f_j = jnp.cumsum(f_link[::-1], 0)[::-1]
    m_j = jnp.stack([s_j[:, 1, 2] - s_j[:, 2, 1], s_j[:, 2, 0] - s_j[:, 0, 2],
                     s_j[:, 0, 1] - s_j[:, 1, 0]], -1)
    grad = jnp.sum(a * (m_j - jnp.cross(origins, f_j)), -1)
    b = jnp.einsum("nij,nj->ni", s_j, a) - origins * jnp.sum(a * f_j, -1)[:, None]
    t = jnp.trace(s_j, axis1=1, axis2=2) - jnp.sum(origins * f_j, -1)
    u = a @ b.T - (a @ a.T) * t[None, :]
    hess = jnp.triu(u) + jnp.triu(u, 1).T
    jac = jnp.cross(a, tip - origins).T
    return grad, hess, target - tip, jac


def _ref_bounds(chain):
    lo, hi = chain.joint_limits[:, 0], chain.joint_limits[:, 1]
    mask = jnp.concatenate([jnp.isfinite(lo), jnp.isfinite(hi)])
    return jnp.where(mask, jnp.concatenate([lo, -hi]), 0.0), mask


def _ref_slack(q, b, mask):
    return jnp.where(mask, jnp.concatenate([q, -q]) - b, 1.0)


def _ref_force(v):
    n = v.shape[0] // 2
    return v[:n] - v[n:]


def _ref_free(chain):
    return ~jnp.isfinite(chain.joint_limits[:, 0]) & ~jnp.isfinite(chain.joint_limits[:, 1])


def _ref_errors(chain, grad, h, z, slack, mask, mu):
    scale, reach = sp.moment_scale(chain)
    base = jnp.maximum(jnp.max(jnp.abs(grad - _ref_force(z))) / scale, jnp.max(jnp.abs(h)) / reach)
    return jnp.maximum(base, jnp.max(jnp.where(mask, jnp.abs(z * slack - mu), 0.0)) / scale)


def _ref_step(chain, target, axis, options, bounds, st):
    q, lam, z, mu_rel, res, it, singular, active = st
    n = chain.n
    b, mask = bounds
    scale_m, _ = sp.moment_scale(chain)
    grad, hess, h, jac = _ref_derivatives(chain, q, lam, target, axis)
    slack = _ref_slack(q, b, mask)
    solved = _ref_errors(chain, grad, h, z, slack, mask, mu_rel * scale_m) <= _MU_SOLVED * mu_rel
    mu_rel = jnp.where(solved, jnp.maximum(options.tol / 10, jnp.minimum(
        _MU_DECREASE * mu_rel, mu_rel ** _MU_POWER)), mu_rel)
    mu = mu_rel * scale_m
    sigma = jnp.where(mask, z / slack, 0.0)
    hess = hess + jnp.diag(sigma[:n] + sigma[n:])
    grad = grad - _ref_force(jnp.where(mask, mu / slack, 0.0))
    _, sv, vt = jnp.linalg.svd(jac, full_matrices=True)
    z_basis = vt[3:].T
    lam_min = jnp.linalg.eigvalsh(z_basis.T @ hess @ z_basis)[0]
    shift = jnp.where(lam_min > 0, 0.0, 1e-2 * scale_m - 2.0 * lam_min)
    hess = hess + shift * jnp.eye(n)
    kkt = jnp.block([[hess, jac.T], [jac, jnp.zeros((3, 3))]])
    rhs = jnp.concatenate([-grad, h])
    x = jnp.linalg.solve(kkt, rhs)
    bad = jnp.linalg.norm(kkt @ x - rhs) > 1e-8 * (jnp.linalg.norm(kkt) * jnp.linalg.norm(x)
                                                   + jnp.linalg.norm(rhs))
    singular = (sv[-1] <= 1e-10 * sv[0]) | ~jnp.all(jnp.isfinite(x)) | bad
    x = jnp.where(singular, 0.0, x)
    dq, dlam = x[:n], x[n:]
    g_dq = jnp.where(mask, jnp.concatenate([dq, -dq]), 0.0)
    dz = jnp.where(mask, mu / slack - z - sigma * g_dq, 0.0)
    tau = jnp.maximum(0.99, 1.0 - mu_rel)
    alpha = jnp.minimum(1.0, options.max_step / jnp.maximum(jnp.max(jnp.abs(dq)),
                                                          jnp.finfo(dq.dtype).tiny))
    alpha = jnp.minimum(alpha, _fraction_to_boundary(slack, g_dq, tau))
    alpha_z = _fraction_to_boundary(jnp.where(mask, z, 1.0), dz, tau)
    q, lam = q + alpha * dq, lam + alpha * dlam
    slack = _ref_slack(q, b, mask)
    z = jnp.where(mask, jnp.clip(z + alpha_z * dz, mu / (_Z_SPREAD * slack),
                                 _Z_SPREAD * mu / slack), 0.0)
    grad, _, h, _ = _ref_derivatives(chain, q, lam, target, axis)
    return (q, lam, z, mu_rel, _ref_errors(chain, grad, h, z, slack, mask, 0.0), it + 1,
            singular, active)


def _ref_reduced_min_eig(hess, jac, active, scale):
    jac = jnp.where(active, 0.0, jac)
    hess = jnp.where(active[:, None] | active[None, :], jnp.diag(jnp.where(active, scale, 0.0)),
                     hess)
    z = jnp.linalg.svd(jac, full_matrices=True)[2][3:].T
    return jnp.linalg.eigvalsh(z.T @ hess @ z)[0]


def reference_solve(chain, target, q0, lam0, options=OPTIONS):
    """The dense solver of commit 0237a93 (lateral tipping axis)."""
    axis = sp.lateral_axis()
    finite = jnp.all(jnp.isfinite(target)) & jnp.all(jnp.isfinite(q0)) & jnp.all(jnp.isfinite(lam0))
    bounds = _ref_bounds(chain)
    q = jnp.where(finite, q0, 0.0)
    inside = into_box(q, chain.joint_limits[:, 0], chain.joint_limits[:, 1], 1e-2)
    q = jnp.where(_ref_free(chain), q, inside)
    lam = jnp.where(finite, lam0, 0.0)
    b, mask = bounds
    slack = _ref_slack(q, b, mask)
    mu_rel = jnp.asarray(options.mu0, q.dtype)
    z = jnp.where(mask, mu_rel * sp.moment_scale(chain)[0] / slack, 0.0)
    grad, _, h, _ = _ref_derivatives(chain, q, lam, target, axis)
    st = (q, lam, z, mu_rel, _ref_errors(chain, grad, h, z, slack, mask, 0.0), jnp.asarray(0),
          jnp.asarray(False), finite & sp.target_reachable(chain, target))

    def running(s):
        return s[7] & (s[4] > options.tol) & (s[5] < options.max_iter) & ~s[6] & jnp.isfinite(s[4])

    q, lam, z, mu_rel, res, it, singular, _ = jax.lax.while_loop(
        running, lambda s: _ref_step(chain, target, axis, options, bounds, s), st)
    converged = res <= options.tol
    scale, _ = sp.moment_scale(chain)
    _, hess, _, jac = _ref_derivatives(chain, q, lam, target, axis)
    active = mask & (z / scale > _ref_slack(q, b, mask))
    strict = _ref_reduced_min_eig(hess, jac, active[:chain.n] | active[chain.n:], scale) \
        > 1e-9 * scale
    status = jnp.select(
        [~finite, ~sp.target_reachable(chain, target), ~jnp.isfinite(res) | ~jnp.all(jnp.isfinite(q)),
         singular, converged & ~strict, converged],
        [Status.NONFINITE, Status.UNREACHABLE, Status.NONFINITE, Status.SINGULAR,
         Status.NOT_MINIMUM, Status.CONVERGED], Status.MAX_ITER)
    q_out = jnp.where(_ref_free(chain), wrap_angle(q), q)
    return Solution(q_out, lam, sp.tilting_moment(chain, q, axis), status, it, res)


# one vmap over lanes, chains batched with the lanes: compiled once per joint count
new_batch = jax.jit(jax.vmap(lambda c, t, q, l: sp.newton_solve(c, t, q, l, OPTIONS)))
ref_batch = jax.jit(jax.vmap(reference_solve))
fk_batch = jax.jit(jax.vmap(sp.forward_kinematics))
lam_batch = jax.jit(jax.vmap(sp.multiplier_estimate))


# ------------------------------------------------------------------------- random problems
def random_chain(rng, n, limits: bool, loads: bool, flat_roll: bool = False):
    """Random axes, offsets and masses; with `limits` half the joints get limits of
    half-width 1 ... 2.5 rad; with `loads` a tip force and an external moment; with
    `flat_roll` the last joint rolls about an axis through the tip and its link's COM."""
    origins = np.concatenate([[[0.0, 0.0, 0.0]], rng.uniform(-0.15, 0.15, (n - 1, 3))
                              + [0.3, 0.0, 0.0]])
    tip = np.array([0.2, 0.0, 0.0]) + rng.uniform(-0.05, 0.05, 3)
    axes = rng.normal(size=(n, 3))
    coms = np.concatenate([origins[1:], [tip]]) / 2 + rng.uniform(-0.03, 0.03, (n, 3))
    if flat_roll:
        axes[-1] = tip
        coms[-1] = 0.4 * tip
    lim = np.tile([-np.inf, np.inf], (n, 1))
    if limits:
        centre, half = rng.uniform(-0.5, 0.5, n), rng.uniform(1.0, 2.5, n)
        pick = rng.permutation(n)[: n // 2]
        lim[pick] = np.stack([centre - half, centre + half], 1)[pick]
    extra = dict(tip_force=rng.normal(0, 1.0, 3), external_moment=rng.normal(0, 0.5, 3)) \
        if loads else {}
    return sp.SpatialChain.create(origins, axes, rng.uniform(0.3, 3.0, n), coms, tip,
                                  joint_limits=lim, base_mass=1.0, name=NAME, **extra)


def stack_chains(chains):
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *chains)


def problems(n, seed):
    """LANES tasks on 4 random chains of n joints (plain, limited, loaded, both): targets
    reached by postures within the limits, starts 0.3 rad from those postures (a few far
    ones), then a non-finite and an unreachable task."""
    rng = np.random.default_rng(seed)
    kinds = [(False, False), (True, False), (False, True), (True, True)]
    chains = [random_chain(rng, n, *k) for k in kinds]
    per = [chains[i % 4] for i in range(LANES)]
    batch = stack_chains(per)
    lim = np.stack([np.where(np.isfinite(c.joint_limits), c.joint_limits, [-np.pi, np.pi])
                    for c in per])
    q_true = rng.uniform(lim[..., 0] * 0.9, lim[..., 1] * 0.9)
    targets = np.array(fk_batch(batch, jnp.asarray(q_true)))
    q0 = q_true + rng.normal(0, 0.3, q_true.shape)
    q0[:4] = rng.uniform(-np.pi, np.pi, (4, n))  # far starts
    targets[-2] = [np.nan, 0.0, 0.0]
    targets[-1] = [10.0, 0.0, 0.0]
    lam0 = np.asarray(lam_batch(batch, jnp.asarray(q0)))
    return batch, per, jnp.asarray(targets), jnp.asarray(q0), jnp.asarray(lam0)


def as_np(sol):
    return Solution(*(np.asarray(x) for x in sol))


@pytest.fixture(scope="module", params=[4, pytest.param(7, marks=pytest.mark.slow),
                                        pytest.param(11, marks=pytest.mark.slow)])
def solved(request):
    n = request.param
    batch, per, targets, q0, lam0 = problems(n, seed=n)
    return per, np.asarray(targets), np.asarray(q0), as_np(new_batch(batch, targets, q0, lam0)), \
        as_np(ref_batch(batch, targets, q0, lam0))


def test_same_statuses_iterations_and_optima_as_the_dense_step(solved):
    per, targets, _, new, ref = solved
    np.testing.assert_array_equal(new.status[-2:], [Status.NONFINITE, Status.UNREACHABLE])
    np.testing.assert_array_equal(new.status, ref.status)
    assert np.mean(new.status == Status.CONVERGED) >= 0.5  # the comparison has substance
    np.testing.assert_array_equal(new.iterations, ref.iterations)
    ok = new.status == Status.CONVERGED
    scale = np.array([float(sp.moment_scale(c)[0]) for c in per])
    assert np.all(np.abs(new.eta - ref.eta)[ok] <= ETA_TOL * scale[ok])
    np.testing.assert_allclose(wrap_angle(new.q - ref.q)[ok], 0.0, atol=Q_TOL)


def test_finite_difference_kkt_at_the_returned_optima(solved):
    """Stationarity of L by central differences (independent of both closed forms) on the
    joints away from their limits, and h = 0, at every converged task."""
    per, targets, _, new, _ = solved
    lag = jax.jit(sp.lagrangian)
    for t in np.flatnonzero(new.status == Status.CONVERGED):
        chain, q, lam = per[t], new.q[t], new.lam[t]
        scale = float(sp.moment_scale(chain)[0])
        assert np.max(np.abs(np.asarray(sp.constraint(chain, q, targets[t])))) <= H_TOL
        free = ~np.any(np.asarray(sp.active_limits(chain, q, 1e-4)), -1)
        fd = np.array([(lag(chain, q + FD_STEP * e, lam, targets[t])
                        - lag(chain, q - FD_STEP * e, lam, targets[t])) / (2 * FD_STEP)
                       for e in np.eye(chain.n)])
        assert np.all(np.abs(fd[free]) <= FD_TOL * scale), (t, fd)


@pytest.mark.parametrize("m", [1, 2, 3, 5, 8])
def test_min_eig_matches_eigvalsh(m):
    rng = np.random.default_rng(m)
    a = rng.normal(size=(40, m, m))
    a = a + np.swapaxes(a, 1, 2)
    a[:8] = np.eye(m) * rng.normal(size=(8, 1, 1))          # multiple eigenvalues
    a[8:16] = np.stack([np.diag(rng.normal(size=m)) for _ in range(8)])  # decoupled
    # a barrier term on one joint: an eigenvalue 1e6 ... 1e10 times the others (the Laguerre
    # iteration from Gershgorin's bound then needs 15 or more steps)
    a[16:24, 0, 0] += 10.0 ** rng.uniform(6, 10, 8)
    got = np.asarray(jax.jit(jax.vmap(snewton._min_eig))(jnp.asarray(a)))
    want = np.linalg.eigvalsh(a)[:, 0]
    size = np.abs(a).max((1, 2))
    assert np.all(np.abs(got - want) <= EIG_TOL * np.maximum(size, 1.0))


@pytest.mark.parametrize("m", [2, 3, 8])
def test_min_eig_scales_with_the_matrix(m):
    """The iteration runs on the matrix over its Gershgorin size, so the eigenvalue scales
    with the matrix (1e-100 ... 1e100: the tridiagonalisation squares the entries) and a
    zero matrix gives 0 (NaN when the recurrence ran in the matrix's own units)."""
    rng = np.random.default_rng(10 + m)
    a = rng.normal(size=(m, m))
    a = a + a.T
    scales = np.array([1e-100, 1e-20, 1.0, 1e20, 1e100])
    got = np.asarray(jax.jit(jax.vmap(snewton._min_eig))(jnp.asarray(scales[:, None, None] * a)))
    want = scales * np.linalg.eigvalsh(a)[0]
    assert np.all(np.abs(got - want) <= EIG_TOL * scales * np.abs(a).max())
    # the zero matrix's eigenvalue is exactly 0; Laguerre's one step leaves round-off of
    # order eps (2e-19 measured for m = 8)
    assert abs(float(jax.jit(snewton._min_eig)(jnp.zeros((m, m))))) <= 1e-15


# --------------------------------------------------------------------------- flat joints
def roll_chain(limits=None):
    """turntable + 3 pitch joints, then a wrist roll about the last link (x), whose COM and
    the tip lie on the roll axis: a flat joint."""
    l, m = [0.5, 0.4, 0.3, 0.2], [4.0, 3.0, 2.0, 1.0]
    origins = [[0, 0, 0], [0, 0.3, 0], [l[0], 0, 0], [l[1], 0, 0], [l[2], 0, 0]]
    axes = [[0, 1, 0], [0, 0, 1], [0, 0, 1], [0, 0, 1], [1, 0, 0]]
    coms = [[0, 0, 0], [l[0] / 2, 0, 0], [l[1] / 2, 0, 0], [l[2] / 2, 0, 0], [l[3] / 2, 0, 0]]
    return sp.SpatialChain.create(origins, axes, [2.0] + m, coms, [l[3], 0, 0],
                                  joint_limits=limits, name="five")


def without_roll(chain):
    """The same arm with the roll joint welded: its link merged into link 3 (both on the roll
    axis, which the roll leaves in place)."""
    m = np.asarray(chain.link_masses)
    com_roll = np.asarray(chain.origin_xyz[4]) + np.asarray(chain.link_coms[4])
    coms = np.asarray(chain.link_coms)[:4].copy()
    coms[3] = (m[3] * coms[3] + m[4] * com_roll) / (m[3] + m[4])
    return sp.SpatialChain.create(
        chain.origin_xyz[:4], chain.axes[:4], np.r_[m[:3], m[3] + m[4]], coms,
        np.asarray(chain.origin_xyz[4]) + np.asarray(chain.tip_xyz),
        joint_limits=chain.joint_limits[:4], name=NAME)


@pytest.fixture(scope="module")
def roll_tasks():
    """LANES tasks on the roll chain, with and without limits (the roll limited too)."""
    rng = np.random.default_rng(11)
    limited = np.array([[-2.5, 2.5], [-2.0, 2.0], [-2.5, 2.5], [-np.inf, np.inf], [-1.0, 1.5]])
    chains = [roll_chain() if i % 2 else roll_chain(limited) for i in range(LANES)]
    q_true = rng.uniform(-0.9, 0.9, (LANES, 5))
    batch = stack_chains(chains)
    targets = fk_batch(batch, jnp.asarray(q_true))
    q0 = q_true + rng.normal(0, 0.3, q_true.shape)
    q0[::2, 4] = rng.uniform(-0.9, 1.4, LANES // 2)
    lam0 = lam_batch(batch, jnp.asarray(q0))
    return chains, batch, targets, jnp.asarray(q0), lam0


def test_flat_roll_converges_where_it_starts_with_the_welded_arms_iterates(roll_tasks):
    chains, batch, targets, q0, lam0 = roll_tasks
    assert np.asarray(sp.newton.flat_joints(chains[0], q0[0])).tolist() == [False] * 4 + [True]
    new = as_np(new_batch(batch, targets, q0, lam0))
    assert np.all(new.status == Status.CONVERGED)
    np.testing.assert_allclose(wrap_angle(new.q[:, 4] - np.asarray(q0)[:, 4]), 0.0, atol=1e-12)
    welded = stack_chains([without_roll(c) for c in chains])
    ref = as_np(ref_batch(welded, targets, q0[:, :4], lam0))
    np.testing.assert_array_equal(ref.status, Status.CONVERGED)
    np.testing.assert_array_equal(new.iterations, ref.iterations)
    np.testing.assert_allclose(new.eta, ref.eta, rtol=0, atol=ETA_TOL * float(
        sp.moment_scale(chains[0])[0]))
    np.testing.assert_allclose(wrap_angle(new.q[:, :4] - ref.q), 0.0, atol=Q_TOL)


def test_an_almost_flat_roll_is_an_ordinary_joint():
    """The roll link's COM 1 cm off the axis (the xArm's and the Panda's last links are
    similar): not flat, so the roll joint is solved like any other, step for step as the
    dense reference (its weak curvature makes some tasks slow: max_iter in both)."""
    chain = roll_chain()
    chain = dataclasses.replace(chain, link_coms=chain.link_coms.at[4, 1].set(0.01))
    rng = np.random.default_rng(2)
    q_true = rng.uniform(-0.9, 0.9, (LANES, 5))
    batch = stack_chains([chain] * LANES)
    targets = fk_batch(batch, jnp.asarray(q_true))
    q0 = jnp.asarray(q_true + rng.normal(0, 0.3, q_true.shape))
    lam0 = lam_batch(batch, q0)
    assert not np.any(np.asarray(sp.newton.flat_joints(chain, q0[0])))
    new = as_np(new_batch(batch, targets, q0, lam0))
    ref = as_np(ref_batch(batch, targets, q0, lam0))
    np.testing.assert_array_equal(new.status, ref.status)
    np.testing.assert_array_equal(new.iterations, ref.iterations)
    ok = new.status == Status.CONVERGED
    assert ok.mean() >= 0.5
    np.testing.assert_allclose(new.eta[ok], ref.eta[ok], rtol=0,
                               atol=ETA_TOL * float(sp.moment_scale(chain)[0]))
    # the roll moved off its start (a held joint would not)
    assert np.median(np.abs(np.asarray(wrap_angle(new.q[ok, 4] - np.asarray(q0)[ok, 4])))) > 0.1


@pytest.mark.slow  # 9-15 s of its own compiling: the fast suite keeps about 4 min
def test_multistart_finds_minima_on_a_wrist_roll_arm():
    """The dense solver labelled every optimum of a wrist-roll arm not_minimum, so multistart
    and training found no minimum at all ("0 of 40 radii")."""
    chain = roll_chain()
    rng = np.random.default_rng(4)
    q = rng.uniform(-1.0, 1.0, (4, 5))
    targets = np.asarray(jax.vmap(sp.forward_kinematics, (None, 0))(chain, jnp.asarray(q)))
    sol = sp.multistart_solve(chain, targets, n_seeds=32, chunk=4)
    assert np.all(sol.status == Status.CONVERGED)
    tips = jax.vmap(sp.forward_kinematics, (None, 0))(chain, jnp.asarray(sol.q))
    np.testing.assert_allclose(tips, targets, atol=H_TOL)


@pytest.mark.slow  # 15 s, mostly compiling both solvers
def test_multistart_is_the_best_of_its_seeds_each_solved_alone():
    """The multistart solves every seed of every target as lanes of one compacted batch
    (`solve_lanes`): its answer is the best converged minimum of the same seeds, each solved
    alone by `newton_solve` (a plain vmap), within the limits, also in a chunk padded with NaN
    targets."""
    rng = np.random.default_rng(7)
    chain = random_chain(rng, 5, limits=True, loads=True)
    lim = np.where(np.isfinite(chain.joint_limits), chain.joint_limits, [-np.pi, np.pi])
    q_true = rng.uniform(lim[:, 0] * 0.9, lim[:, 1] * 0.9, (4, 5))
    targets = np.asarray(jax.vmap(sp.forward_kinematics, (None, 0))(chain, jnp.asarray(q_true)))
    n_seeds = 48  # 3 x 48 lanes a chunk: more than one block, so the compaction runs; the
    sol = sp.multistart_solve(chain, targets, n_seeds=n_seeds, chunk=3)  # second one padded
    alone = jax.jit(jax.vmap(sp.newton_solve, (None, None, 0, 0, None)), static_argnums=4)
    key = jax.random.PRNGKey(0)  # multistart_solve's default seed
    scale = float(sp.moment_scale(chain)[0])
    for target, status, eta in zip(targets, sol.status, sol.eta):
        q0 = snewton.multistart_seeds(chain, jnp.asarray(target), key, n_seeds)
        lam0 = jax.vmap(sp.multiplier_estimate, (None, 0))(chain, q0)
        seeds = as_np(alone(chain, jnp.asarray(target), q0, lam0, MULTISTART_OPTIONS))
        ok = seeds.status == Status.CONVERGED
        assert status == (Status.CONVERGED if ok.any() else seeds.status[0])
        if ok.any():
            assert abs(eta - seeds.eta[ok].min()) <= ETA_TOL * scale


@pytest.mark.slow  # about 25 s: two solver programs for 2,304 lanes
def test_wide_blocks_give_the_plain_vmaps_answers():
    """Large batches run in WIDE_BLOCK-lane blocks (`lane_block`, on more than one core),
    gathering an eighth of a block per round of the inertia correction: every lane's answer
    is still that of `newton_solve` under a plain vmap (random starts, so that many lanes need
    the correction and some run to the cap; a lane count that leaves the last block short).
    Equal to round-off: the same lanes converge, in as many iterations, to the same optimum;
    a lane that presses into its limits to the cap may end as max_iter in one and singular
    in the other (3 of these 2,304 lanes, with 64-lane blocks as with 512)."""
    rng = np.random.default_rng(11)
    chain = random_chain(rng, 5, limits=True, loads=True)
    lanes = 4 * snewton.WIDE_BLOCK + 256
    lim = np.where(np.isfinite(chain.joint_limits), chain.joint_limits, [-np.pi, np.pi])
    q_true = rng.uniform(lim[:, 0] * 0.9, lim[:, 1] * 0.9, (lanes, 5))
    targets = jax.vmap(sp.forward_kinematics, (None, 0))(chain, jnp.asarray(q_true))
    q0 = jnp.asarray(rng.uniform(lim[:, 0], lim[:, 1], (lanes, 5)))
    lam0 = jax.vmap(sp.multiplier_estimate, (None, 0))(chain, q0)
    wide = as_np(jax.jit(lambda t, q, l: snewton.newton_solve_batch(
        chain, t, q, l, RANDOM_START, block=snewton.WIDE_BLOCK))(targets, q0, lam0))
    plain = as_np(jax.jit(jax.vmap(lambda t, q, l: sp.newton_solve(chain, t, q, l, RANDOM_START)))(
        targets, q0, lam0))
    ok = plain.status == Status.CONVERGED
    assert ok.mean() > 0.5
    assert (plain.iterations == RANDOM_START.max_iter).any()  # the tail runs
    np.testing.assert_array_equal(wide.status == Status.CONVERGED, ok)
    differ = wide.status != plain.status
    assert differ.mean() <= 0.005
    assert set(wide.status[differ]) | set(plain.status[differ]) <= {Status.MAX_ITER,
                                                                     Status.SINGULAR}
    np.testing.assert_array_equal(wide.iterations[ok], plain.iterations[ok])
    scale = float(sp.moment_scale(chain)[0])
    np.testing.assert_allclose(wide.eta[ok], plain.eta[ok], rtol=0, atol=ETA_TOL * scale)
    np.testing.assert_allclose(wrap_angle(wide.q[ok] - plain.q[ok]), 0.0, atol=Q_TOL)
