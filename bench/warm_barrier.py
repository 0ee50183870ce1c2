"""The interior point's initial barrier from COIN's warm starts: rate, iterations and time.

    python bench/warm_barrier.py [--arm panda] [--floor Y] [--targets 1000] [--seeds 512]
        [--target-seed 2024] [--mu0 1e-2,1e-6,1e-8] [--repeats 4] [--table T.npz]

`--arm`: an example robot (`spatial.urdf.EXAMPLE_ROBOTS`: panda, xarm7, ...), a spatial
preset (spatial11, turntable4: unlimited, so only with `--floor` is there a barrier to
start; their default table is then an atlas above it) or `planar4-limited` (planar4 within
+-2.2 rad, as docs/limits.md). The default table is trained (or loaded from `--table`, which
must be --arm's, saved there when missing); the spatial targets are reachable within the
limits and above the floor (`atlas.sample_targets`), the planar ones uniform over the
annulus (`planar.problem.random_targets`: some lie where the limits forbid them); the
reference is a `--seeds` multistart (seed 1; training uses 0), which starts its random seeds
at `COLD_MU0` whatever is measured here. Then `coin_solve` with `SolverOptions(mu0=M)` for
each M: the share reaching the reference (`reaches_reference`, `REFERENCE_TOL` 1e-6 kg m
spatial, 1e-7 planar), targets where M's answer is above / below the first M's, mean and max
iterations, and the time per task (median of --repeats calls, the values of M alternating).
Figures only, no assertions; progress on stderr, one row per M on stdout.
"""

import argparse
import os
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import coin_jax as cj  # noqa: E402
from coin_jax import reaches_reference, spatial  # noqa: E402
from coin_jax.core.selection import REFERENCE_TOL  # noqa: E402
from coin_jax.core.solution import SolverOptions  # noqa: E402
from coin_jax.planar.problem import random_targets  # noqa: E402
from coin_jax.spatial.atlas import sample_targets  # noqa: E402
from coin_jax.spatial.urdf import EXAMPLE_ROBOTS  # noqa: E402

PLANAR = "planar4-limited"
PLANAR_TOL = 1e-7  # kg m: the planar limits checks' (bench/limits_accuracy.py, ETA_TOL)


def log(*args):
    print(*args, file=sys.stderr, flush=True)


def problem(args):
    """(arm, train, solve, reference, targets, tolerance) for --arm."""
    if args.arm == PLANAR:
        arm = cj.PlanarArm.create([0.5, 0.5, 0.4, 0.3], [4, 3, 2, 1],
                                  joint_limits=[[-2.2, 2.2]] * 4)
        return (arm, lambda: cj.train(arm, n_samples=80, n_seeds=128), cj.coin_solve,
                lambda t: cj.multistart_solve(arm, t, n_seeds=args.seeds, seed=1),
                random_targets(arm, args.targets, args.target_seed), PLANAR_TOL)
    chain = EXAMPLE_ROBOTS[args.arm].load() if args.arm in EXAMPLE_ROBOTS else \
        spatial.spatial_presets()[args.arm]
    targets = np.asarray(sample_targets(chain, args.targets, args.target_seed, args.floor))
    return (chain, lambda: spatial.train(chain, floor=args.floor), spatial.coin_solve,
            lambda t: spatial.multistart_solve(chain, t, n_seeds=args.seeds, seed=1, chunk=4,
                                               floor=args.floor, progress=True),
            targets, REFERENCE_TOL)


def load_or_train(args, arm, train, parser):
    load = cj.load_table if args.arm == PLANAR else spatial.SpatialTable.load
    if args.table and os.path.exists(args.table):
        try:  # another arm's table, or not a table: the loader's one-line error
            table = load(args.table, arm)
        except ValueError as error:
            parser.error(f"--table: {error}")
        if args.arm != PLANAR and table.floor != args.floor:
            parser.error(f"--table: {args.table} was trained with floor {table.floor}, "
                         f"not --floor {args.floor}")
        return table
    start = time.perf_counter()
    table = train()
    log(f"trained in {time.perf_counter() - start:.1f} s")
    if args.table:
        table.save(args.table)
    return table


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--arm", default="panda")
    p.add_argument("--floor", type=float)
    p.add_argument("--targets", type=int, default=1000)
    p.add_argument("--seeds", type=int, default=512)
    p.add_argument("--target-seed", type=int, default=2024)
    p.add_argument("--mu0", default="1e-2,1e-6,1e-8")
    p.add_argument("--repeats", type=int, default=4)
    p.add_argument("--table", help="--arm's table file: loaded if it exists, else trained "
                   "and saved there")
    args = p.parse_args(argv)
    if args.arm != PLANAR and args.arm not in EXAMPLE_ROBOTS and \
            args.arm not in spatial.spatial_presets():
        p.error(f"--arm: expected {PLANAR}, an example robot or a spatial preset, got {args.arm!r}")
    if args.arm == PLANAR and args.floor is not None:
        p.error("--floor: spatial arms only")
    try:
        mus = [float(m) for m in args.mu0.split(",")]
    except ValueError:
        p.error(f"--mu0: expected comma-separated numbers, got {args.mu0!r}")
    if not all(m > 0 for m in mus) or len(set(mus)) < len(mus):
        p.error(f"--mu0: expected distinct positive values, got {args.mu0!r}")
    if min(args.targets, args.seeds, args.repeats) < 1:
        p.error("--targets, --seeds, --repeats: expected >= 1")
    arm, train, solve, reference, targets, tol = problem(args)
    table = load_or_train(args, arm, train, p)
    log(f"reference: {len(targets)} targets x {args.seeds} seeds ...")
    ref = reference(targets)
    graded = np.asarray(ref.status) == cj.Status.CONVERGED
    options = {m: SolverOptions(mu0=m) for m in mus}
    sols = {m: jax.tree_util.tree_map(np.asarray, solve(table, targets, options=options[m]))
            for m in mus}  # compiles each
    seconds = {m: [] for m in mus}
    for _ in range(args.repeats):
        for m in mus:
            start = time.perf_counter()
            jax.block_until_ready(solve(table, targets, options=options[m]))
            seconds[m].append(time.perf_counter() - start)
    first = sols[mus[0]]
    print(f"{args.arm}{'' if args.floor is None else f' above {args.floor} m'}: "
          f"{len(targets)} targets (seed {args.target_seed}), {graded.sum()} graded against a "
          f"{args.seeds}-seed multistart")
    print("| mu0 | reaches the reference | above / below the first mu0's | iterations mean / max "
          "| us per task |")
    print("|---|---|---|---|---|")
    for m in mus:
        sol = sols[m]
        ok = reaches_reference(sol, ref, tol, where=graded)[graded].mean()
        both = (sol.status == cj.Status.CONVERGED) & (first.status == cj.Status.CONVERGED)
        above, below = (int(np.sum(both & (sol.eta > first.eta + tol))),
                        int(np.sum(both & (sol.eta < first.eta - tol))))
        print(f"| {m:g} | {100 * ok:.2f} % | {above} / {below} | {sol.iterations.mean():.2f} / "
              f"{sol.iterations.max()} | {np.median(seconds[m]) / len(targets) * 1e6:.0f} |")


if __name__ == "__main__":
    main()
