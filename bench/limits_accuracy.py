"""Planar joint limits: accuracy against scipy SLSQP, and COIN within limits.

    python bench/limits_accuracy.py

Prints (figures only, no assertions): (1) on 8 random 4-link arms with random limits on every
joint, 5 random targets each, the limited multistart (128 seeds) against SLSQP with the limits
as linear inequalities on theta, started from our answer +-0.02 rad and from 20 random
postures within the limits (best feasible run kept); (2) planar4 with +-2.2 rad on every joint:
training time, COIN on 1,000 random targets (time per task, converged share, median
iterations, tasks ending on a limit), and the share of the first 200 reaching a 256-seed
limited multistart (other seeds than training) within 1e-7 kg m.
"""

import time

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

import coin_jax as cj  # noqa: E402
from coin_jax import Status  # noqa: E402
from coin_jax.cli.peers import peer_solve  # noqa: E402

ETA_TOL = 1e-7  # kg m


def slsqp_best(arm, target, starts):
    """scipy SLSQP within the limits (`cli.peers`): the lowest eta over the starts among
    feasible successful runs (inf if none)."""
    sol, _ = peer_solve("slsqp", arm, np.asarray(target)[None], np.asarray(starts)[None])
    return float(sol.eta[0]) if sol.status[0] == Status.CONVERGED else np.inf


def accuracy(rng):
    gaps, unsolved = [], 0
    for _ in range(8):
        centre, half = rng.uniform(-0.5, 0.5, 4), rng.uniform(1.2, 2.6, 4)
        arm = cj.PlanarArm.create(rng.uniform(0.2, 0.6, 4), rng.uniform(0.5, 4.0, 4),
                                  joint_limits=np.stack([centre - half, centre + half], 1))
        targets = cj.planar.random_targets(arm, 5, seed=int(rng.integers(1 << 30)))
        sol = cj.multistart_solve(arm, targets, n_seeds=128)
        lim = np.asarray(arm.joint_limits)
        for t, target in enumerate(targets):
            starts = [sol.q[t] + rng.normal(0, 0.02, 4) for _ in range(2)] + \
                [np.cumsum(rng.uniform(lim[:, 0], lim[:, 1])) for _ in range(20)]
            ref = slsqp_best(arm, target, starts)
            if sol.status[t] == cj.Status.CONVERGED and np.isfinite(ref):
                gaps.append(sol.eta[t] - ref)
            else:
                unsolved += 1
    gaps = np.array(gaps)
    print(f"vs SLSQP: {len(gaps)} of 40 tasks solved by both, max |d eta| "
          f"{np.abs(gaps).max():.1e} kg m, SLSQP lower by more than 1e-6 on "
          f"{int(np.sum(gaps > 1e-6))}; {unsolved} solved by neither or one")


def coin_within_limits():
    arm = cj.PlanarArm.create([0.5, 0.5, 0.4, 0.3], [4, 3, 2, 1], joint_limits=[[-2.2, 2.2]] * 4)
    start = time.perf_counter()
    table = cj.train(arm, n_samples=80, n_seeds=128)
    print(f"training 80 samples x 128 seeds on {len(table.directions)} rays: "
          f"{time.perf_counter() - start:.1f} s")
    targets = cj.planar.random_targets(arm, 1000, seed=8)
    _, run_s = cj.time_call(lambda t: cj.coin_solve(table, t), targets)
    sol = cj.coin_solve(table, targets)
    converged = np.asarray(sol.status) == cj.Status.CONVERGED
    on_limit = np.asarray(cj.active_limits(arm, sol.q)).any((1, 2))
    print(f"COIN, 1000 targets: {run_s * 1e6 / 1000:.0f} us/task, {converged.mean():.1%} converged, "
          f"median {np.median(sol.iterations):g} iterations, {on_limit[converged].mean():.0%} end "
          f"on a limit; statuses {np.bincount(np.asarray(sol.status), minlength=6).tolist()}, "
          f"the others at {np.round(np.linalg.norm(targets[~converged], axis=1) / arm.reach, 2)}"
          " of the reach")
    merged, path = cj.solve_with_fallback(table, targets)
    print(f"with the fallback: {np.mean(merged.status == cj.Status.CONVERGED):.1%} converged, "
          f"{np.sum(path == cj.SolvePath.FALLBACK)} by its multistart")
    ref = cj.multistart_solve(arm, targets[:200], n_seeds=256, seed=1)
    found = ref.status == cj.Status.CONVERGED
    reached = cj.reaches_reference(cj.Solution(*(np.asarray(x)[:200] for x in sol)), ref,
                                   ETA_TOL, where=found)
    print(f"reaches the 256-seed limited multistart on {reached.sum()} of {found.sum()} "
          "targets where it converged")


if __name__ == "__main__":
    accuracy(np.random.default_rng(7))
    coin_within_limits()
