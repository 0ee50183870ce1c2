"""Global search by vmapped multistart (paper II.E): the training oracle and the reference.

Each seed is a feasible posture on the target's self-motion manifold: the first n-2 link
angles are drawn uniformly, and the last two links close the chain by two-link inverse
kinematics on a random elbow branch. Newton then polishes every seed; among the converged
strict local minima (reduced Hessian positive definite) the lowest eta wins.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .arm import PlanarArm
from .newton import SolverOptions, Solution, Status, newton_solve_batch
from .problem import multiplier_estimate

MULTISTART_OPTIONS = SolverOptions(tol=1e-10, max_iter=60, max_step=0.5)


def feasible_seeds(arm: PlanarArm, target, key, n_seeds: int):
    """n_seeds postures (n_seeds, n) that reach `target` wherever two-link IK allows.

    Seeds whose wrist ends out of the last two links' reach get the nearest (clipped)
    elbow angle: infeasible but still fine starts for Newton.
    """
    n = arm.n
    k_angles, k_elbow = jax.random.split(key)
    head = jax.random.uniform(k_angles, (n_seeds, n - 2), minval=-jnp.pi, maxval=jnp.pi)
    elbow = jnp.where(jax.random.bernoulli(k_elbow, 0.5, (n_seeds,)), 1.0, -1.0)
    l = arm.link_lengths
    wrist = jnp.stack([jnp.cos(head) @ l[:-2], jnp.sin(head) @ l[:-2]], -1)
    to_target = target - wrist
    dist = jnp.maximum(jnp.linalg.norm(to_target, axis=-1), 1e-12)
    cos_alpha = jnp.clip((l[-2] ** 2 + dist ** 2 - l[-1] ** 2) / (2 * l[-2] * dist), -1.0, 1.0)
    q_second = jnp.arctan2(to_target[:, 1], to_target[:, 0]) + elbow * jnp.arccos(cos_alpha)
    elbow_pos = wrist + l[-2] * jnp.stack([jnp.cos(q_second), jnp.sin(q_second)], -1)
    last = target - elbow_pos
    q_last = jnp.arctan2(last[:, 1], last[:, 0])
    return jnp.concatenate([head, q_second[:, None], q_last[:, None]], -1)


def best_of(solutions: Solution) -> Solution:
    """The lowest-eta converged minimum among the leading-axis candidates of one task."""
    ok = solutions.status == Status.CONVERGED
    i = jnp.argmin(jnp.where(ok, solutions.eta, jnp.inf))
    # with no converged candidate report the first one (its status says why)
    i = jnp.where(jnp.any(ok), i, 0)
    return jax.tree_util.tree_map(lambda x: x[i], solutions)


def best_candidate(solutions: Solution) -> Solution:
    """Select per task over axis 1 of a (tasks, candidates, ...) batch of solutions."""
    return jax.vmap(best_of)(solutions)


def multistart_solve(arm: PlanarArm, targets, n_seeds: int = 1024, seed: int = 0,
                     options: SolverOptions = MULTISTART_OPTIONS, chunk: int = 64,
                     progress: bool = False) -> Solution:
    """Global reference for targets of shape (T, 2), in chunks of `chunk` tasks.

    `iterations` is that of the winning seed. Every task uses the same seed stream, so a
    task's result does not depend on the batch it is in.
    """
    targets = jnp.asarray(targets, dtype=jnp.result_type(float))
    key = jax.random.PRNGKey(seed)
    n_tasks = targets.shape[0]
    pad = (-n_tasks) % chunk
    padded = jnp.concatenate([targets, jnp.repeat(targets[:1], pad, 0)]) if pad else targets
    results = []
    chunks = range(0, padded.shape[0], chunk)
    if progress:
        from tqdm import tqdm
        chunks = tqdm(chunks, desc="multistart", unit="chunk", leave=False)
    for start in chunks:
        # block per chunk so the progress bar counts finished work, not dispatched work
        results.append(jax.block_until_ready(
            _multistart_chunk(arm, padded[start:start + chunk], key, n_seeds, options)))
    return jax.tree_util.tree_map(lambda *xs: np.concatenate(xs)[:n_tasks], *results)


@jax.jit(static_argnames=("n_seeds", "options"))
def _multistart_chunk(arm, targets, key, n_seeds, options):
    """Every seed of every target as one flat Newton batch, then the best per target."""
    q0 = jax.vmap(feasible_seeds, (None, 0, None, None))(arm, targets, key, n_seeds)
    return solve_candidates(arm, targets, q0, multiplier_estimate(arm, q0), options)


def solve_candidates(arm: PlanarArm, targets, q0, lam0, options: SolverOptions) -> Solution:
    """Newton from every start (T, C, n) as one flat batch, then the best per target."""
    t, c, n = q0.shape
    flat = newton_solve_batch(arm, jnp.repeat(targets, c, 0), q0.reshape(t * c, n),
                              lam0.reshape(t * c, 2), options)
    return best_candidate(jax.tree_util.tree_map(lambda x: x.reshape(t, c, *x.shape[1:]), flat))


def reaches_reference(solution: Solution, reference: Solution, tol: float = 1e-6):
    """Per task: converged, and eta no worse than the multistart reference by more than tol
    (kg m). This is the global-optimality criterion of the tests, demo, audit and bench."""
    return (np.asarray(solution.status) == Status.CONVERGED) & \
        (np.asarray(solution.eta) <= np.asarray(reference.eta) + tol)
