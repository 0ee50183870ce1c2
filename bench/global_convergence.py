"""Is the default method global over the whole workspace?

For each planar preset: random reachable targets (uniform over the annulus area), a
multistart reference, then paper mode, default mode without the fallback, and default mode
with it; per region (front domain -20..70 deg, whole workspace). With --sweep, also the
global rate against the number of training rays and warm-start candidates.

    python bench/global_convergence.py [--targets 2000] [--presets planar3 planar4 planar7]
        [--sweep] [--json docs/global_convergence.json]
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import coin_jax as cj  # noqa: E402

FRONT_DEG = (-20.0, 70.0)
ETA_TOL = 1e-6


def workspace_targets(arm, count, rng):
    lo, hi = arm.inner_reach + 0.01 * arm.reach, 0.995 * arm.reach
    r = np.sqrt(rng.uniform(lo ** 2, hi ** 2, count))
    b = rng.uniform(-np.pi, np.pi, count)
    return np.stack([r * np.cos(b), r * np.sin(b)], -1)


def timed(fn):
    jax.block_until_ready(fn())  # compile apart
    start = time.perf_counter()
    out = jax.block_until_ready(fn())
    return out, time.perf_counter() - start


def evaluate(name, count, reference_seeds, rng, sweep):
    arm = cj.preset(name)
    print(f"[{name}] training ...", file=sys.stderr)
    table = cj.train(arm, progress=True)
    targets = workspace_targets(arm, count, rng)
    print(f"[{name}] reference: {count} targets x {reference_seeds} seeds ...", file=sys.stderr)
    reference = cj.multistart_solve(arm, targets, n_seeds=reference_seeds, seed=1, progress=True)
    beta = np.rad2deg(np.arctan2(targets[:, 1], targets[:, 0]))
    regions = {"front": (beta >= FRONT_DEG[0]) & (beta <= FRONT_DEG[1]),
               "whole": np.ones(count, bool)}

    paper, _ = timed(lambda: cj.coin_solve(table, targets, method="paper"))
    plain, plain_s = timed(lambda: cj.coin_solve(table, targets))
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
            "paper_mode_global": float(cj.reaches_reference(paper, reference, ETA_TOL)[mask].mean()),
            "default_without_fallback_global":
                float(cj.reaches_reference(plain, reference, ETA_TOL)[mask].mean()),
            "default_with_fallback_global":
                float(cj.reaches_reference(full, reference, ETA_TOL)[mask].mean()),
            "fallback_fraction": float((path == cj.SolvePath.FALLBACK)[mask].mean()),
            "reference_failed": int((np.asarray(reference.status) != cj.Status.CONVERGED)[mask].sum()),
        }
    it = np.asarray(plain.iterations)
    result = {"regions": rates, "iterations": {"median": float(np.median(it)), "max": int(it.max())},
              "us_per_task_without_fallback": plain_s / count * 1e6,
              "us_per_task_with_fallback": full_s / count * 1e6,
              "fallback_time_share": fallback_s / full_s if full_s else 0.0,
              "beaten_by_coin": int(np.sum(np.asarray(full.eta) < np.asarray(reference.eta) - ETA_TOL))}
    if sweep:
        result["sweep"] = ray_sweep(arm, targets, reference)
    return result


def ray_sweep(arm, targets, reference):
    """Global rate (no fallback) against training rays x candidates: how the default was chosen."""
    rows = []
    for n_rays in (1, 3, 5, 7, 9):
        table = cj.train(arm, n_samples=100, n_seeds=512, n_rays=n_rays)
        for n_cand in (1, 2, 4, 6):
            if n_cand > 2 * n_rays:
                continue
            sol, seconds = timed(lambda: cj.coin_solve(table, targets, n_candidates=n_cand))
            rows.append({"rays": n_rays, "candidates": n_cand,
                         "global": float(cj.reaches_reference(sol, reference, ETA_TOL).mean()),
                         "us_per_task": seconds / len(targets) * 1e6})
            print(f"  sweep rays={n_rays} candidates={n_cand}: {rows[-1]['global']:.4f}",
                  file=sys.stderr)
    return rows


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--targets", type=int, default=2000)
    p.add_argument("--reference-seeds", type=int, default=2048)
    p.add_argument("--presets", nargs="+", default=["planar3", "planar4", "planar7"])
    p.add_argument("--sweep", action="store_true")
    p.add_argument("--json", default=None)
    args = p.parse_args()
    rng = np.random.default_rng(2026)
    out = {"date": datetime.date.today().isoformat(), "machine": platform.processor() or
           platform.machine(), "cpus": __import__("os").cpu_count(), "jax": jax.__version__,
           "presets": {}}
    for name in args.presets:
        out["presets"][name] = r = evaluate(name, args.targets, args.reference_seeds, rng, args.sweep)
        for region, v in r["regions"].items():
            print(f"{name:8s} {region:6s} n={v['targets']:5d} paper {v['paper_mode_global']:.4f} "
                  f"default {v['default_without_fallback_global']:.4f} "
                  f"+fallback {v['default_with_fallback_global']:.4f} "
                  f"fallback used {v['fallback_fraction']:.4f} ref failed {v['reference_failed']}")
        print(f"{name:8s} iterations median {r['iterations']['median']:g} max "
              f"{r['iterations']['max']}; {r['us_per_task_without_fallback']:.2f} us/task, "
              f"{r['us_per_task_with_fallback']:.2f} with fallback (share "
              f"{r['fallback_time_share']:.1%}); COIN beat the reference on {r['beaten_by_coin']}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
