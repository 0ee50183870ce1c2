"""Is the default method global over the whole workspace, and with how many starts per target?

For each planar preset and a few seeded random arms: random reachable targets (uniform over
the annulus area), a multistart reference on another seed than training, then paper mode,
default mode without the fallback (and capped at one start per target), and default mode
with the fallback; per region (front domain -20..70 deg, whole workspace); the starts per
target (one everywhere but in the mixed cells, `training.lookup_arrays`). With --sweep, also
the global rate, starts per target and Newton iterations against the training rays, radius
samples and the cap on starts: how the defaults were chosen.

    python bench/global_convergence.py [--targets 2000] [--reference-seeds 1024]
        [--presets planar3 planar4 planar7] [--random-arms 3] [--sweep]
        [--json docs/global_convergence.json]
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import coin_jax as cj  # noqa: E402
from coin_jax.planar.coin import candidate_starts  # noqa: E402

FRONT_DEG = (-20.0, 70.0)
ETA_TOL = 1e-6
SWEEP_RAYS = (7, 13, 19, 25, 37)
SWEEP_SAMPLES = (64, 128)
SWEEP_CAPS = (1, 2, 4)


def workspace_targets(arm, count, rng):
    lo, hi = arm.inner_reach + 0.01 * arm.reach, 0.995 * arm.reach
    r = np.sqrt(rng.uniform(lo ** 2, hi ** 2, count))
    b = rng.uniform(-np.pi, np.pi, count)
    return np.stack([r * np.cos(b), r * np.sin(b)], -1)


def random_arm(rng, index):
    """The seeded random arms of tests/planar/test_coin.py's style: 3-6 links."""
    n = int(rng.integers(3, 7))
    lengths = rng.uniform(0.2, 0.8, n)
    return cj.PlanarArm.create(lengths, rng.uniform(0.5, 5.0, n),
                               lengths * rng.uniform(0.2, 0.8, n), name=f"random{index}-{n}")


def timed(fn):
    jax.block_until_ready(fn())  # compile apart
    start = time.perf_counter()
    out = jax.block_until_ready(fn())
    return out, time.perf_counter() - start


def starts_per_target(table, targets, cap=4):
    return float(np.asarray(candidate_starts(table, targets, cap, with_used=True)[2])
                 .sum(1).mean())


def evaluate(arm, count, reference_seeds, rng, sweep):
    name = arm.name
    print(f"[{name}] training ...", file=sys.stderr)
    start = time.perf_counter()
    table = cj.train(arm)
    train_s = time.perf_counter() - start
    targets = workspace_targets(arm, count, rng)
    print(f"[{name}] reference: {count} targets x {reference_seeds} seeds ...", file=sys.stderr)
    reference = cj.multistart_solve(arm, targets, n_seeds=reference_seeds, seed=1, progress=True)
    graded = np.asarray(reference.status) == cj.Status.CONVERGED
    beta = np.rad2deg(np.arctan2(targets[:, 1], targets[:, 0]))
    regions = {"front": graded & (beta >= FRONT_DEG[0]) & (beta <= FRONT_DEG[1]),
               "whole": graded}

    def rate(sol, mask):
        return float(cj.reaches_reference(sol, reference, ETA_TOL, where=graded)[mask].mean())

    paper, _ = timed(lambda: cj.coin_solve(table, targets, method="paper"))
    plain, plain_s = timed(lambda: cj.coin_solve(table, targets))
    single, _ = timed(lambda: cj.coin_solve(table, targets, n_candidates=1))
    full, path = cj.solve_with_fallback(table, targets)
    rescued = path == cj.SolvePath.FALLBACK
    fallback_s = 0.0  # the second pass alone, timed on the targets it re-solves
    if rescued.any():
        _, fallback_s = timed(lambda: cj.multistart_solve(arm, targets[rescued], n_seeds=64))
    full_s = plain_s + fallback_s
    rates = {}
    for region, mask in regions.items():
        rates[region] = {
            "targets": int(mask.sum()),
            "paper_mode_global": rate(paper, mask),
            "default_without_fallback_global": rate(plain, mask),
            "one_start_per_target_global": rate(single, mask),
            "default_with_fallback_global": rate(full, mask),
            "fallback_fraction": float(rescued[mask].mean()),
        }
    it = np.asarray(plain.iterations)
    result = {"arm": arm.to_dict(), "training_s": train_s,
              "rays": len(table.directions), "samples": len(table.radii),
              "reference_failed": int((~graded).sum()), "regions": rates,
              "starts_per_target": starts_per_target(table, targets),
              "mixed_share": table.device["mixed_share"],
              "iterations": {"mean": float(it.mean()), "median": float(np.median(it)),
                             "max": int(it.max())},
              "us_per_task_without_fallback": plain_s / count * 1e6,
              "us_per_task_with_fallback": full_s / count * 1e6,
              "fallback_time_share": fallback_s / full_s if full_s else 0.0,
              "beaten_by_coin": int(np.sum(np.asarray(full.eta)[graded] <
                                           np.asarray(reference.eta)[graded] - ETA_TOL))}
    if sweep:
        result["sweep"] = ray_sweep(arm, targets, reference, graded)
    return result


def ray_sweep(arm, targets, reference, graded):
    """Global rate (no fallback), starts per target and iterations against training rays x
    radius samples x the cap on starts per target: how the defaults were chosen."""
    rows = []
    for n_rays in SWEEP_RAYS:
        for n_samples in SWEEP_SAMPLES:
            start = time.perf_counter()
            table = cj.train(arm, n_samples=n_samples, n_rays=n_rays)
            train_s = time.perf_counter() - start
            for cap in SWEEP_CAPS:
                sol, seconds = timed(lambda: cj.coin_solve(table, targets, n_candidates=cap))
                ok = cj.reaches_reference(sol, reference, ETA_TOL, where=graded)[graded]
                rows.append({"rays": n_rays, "samples": n_samples, "cap": cap,
                             "global": float(ok.mean()), "misses": int((~ok).sum()),
                             "starts_per_target": starts_per_target(table, targets, cap),
                             "iterations_mean": float(np.mean(sol.iterations)),
                             "mixed_share": table.device["mixed_share"],
                             "training_s": train_s,
                             "us_per_task": seconds / len(targets) * 1e6})
                print(f"  sweep rays={n_rays} samples={n_samples} cap={cap}: "
                      f"{rows[-1]['global']:.4f} ({rows[-1]['misses']} missed), "
                      f"{rows[-1]['starts_per_target']:.3f} starts/target, "
                      f"{rows[-1]['iterations_mean']:.2f} its", file=sys.stderr)
    return rows


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--targets", type=int, default=2000)
    p.add_argument("--reference-seeds", type=int, default=1024)
    p.add_argument("--presets", nargs="*", default=["planar3", "planar4", "planar7"])
    p.add_argument("--random-arms", type=int, default=3)
    p.add_argument("--sweep", action="store_true")
    p.add_argument("--json", default=None)
    args = p.parse_args()
    rng = np.random.default_rng(2026)
    arm_rng = np.random.default_rng(2027)
    arms = [cj.preset(name) for name in args.presets] + \
        [random_arm(arm_rng, i) for i in range(args.random_arms)]
    out = {"date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
           "machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
           "load_average_1min": os.getloadavg()[0], "jax": jax.__version__,
           "targets": args.targets, "reference_seeds": args.reference_seeds, "arms": {}}
    for arm in arms:
        out["arms"][arm.name] = r = evaluate(arm, args.targets, args.reference_seeds, rng,
                                             args.sweep)
        for region, v in r["regions"].items():
            print(f"{arm.name:12s} {region:6s} n={v['targets']:5d} paper "
                  f"{v['paper_mode_global']:.4f} default {v['default_without_fallback_global']:.4f}"
                  f" one start {v['one_start_per_target_global']:.4f} +fallback "
                  f"{v['default_with_fallback_global']:.4f} fallback used "
                  f"{v['fallback_fraction']:.4f}")
        print(f"{arm.name:12s} {r['rays']} rays x {r['samples']} samples (trained in "
              f"{r['training_s']:.1f} s); {r['starts_per_target']:.3f} starts/target, mixed "
              f"share {r['mixed_share']:.4f}; iterations mean {r['iterations']['mean']:.2f} max "
              f"{r['iterations']['max']}; {r['us_per_task_without_fallback']:.2f} us/task; "
              f"reference failed on {r['reference_failed']}; COIN beat the reference on "
              f"{r['beaten_by_coin']}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
