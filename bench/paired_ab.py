"""A change measured against the code before it, in one process, calls paired and alternating.

    python bench/paired_ab.py REF --kind spatial --table T.npz [--targets 1] [--pairs 200]
    python bench/paired_ab.py REF --kind planar  --table T.npz [--targets 100000] [--pairs 10]
    python bench/paired_ab.py REF --kind knot    --table T.npz [--targets 500] [--pairs 20]
    ... [--new-table T2.npz]

On a shared machine the same program can run 2x slower an hour later (docs/design.md,
pitfalls), so figures from separate runs cannot tell a 10 % change from the drift. Here REF
(a commit or branch of this repository) has its `coin_jax` package extracted by `git archive`
into a temporary directory as `coin_jax_ref` and imported beside the working tree's
`coin_jax`. Both load the table (the new side `--new-table` where given: a change that a
table carries, trained again by the new code; REF's loader may not read its fields) and
solve the same targets through `coin_solve` (a first call each compiles, untimed); then pair
k times one call of each, old first for even k and new first for odd k, on the k-th slice of
a pool of targets, and keeps the ratio new / old.
Printed: both sides' median and min per task, the pairs' median ratio with its interquartile
range, and whether the answers agree (statuses, iterations, eta where both converged).
Spatial targets: `spatial.random_targets`, or on a chain with finite joint limits postures
drawn within them (`spatial.atlas.sample_targets`). `knot` tracks `coin-jax track`'s default
knot of --targets waypoints (`spatial.track`, keyed mode) in every call, with a spatial table;
its times are per waypoint. `--compile` times first calls instead: every call follows
`jax.clear_caches()`, so it traces, compiles and runs once (seconds per call). Progress on
stderr.
"""

from __future__ import annotations

import argparse
import importlib
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

REPO = Path(__file__).resolve().parents[1]


def log(*args):
    print(*args, file=sys.stderr, flush=True)


def import_ref(ref: str, into: Path):
    """REF's coin_jax package as the module `coin_jax_ref` (its imports are relative)."""
    archive = subprocess.run(["git", "-C", str(REPO), "archive", ref, "coin_jax"],
                             capture_output=True, check=False)
    if archive.returncode:
        raise SystemExit(f"REF: git archive {ref!r} failed: {archive.stderr.decode().strip()}")
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive.stdout, check=True)
    (into / "coin_jax").rename(into / "coin_jax_ref")
    sys.path.insert(0, str(into))
    return importlib.import_module("coin_jax_ref")


def solver(package, kind: str, table_path: str):
    """(table, solve(table, targets) -> Solution) of one package."""
    if kind == "knot":
        return package.spatial.SpatialTable.load(table_path), lambda table, points: \
            package.spatial.track(table, points, "keyed").solution
    if kind == "spatial":
        return package.spatial.SpatialTable.load(table_path), package.spatial.coin_solve
    return package.core.table_file.load_table(table_path), package.planar.coin_solve


def target_pool(package, kind: str, table, count: int, seed: int):
    if kind == "knot":
        return package.spatial.tracking.default_knot(table, count)
    if kind == "planar":
        return np.asarray(package.planar.random_targets(table.arm, count, seed))
    limits = np.asarray(table.arm.joint_limits)
    if np.isfinite(limits).any():
        return np.asarray(package.spatial.atlas.sample_targets(table.arm, count, seed))
    return np.asarray(package.spatial.random_targets(table.arm, count, seed=seed))


def agreement(old, new) -> str:
    so, sn = np.asarray(old.status), np.asarray(new.status)
    both = (so == 0) & (sn == 0)
    deta = np.abs(np.asarray(old.eta) - np.asarray(new.eta))[both]
    return (f"statuses equal {np.mean(so == sn):.4f}, iterations equal "
            f"{np.mean(np.asarray(old.iterations) == np.asarray(new.iterations)):.4f}, "
            f"converged {np.mean(so == 0):.4f} / {np.mean(sn == 0):.4f}, max |d eta| where both "
            f"converged {deta.max() if deta.size else float('nan'):.2e} kg m")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("ref", help="the commit or branch to compare against")
    parser.add_argument("--kind", choices=("spatial", "planar", "knot"), required=True)
    parser.add_argument("--table", required=True, help="a saved table both versions load")
    parser.add_argument("--new-table", help="the new side's table instead (default --table)")
    parser.add_argument("--targets", type=int, default=1, help="targets per call")
    parser.add_argument("--pairs", type=int, default=50)
    parser.add_argument("--seed", type=int, default=5)
    parser.add_argument("--compile", action="store_true",
                        help="time first calls (after jax.clear_caches()), compile included")
    args = parser.parse_args(argv)
    if args.targets < 1 or args.pairs < 1:
        parser.error("--targets and --pairs: expected >= 1")
    jax.config.update("jax_enable_x64", True)
    import coin_jax
    with tempfile.TemporaryDirectory() as tmp:
        sides = {"old": solver(import_ref(args.ref, Path(tmp)), args.kind, args.table),
                 "new": solver(coin_jax, args.kind, args.new_table or args.table)}
        pool = target_pool(coin_jax, args.kind, sides["new"][0], args.targets * (
            1 if args.kind == "knot" else min(args.pairs, 8)), args.seed)
        first = {}
        for name, (table, solve) in sides.items():
            start = time.perf_counter()
            first[name] = jax.block_until_ready(solve(table, pool[:args.targets]))
            log(f"{name}: first call {time.perf_counter() - start:.1f} s")
        times = {"old": [], "new": []}
        slices = len(pool) // args.targets
        for k in range(args.pairs):
            part = pool[(k % slices) * args.targets:][:args.targets]
            for name in ("old", "new") if k % 2 == 0 else ("new", "old"):
                table, solve = sides[name]
                if args.compile:
                    jax.clear_caches()
                start = time.perf_counter()
                jax.block_until_ready(solve(table, part))
                elapsed = time.perf_counter() - start
                times[name].append(elapsed if args.compile else elapsed / args.targets * 1e6)
            if (k + 1) % max(args.pairs // 10, 1) == 0:
                log(f"pairs {k + 1}/{args.pairs}")
    old, new = np.array(times["old"]), np.array(times["new"])
    ratio = new / old
    print(f"{args.kind}, {args.targets} target(s) per call, {args.pairs} pairs"
          f"{' of first calls' if args.compile else ''}, against {args.ref}:")
    unit = "s per first call" if args.compile else "us/waypoint" if args.kind == "knot" \
        else "us/task"
    print(f"  old: median {np.median(old):.2f} min {old.min():.2f} {unit}")
    print(f"  new: median {np.median(new):.2f} min {new.min():.2f} {unit}")
    print(f"  new / old per pair: median {np.median(ratio):.3f} (interquartile "
          f"{np.percentile(ratio, 25):.3f}-{np.percentile(ratio, 75):.3f})")
    print(f"  first call's answers: {agreement(first['old'], first['new'])}")


if __name__ == "__main__":
    main()
