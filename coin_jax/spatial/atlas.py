"""An atlas of optimal postures over the workspace: warm starts for any serial chain.

Rays about a COIN centre (`training`) need a vertical yaw axis meeting a horizontal pitch
axis, and turning a posture about them may leave the joint limits. An atlas needs neither:
sample targets covering the reachable workspace (tips of random postures within the limits,
reachable by construction), each solved globally, and a query starts Newton from the optima
of its nearest samples in task space (`neighbour_starts`).

Training (`refine`): a multistart at every sample, then rounds in which every sample whose
neighbourhood changed is solved again from its nearest samples' optima and from the seam
hops of its own (`seam_hops`), until no sample improves: an optimum found anywhere spreads to
wherever it is optimal. Measured on the Franka Panda (2,048 samples, 32 seeds each): the
first round improved 28 % of the samples, the sixth none.

Seam hops: a joint whose limits span more than half a turn splits one physical neighbourhood
into basins that Newton cannot cross. Where the span is under a turn (the Panda's +-2.9 rad),
its two limits are 2 pi - (hi - lo) apart physically; where it is more (UR and xArm joints,
+-2 pi), an angle at a limit is the same posture as the angle a turn inside. An optimum at a
limit can be beaten from there: the hop restarts Newton a turn back, within the limits. On the
Panda (200 targets) hopping the answers of 8 nearest samples raised the share that reaches the
512-seed optimum from 98.5 % to 99.5 %.
"""

from __future__ import annotations

import sys

import jax
import jax.numpy as jnp
import numpy as np

from ..core.angles import angle_gap
from ..core.batching import chunked, first_true
from ..core.interior import free_joints
from ..core.solution import Solution, SolverOptions, Status
from .chain import SpatialChain
from .newton import FIRST_PASS, floor_array, random_postures, solve_candidates
from .problem import forward_kinematics, joint_heights

POOL = 32         # nearest samples a query's candidates are chosen from
DISTINCT = 0.5    # rad: a candidate differs from every nearer one by this much in some joint
BISECTIONS = 64   # cap of `nearest_first`'s bisection (it ends earlier but on exact ties)
IMPROVE_TOL = 1e-9  # kg m: a lower eta than this counts as an improvement in training
MAX_ROUNDS = 30   # training rounds at most (the Panda settles in 6)
CHUNK = 64        # tasks per compiled batch of the training's and the hops' Newton solves
# rad: a joint this close to a limit hops. The interior point stops short of a limit by
# about tol / multiplier: the Panda's wrist roll, whose eta gradient is ~1e-3 kg m, ends
# 1e-5 rad from it (90 % of its atlas samples at a limit within 6e-5; ACTIVE_TOL is 1e-6)
HOP_TOL = 1e-3


SAMPLE_ROUNDS = 64  # draws of n postures at most, with a floor, before `sample_targets` gives up


def sample_targets(chain: SpatialChain, n: int, seed: int, floor=None) -> np.ndarray:
    """Tips of n random postures uniform within the joint limits, (n, 3): reachable. Their
    postures are not the seeds of a multistart with the same seed (`multistart_solve`). With
    a floor (a height y), only postures whose joint origins and tip are above it count
    (drawn n at a time; ValueError if SAMPLE_ROUNDS draws do not give n)."""
    key = jax.random.fold_in(jax.random.PRNGKey(seed), 1)
    tips = jax.vmap(forward_kinematics, (None, 0))
    if floor is None:
        return np.asarray(tips(chain, random_postures(chain, key, n)))
    found = []
    for round_ in range(SAMPLE_ROUNDS):
        q = random_postures(chain, jax.random.fold_in(key, round_), n)
        tip = np.asarray(tips(chain, q))
        above = (np.asarray(jax.vmap(joint_heights, (None, 0))(chain, q)).min(1) > floor) \
            & (tip[:, 1] > floor)
        found.append(tip[above])
        if sum(map(len, found)) >= n:
            return np.concatenate(found)[:n]
    raise ValueError(f"floor {floor}: only {sum(map(len, found))} of {SAMPLE_ROUNDS * n} random "
                     f"postures of {chain.name!r} keep every joint above it; lower the floor")


def nearest(points, queries, k: int, exclude_self: bool = False) -> np.ndarray:
    """Indices (Q, k) of the k points (P, 3) nearest to each query (Q, 3), nearest first;
    with `exclude_self` (queries are the points) a point is not its own neighbour."""
    points, queries = np.asarray(points), np.asarray(queries)
    out = np.empty((len(queries), k), dtype=np.int64)
    for i in range(0, len(queries), 1024):  # bounded memory: 1024 x P distances at a time
        d = np.sum((queries[i:i + 1024, None] - points[None]) ** 2, -1)
        if exclude_self:
            d[np.arange(len(d)), np.arange(i, i + len(d))] = np.inf
        part = np.argpartition(d, k - 1, axis=1)[:, :k]
        order = np.argsort(np.take_along_axis(d, part, 1), axis=1, kind="stable")
        out[i:i + 1024] = np.take_along_axis(part, order, 1)
    return out


def nearest_first(dist, k: int):
    """Indices of the k smallest entries of dist (S,) (k <= S), nearest first; jittable.

    XLA:CPU's top_k sorts all S (140 us per task for a 22-ray x 40-radius table); here the
    k-th smallest is found by bisection on the value (a count per step, usually 10-20
    steps), the k indices by `nonzero`, and only they are sorted. Exact ties at the k-th
    value go to the lower index."""
    def body(c):  # invariant: count(lo) < k <= count(hi) = above
        lo, hi, above, it = c
        mid = 0.5 * (lo + hi)
        n_mid = jnp.sum(dist <= mid)
        many = n_mid >= k
        return (jnp.where(many, lo, mid), jnp.where(many, mid, hi), jnp.where(many, n_mid, above),
                it + 1)

    start = (jnp.asarray(-1.0, dist.dtype), jnp.max(dist), jnp.asarray(dist.shape[0]), 0)
    hi = jax.lax.while_loop(lambda c: (c[2] > k) & (c[3] < BISECTIONS), body, start)[1]
    idx = first_true(dist <= hi, k, 0)
    return idx[jnp.argsort(dist[idx], stable=True)]


def neighbour_starts(chain: SpatialChain, samples, sample_q, sample_lam, target, count: int):
    """Starts (count, n) and multipliers (count, 3) for one target (3,): the stored optima of
    the nearest samples (S, ...) whose postures differ from every nearer one in the POOL
    nearest by DISTINCT, nearest first; where fewer differ, the nearest of the others fill
    in. Jittable; count <= S."""
    pool = nearest_first(jnp.sum((samples - target) ** 2, -1), min(POOL, samples.shape[0]))
    q = sample_q[pool]
    d = q[:, None] - q[None]
    close = jnp.all(jnp.where(free_joints(chain.joint_limits), angle_gap(d), jnp.abs(d))
                    < DISTINCT, -1)
    repeat = jnp.any(jnp.tril(close, -1), 1)  # like a nearer sample of the pool
    pick = pool[jnp.argsort(repeat, stable=True)[:count]]
    return sample_q[pick], sample_lam[pick]


def wide_joints(chain: SpatialChain) -> np.ndarray:
    """Joints whose finite limits span more than half a turn: a turn back from one limit is
    physically nearer than the range's other end (`seam_hops`)."""
    lo, hi = np.asarray(chain.joint_limits).T
    return np.flatnonzero(np.isfinite(lo) & np.isfinite(hi) & (hi - lo > np.pi))


def seam_hops(chain: SpatialChain, q):
    """Restarts (..., H, n) of postures q (..., n): one per wide joint (`wide_joints`), that
    joint turned a whole turn back from the limit it meets (within HOP_TOL) and clipped to
    the limits (the other limit where they span less than a turn; Newton moves it inside),
    and whether that joint meets a limit at all (..., H); where it does not, the start is q."""
    wide = wide_joints(chain)
    lo, hi = (np.asarray(chain.joint_limits)[wide, i] for i in (0, 1))
    q = jnp.asarray(q)
    at = q[..., wide]
    at_lo, at_hi = jnp.abs(at - lo) <= HOP_TOL, jnp.abs(at - hi) <= HOP_TOL
    hopped = jnp.clip(at + 2 * jnp.pi * (at_lo.astype(at.dtype) - at_hi), lo, hi)
    starts = jnp.repeat(q[..., None, :], len(wide), -2)
    starts = starts.at[..., np.arange(len(wide)), wide].set(hopped)
    return starts, at_lo | at_hi


_solve_from = jax.jit(solve_candidates, static_argnames=("options", "first_pass", "block"))


def solve_from(chain: SpatialChain, targets, q0, lam0, options: SolverOptions, axis,
               chunk: int = CHUNK, floor=None, first_pass: int = FIRST_PASS,
               block: int | None = None) -> Solution:
    """`_solve_from` in chunks of `chunk` tasks (one compiled shape per start count; the
    last chunk padded with NaN targets, which take no iterations), NumPy results; above
    `floor` where given; first_pass and block as `newton.newton_solve_batch`'s."""
    targets, q0, lam0 = (np.asarray(a) for a in (targets, q0, lam0))
    floor = floor_array(floor, targets.dtype)

    def solve(rows):
        i = rows[:, 0]
        padding = (i < 0)[:, None]
        return _solve_from(chain, np.where(padding, np.nan, targets[i]), q0[i], lam0[i],
                           options, axis, floor, first_pass, block)
    return chunked(solve, np.arange(len(targets))[:, None], chunk, fill=-1)


def improve_by_hops(chain: SpatialChain, targets, sol: Solution, options: SolverOptions,
                    axis, floor=None) -> np.ndarray:
    """Newton from the seam hops of the converged answers in `sol` (NumPy, updated in place
    where a hop finds a lower eta); only tasks with a wide joint at a limit are solved, above
    `floor` where given. Returns the mask of the improved tasks."""
    improved = np.zeros(len(targets), bool)
    if not len(wide_joints(chain)):
        return improved
    starts, hop = (np.asarray(a) for a in seam_hops(chain, sol.q))
    todo = np.flatnonzero((sol.status == Status.CONVERGED) & hop.any(1))
    if todo.size:
        lam0 = np.repeat(sol.lam[todo, None], starts.shape[1], 1)
        found = solve_from(chain, targets[todo], starts[todo], lam0, options, axis, floor=floor)
        better = (found.status == Status.CONVERGED) & (found.eta < sol.eta[todo] - IMPROVE_TOL)
        for merged, new in zip(sol, found):
            merged[todo[better]] = new[better]
        improved[todo[better]] = True
    return improved


def refine(chain: SpatialChain, targets, sol: Solution, n_neighbours: int,
           options: SolverOptions, axis, progress: bool = False, floor=None) -> Solution:
    """Training rounds (module doc): each sample whose neighbourhood changed is solved again
    from its n_neighbours nearest samples' optima and from its own seam hops; a lower eta
    replaces its answer. Stops when no sample improves (or after MAX_ROUNDS). Above `floor`
    where given. NumPy copies."""
    sol = Solution(*(np.array(x) for x in sol))
    targets = np.asarray(targets)
    k = min(n_neighbours, len(targets) - 1)
    neighbours = nearest(targets, targets, k, exclude_self=True)
    eta = np.where(sol.status == Status.CONVERGED, sol.eta, np.inf)
    active = np.ones(len(targets), bool)
    for round_ in range(MAX_ROUNDS):
        todo = np.flatnonzero(active)
        if not todo.size:
            break
        nb = neighbours[todo]
        found = np.isfinite(eta[nb])[..., None]  # unsolved neighbours lend the sample's own start
        q0 = np.where(found, sol.q[nb], sol.q[todo, None])
        lam0 = np.where(found, sol.lam[nb], sol.lam[todo, None])
        hops, _ = seam_hops(chain, sol.q[todo])
        q0 = np.concatenate([q0, np.asarray(hops)], 1)
        lam0 = np.concatenate([lam0, np.repeat(sol.lam[todo, None], hops.shape[1], 1)], 1)
        new = solve_from(chain, targets[todo], q0, lam0, options, axis, floor=floor)
        better = (new.status == Status.CONVERGED) & (new.eta < eta[todo] - IMPROVE_TOL)
        won = todo[better]
        for merged, x in zip(sol, new):
            merged[won] = x[better]
        eta[won] = new.eta[better]
        changed = np.zeros(len(targets), bool)
        changed[won] = True
        active = changed | changed[neighbours].any(1)
        if progress:
            print(f"atlas round {round_ + 1}: {won.size} of {todo.size} samples improved",
                  file=sys.stderr, flush=True)
    return sol
