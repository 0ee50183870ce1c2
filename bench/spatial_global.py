"""Spatial COIN: global convergence over the whole workspace.

Targets: directions uniform on the sphere around the COIN centre, radii uniform in volume
within a reachable band, 32 %..93 % of the reach bound from the pitch joint (inside the
training band of 30 %..95 %, away from the singular stretched and folded arms). A target
counts when the reference (a `--seeds` multistart) finds a strict minimum there; the rate is
the share of those where a method reaches the reference eta (`reaches_reference`, 1e-6 kg m).
Methods: the default (rays over the sphere, nearest rays, direct and over the top) and the
paper's one x-axis ray (Fig 7's warm start, from the same table's ray 0), each without and
with the multistart fallback. The reference's own quality is checked on a subsample against a
`--check-seeds` multistart.

    python bench/spatial_global.py [--preset spatial11|turntable4|panda] [--targets 2000]
        [--seeds 32] [--target-seed 1] [--rays ELEVATIONS AZIMUTHS] [--train-samples N]
        [--train-seeds N] [--sweep] [--json OUT]

The table is trained as `spatial.train` does (the presets a ray table of 40 radii x 64 seeds,
the Panda an atlas of 2,048 samples x 32 seeds) unless --train-samples / --train-seeds say.

`--sweep` grades warm-start configurations instead of the methods, on the same table, targets
and reference: n_candidates 1..3 x over the top off / on x n_neighbours 0..2 of `coin_solve`,
without the fallback, with the lanes (warm starts) per target, rates only (ray tables; an atlas
has only neighbours). Every lane of the widest configuration is solved once and a configuration
is the best of its own lanes, as `coin_solve` selects (one compile instead of 18); the one with
the fewest lanes at the best rate is then solved by `coin_solve` itself as a check.

Progress goes to stderr, the results to stdout (and to --json OUT).

Measured 2026-12-13 on the shared 2-core CPU (float64, default options; costs are noisy), 2,000
targets, a 40-radius x 128-seed table on 22 rays (`sphere_directions(5, 8)`, 18 usable on
turntable4, whose lateral and polar rays have no strict minimum):
  spatial11: default 100.00 % without the fallback (none needed), median 8 / max 30 Newton
      iterations, 2.8 ms/task; paper (x-axis ray, direct + over the top) 97.35 %, 97.65 % with
      the fallback (0.3 % needed it; 2.35 % converged to a worse local minimum, which the
      fallback cannot see), 0.9 ms/task, fallback 13 % of the time. The 32-seed reference
      reached the 128-seed optimum on 200/200 checked targets. Training 132 s.
  turntable4: default 100 %, median 4 iterations, 0.9 ms/task; paper 99.2 % / 99.9 % with
      the fallback (0.7 % needed it). Reference: 200/200.
  panda (joint limits; 1,554 targets where the reference found a minimum): default 81.8 % of
      the 32-seed reference, but it beat that reference on 172 targets, and the reference
      itself reached the 128-seed optimum on only 85.5 % of 200 (the default: 79.5 %): the
      reference is too weak there to grade a method; paper 13.9 % / 27.5 % with the fallback.
  panda with a stronger reference (--targets 300 --seeds 128 --check-targets 100 --check-seeds
      512; the 128-seed reference reached the 512-seed optimum on 96 / 100): 225 graded
      targets, default 76.4 % (all converged; 23.6 % worse local minima), 78 % against the
      512-seed reference; paper 16.4 % / 28.0 % with the fallback; 2.6 ms/task.
"""

import argparse
import json
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from coin_jax import Solution, SolvePath, Status, reaches_reference, spatial, time_call  # noqa: E402
from coin_jax.core.batching import chunked  # noqa: E402
from coin_jax.core.fallback import FALLBACK_SEEDS, as_numpy  # noqa: E402
from coin_jax.core.selection import best_candidate  # noqa: E402
from coin_jax.core.solution import SolverOptions  # noqa: E402
from coin_jax.spatial.coin import CHUNK, coin_lanes  # noqa: E402
from coin_jax.spatial.problem import lateral_axis  # noqa: E402
from coin_jax.spatial.training import training_defaults  # noqa: E402

ETA_TOL = 1e-6  # kg m, as reaches_reference
BAND = (0.32, 0.93)  # target radii, fractions of the reach bound from the pitch joint
TRAIN_SEED = 0
REFERENCE_SEED = 1  # the references draw other seeds than training


def log(*args):
    print(*args, file=sys.stderr, flush=True)


def load_chain(name: str):
    if name == "panda":
        return spatial.load_urdf(spatial.example_robot_urdf("panda", "panda.urdf"),
                                 tip="panda_hand_tcp")
    return spatial.spatial_presets()[name]


def subset(sol: Solution, index) -> Solution:
    return Solution(*(np.asarray(x)[index] for x in sol))


def evaluate(table, targets, ref, graded, method, fallback_seeds, repeats):
    """Rates, iterations and costs of one method over the graded (reference-found) targets.
    Costs are medians of `repeats` warm calls; the fallback's is that of its multistart on
    the targets it retries, per task of the whole batch."""
    n = len(targets)
    compile_s, coin_s = time_call(
        lambda: spatial.coin_solve(table, targets, method=method), repeats=repeats)
    first = as_numpy(spatial.coin_solve(table, targets, method=method))
    retried = np.flatnonzero((first.status != Status.CONVERGED)
                             & (first.status != Status.UNREACHABLE))
    fallback_s = time_call(lambda: spatial.multistart_solve(
        table.arm, targets[retried], n_seeds=fallback_seeds), repeats=repeats)[1] \
        if retried.size else 0.0
    merged, path = spatial.solve_with_fallback(table, targets, method=method,
                                                       fallback_seeds=fallback_seeds)
    first, ref_g = subset(first, graded), subset(ref, graded)
    merged, path = subset(merged, graded), path[graded]
    ok_first = reaches_reference(first, ref_g, ETA_TOL)
    ok_merged = reaches_reference(merged, ref_g, ETA_TOL)
    converged = first.status == Status.CONVERGED
    it = first.iterations[converged]
    return {"method": method,
            "rate_without_fallback": float(ok_first.mean()),
            "rate_with_fallback": float(ok_merged.mean()),
            "converged_without_fallback": float(converged.mean()),
            "worse_local_minimum": float(np.mean(converged & ~ok_first)),
            "needs_fallback": float(np.mean(path == SolvePath.FALLBACK)),
            "retried": int(retried.size),
            "better_than_reference": int(np.sum(first.eta[converged]
                                                < ref_g.eta[converged] - ETA_TOL)),
            "iterations_median": float(np.median(it)) if it.size else None,
            "iterations_max": int(it.max()) if it.size else None,
            "compile_s": compile_s,
            "coin_us_per_task": coin_s / n * 1e6,
            "fallback_us_per_task": fallback_s / n * 1e6,
            "fallback_share_of_time": fallback_s / (coin_s + fallback_s)}


SWEEP = (3, True, 2)  # the widest configuration: (n_candidates, over_the_top, n_neighbours)


def sweep_configurations(table):
    """(n_candidates, over_the_top, n_neighbours) of the sweep, every one within SWEEP."""
    return [(c, top, k) for c in range(1, SWEEP[0] + 1) for top in (False, True)
            for k in range(SWEEP[2] + 1)]


_lanes = jax.jit(coin_lanes, static_argnames=("options", "n_candidates", "over_the_top",
                                              "n_neighbours"))


def lane_index(table, n_candidates, over_the_top, n_neighbours):
    """The lanes of SWEEP's warm starts that `warm_starts(n_candidates, over_the_top,
    n_neighbours)` makes, in its order: the nearest samples, then the rays turned directly,
    then over the top (nearest first, as `warm_starts` and `neighbour_starts` order them)."""
    samples = min(SWEEP[2], len(np.asarray(table.device.samples)))
    rays = min(SWEEP[0], len(table.directions))
    k, c = min(n_neighbours, samples), min(n_candidates, rays)
    flips = (0, 1) if over_the_top else (0,)
    return np.array(list(range(k)) + [samples + f * rays + i for f in flips for i in range(c)])


def sweep(table, targets, ref, graded):
    """Rate, convergence and iterations over the graded targets per warm-start configuration
    (`sweep_configurations`), no fallback. Every lane of SWEEP is solved once; a configuration
    is the best of its lanes (`best_candidate`, as `coin_solve`), and the one with the fewest
    lanes at the best rate is then solved by `coin_solve` itself as a check."""
    log(f"  solving the lanes of {SWEEP} ...")
    start = time.perf_counter()
    centre = jnp.asarray(table.centre)
    lanes = chunked(lambda t: _lanes(table.arm, table.device, centre, jnp.asarray(t),
                                     SolverOptions(), lateral_axis(), *SWEEP), targets, CHUNK)
    log(f"  {time.perf_counter() - start:.0f} s")
    rows, ref_g = [], subset(ref, graded)
    for c, top, k in sweep_configurations(table):
        index = lane_index(table, c, top, k)
        sol = subset(as_numpy(best_candidate(jax.tree_util.tree_map(
            lambda x, index=index: x[:, index], lanes))), graded)
        ok = reaches_reference(sol, ref_g, ETA_TOL)
        converged = sol.status == Status.CONVERGED
        it = sol.iterations[converged]
        rows.append({"n_candidates": c, "over_the_top": top, "n_neighbours": k,
                     "lanes": len(index), "rate": float(ok.mean()),
                     "missed": int(np.sum(~ok)), "converged": float(converged.mean()),
                     "worse_local_minimum": float(np.mean(converged & ~ok)),
                     "iterations_median": float(np.median(it)) if it.size else None,
                     "iterations_max": int(it.max()) if it.size else None})
        r = rows[-1]
        log(f"  candidates {c}, over the top {top}, neighbours {k}: {r['lanes']} lanes, "
            f"{100 * r['rate']:.2f} % ({r['missed']} missed)")
    best = min(rows, key=lambda r: (-r["rate"], r["lanes"]))
    c, top, k = best["n_candidates"], best["over_the_top"], best["n_neighbours"]
    log(f"  check: coin_solve(n_candidates={c}, over_the_top={top}, n_neighbours={k}) ...")
    direct = subset(as_numpy(spatial.coin_solve(table, targets, n_candidates=c,
                                                over_the_top=top, n_neighbours=k)), graded)
    derived = subset(as_numpy(best_candidate(jax.tree_util.tree_map(
        lambda x: x[:, lane_index(table, c, top, k)], lanes))), graded)
    both = (direct.status == Status.CONVERGED) & (derived.status == Status.CONVERGED)
    check = {"n_candidates": c, "over_the_top": top, "n_neighbours": k,
             "rate": float(reaches_reference(direct, ref_g, ETA_TOL).mean()),
             "status_differs": int(np.sum(direct.status != derived.status)),
             "max_eta_difference": float(np.max(np.abs(direct.eta - derived.eta)[both],
                                                initial=0.0))}
    default = as_numpy(best_candidate(jax.tree_util.tree_map(
        lambda x: x[:, lane_index(table, *SWEEP)], lanes)))
    return rows, check, default


def sweep_table(rows) -> str:
    """The sweep as a Markdown table, fewest lanes first."""
    lines = [("| rays tried | over the top | neighbours | lanes | reaches reference | missed "
              "| converged | iterations (median / max) |"), "|---" * 8 + "|"]
    for r in sorted(rows, key=lambda r: (r["lanes"], -r["rate"])):
        it = "-" if r["iterations_max"] is None else \
            f"{r['iterations_median']:g} / {r['iterations_max']}"
        lines.append(f"| {r['n_candidates']} | {'yes' if r['over_the_top'] else 'no'} "
                     f"| {r['n_neighbours']} | {r['lanes']} | {100 * r['rate']:.2f} % "
                     f"| {r['missed']} | {100 * r['converged']:.2f} % | {it} |")
    return "\n".join(lines)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="spatial11", help="spatial11, turntable4 or panda")
    p.add_argument("--targets", type=int, default=2000)
    p.add_argument("--seeds", type=int, default=32, help="reference multistart seeds")
    p.add_argument("--target-seed", type=int, default=1, help="seed of the random targets")
    p.add_argument("--check-targets", type=int, default=200)
    p.add_argument("--check-seeds", type=int, default=128)
    p.add_argument("--train-samples", type=int, help="default: the library's for the arm")
    p.add_argument("--train-seeds", type=int, help="default: the library's for the arm")
    p.add_argument("--rays", type=int, nargs=2, metavar=("ELEVATIONS", "AZIMUTHS"),
                   help="train on sphere_directions(ELEVATIONS, AZIMUTHS) (default: "
                        "spatial.train's rays)")
    p.add_argument("--fallback-seeds", type=int, default=FALLBACK_SEEDS)
    p.add_argument("--repeats", type=int, default=3, help="timed warm calls (median)")
    p.add_argument("--sweep", action="store_true",
                   help="grade warm-start configurations instead of the methods")
    p.add_argument("--json", metavar="OUT")
    args = p.parse_args()
    chain = load_chain(args.preset)
    samples, seeds = training_defaults(chain)  # the library's, for the arm's kind of table
    args.train_samples = args.train_samples or samples
    args.train_seeds = args.train_seeds or seeds
    log(f"{chain.name}: training {args.train_samples} samples x {args.train_seeds} seeds ...")
    start = time.perf_counter()
    rays = {} if args.rays is None else {"directions": spatial.sphere_directions(*args.rays)}
    table = spatial.train(chain, n_samples=args.train_samples, n_seeds=args.train_seeds,
                          seed=TRAIN_SEED, progress=True, **rays)
    train_s = time.perf_counter() - start
    if args.sweep and not len(table.directions):
        raise SystemExit("--sweep: needs a ray table (an atlas has only neighbours)")
    reach = spatial.pitch_reach(chain)
    targets = spatial.random_targets(chain, args.targets, seed=args.target_seed, band=BAND)
    log(f"reference: {args.targets} targets x {args.seeds} seeds ...")
    start = time.perf_counter()
    ref = spatial.multistart_solve(chain, targets, n_seeds=args.seeds, seed=REFERENCE_SEED)
    ref_s = time.perf_counter() - start
    graded = np.flatnonzero(np.asarray(ref.status) == Status.CONVERGED)
    log(f"reference check: {args.check_targets} targets x {args.check_seeds} seeds ...")
    check = graded[:args.check_targets]
    strong = spatial.multistart_solve(chain, targets[check], n_seeds=args.check_seeds,
                                      seed=REFERENCE_SEED + 1)
    found = np.asarray(strong.status) == Status.CONVERGED
    strong_key = "widest_reaches_strong" if args.sweep else "default_reaches_strong"
    if args.sweep:
        log("sweep ...")
        rows, sweep_check, widest = sweep(table, targets, ref, graded)
        default = subset(widest, check)
    else:
        log("COIN ...")
        methods = [evaluate(table, targets, ref, graded, m, args.fallback_seeds, args.repeats)
                   for m in spatial.METHODS]
        default = as_numpy(spatial.coin_solve(table, targets[check]))
    result = {
        "preset": chain.name, "joints": chain.n, "targets": args.targets,
        "target_seed": args.target_seed,
        "graded_targets": int(len(graded)),
        "target_radii_m": [BAND[0] * reach, BAND[1] * reach],
        "rays": int(len(table.directions)), "train_samples": int(len(table.radii)),
        "train_seeds": args.train_seeds, "train_seed": TRAIN_SEED, "train_s": train_s,
        "reference_seeds": args.seeds, "reference_seed": REFERENCE_SEED,
        "reference_s_per_task": ref_s / args.targets,
        "reference_check": {
            "targets": int(len(check)), "seeds": args.check_seeds,
            "strong_found": float(found.mean()),
            "reference_reaches_strong": float(np.mean(reaches_reference(
                subset(ref, check), strong, ETA_TOL, where=found)[found])),
            strong_key: float(np.mean(reaches_reference(default, strong, ETA_TOL,
                                                        where=found)[found]))},
        "fallback_seeds": args.fallback_seeds,
    }
    if args.sweep:
        result["sweep"], result["sweep_check"] = rows, sweep_check
        print(f"{chain.name}: {len(graded)} graded targets, reference {args.seeds} seeds "
              f"(seed {REFERENCE_SEED}; training seed {TRAIN_SEED}); reached the "
              f"{args.check_seeds}-seed optimum on "
              f"{100 * result['reference_check']['reference_reaches_strong']:.1f} % of "
              f"{len(check)}")
        print(sweep_table(rows))
        print("coin_solve itself, {n_candidates} / {over_the_top} / {n_neighbours}: rate "
              "{rate:.4%}, status differs on {status_differs}, max |eta difference| "
              "{max_eta_difference:.1e} kg m".format(**sweep_check))
    else:
        result["methods"] = methods
        print(json.dumps(result, indent=1))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=1)


if __name__ == "__main__":
    main()
