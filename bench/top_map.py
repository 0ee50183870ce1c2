"""How large the over-the-top map must be: the lanes it skips against the targets it loses.

    python bench/top_map.py --table T.npz [--map-targets 5000 10000] [--cells 18x24 36x24]
                            [--grow 1 2] [--held-out 14000] [--target-seed 1] [--json OUT]

T is a ray table (`coin-jax train --arm spatial11|turntable4`). For each map size M, M map
targets drawn and solved as training does (`spatial.top_map.map_targets`, `top_needed`),
and held-out targets (`spatial.random_targets`: the band of bench/spatial_global.py,
`--target-seed`) from every one of COIN's default starts, over the top everywhere
(`spatial.coin.coin_lanes`). Then for each M, cell grid and growth: the map training would
learn (`top_map.top_cells`), and on the held-out targets how many lose the best of all their
lanes (the best of the lanes the map keeps is higher by more than `REFERENCE_TOL`, 1e-6 kg
m, or none converged), the share of targets whose over-the-top pair still runs, Newton
iterations per target summed over its lanes, and its slowest lane (what one target waits
for); and whether the table's own map is the one of the default size, grid and growth.
Progress on stderr; a Markdown table on stdout.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time

import jax
import numpy as np


def log(*args):
    print(*args, file=sys.stderr, flush=True)


def cell_grid(text: str) -> tuple[int, int]:
    try:
        rows, columns = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected ROWSxCOLUMNS (e.g. 18x24), got {text!r}")
    if rows < 1 or columns < 1:
        raise argparse.ArgumentTypeError(f"expected positive counts, got {text!r}")
    return rows, columns


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--table", required=True, help="a ray table (TABLE.npz)")
    p.add_argument("--map-targets", type=int, nargs="+", default=[5000, 10000])
    p.add_argument("--cells", type=cell_grid, nargs="+", default=[(18, 24), (36, 24), (18, 12)])
    p.add_argument("--grow", type=int, nargs="+", default=[1],
                   help="rings of cells added around the marked ones")
    p.add_argument("--train-seed", type=int, default=0, help="the table's training seed")
    p.add_argument("--held-out", type=int, default=14000)
    p.add_argument("--target-seed", type=int, default=1)
    p.add_argument("--json", metavar="OUT")
    args = p.parse_args(argv)
    if min(args.map_targets) < 1 or args.held_out < 1 or min(args.grow) < 0:
        p.error("--map-targets, --held-out: expected >= 1; --grow: >= 0")
    jax.config.update("jax_enable_x64", True)
    from coin_jax import SolverOptions, Status, spatial
    from coin_jax.core.batching import chunked
    from coin_jax.core.selection import REFERENCE_TOL
    from coin_jax.spatial import coin, top_map
    try:
        table = spatial.SpatialTable.load(args.table)
    except ValueError as exc:
        p.error(str(exc))
    if table.kind != "rays":
        p.error(f"--table: {args.table} is an atlas; the over-the-top map is a ray table's")
    data, _, _, axis, floor = coin.coin_arguments(table, "coin", coin.DEFAULT_CANDIDATES, None,
                                                  True, None)
    n_top = top_map.top_lanes(table)
    needed = {}  # map size -> (map targets, where the pair was needed)
    for m in sorted(set(args.map_targets)):
        map_t = top_map.map_targets(table, m, args.train_seed)
        start = time.perf_counter()
        needed[m] = map_t, top_map.top_needed(table, map_t, progress=True)
        log(f"{m} map targets in {time.perf_counter() - start:.1f} s")
    held = spatial.random_targets(table.arm, args.held_out, seed=args.target_seed)
    lanes = jax.jit(lambda t: coin.coin_lanes(table.arm, data, table.centre, t,
                                              SolverOptions(), axis, over_the_top=True,
                                              floor=floor))
    start = time.perf_counter()
    held_lanes = chunked(lanes, held, coin.CHUNK, progress=True, desc="held-out targets",
                         fill=np.nan)
    log(f"{len(held)} held-out targets x {held_lanes.status.shape[1]} lanes in "
        f"{time.perf_counter() - start:.1f} s")
    eta = np.where(held_lanes.status == Status.CONVERGED, held_lanes.eta, np.inf)
    its = np.asarray(held_lanes.iterations)
    best = eta.min(1)
    rows, own = [], None
    for m, (map_t, need) in needed.items():
        for cells, grow in itertools.product(args.cells, args.grow):
            cells_map = top_map.top_cells(table.centre, map_t[need], cells, grow)
            if (m, cells, grow) == (top_map.MAP_TARGETS, top_map.CELLS, top_map.GROW) and \
                    table.top_cells is not None:
                own = bool(np.array_equal(cells_map, table.top_cells))
            tried = cells_map[top_map.cells_of(table.centre, held, cells)]
            run = np.ones(eta.shape, bool)
            run[:, -n_top:] = tried[:, None]
            kept = np.where(run, eta, np.inf).min(1)
            lost = np.isfinite(best) & ~(kept <= best + REFERENCE_TOL)
            rows.append({"map_targets": m, "needed": int(need.sum()),
                         "cells": f"{cells[0]}x{cells[1]}", "grow": grow,
                         "marked": int(cells_map.sum()), "lost": int(lost.sum()),
                         "pair_runs": float(tried.mean()),
                         "lane_its_all": float(its.sum(1).mean()),
                         "lane_its_map": float(np.where(run, its, 0).sum(1).mean()),
                         "slowest_all": float(its.max(1).mean()),
                         "slowest_map": float(np.where(run, its, 0).max(1).mean())})
    print(f"{table.arm.name}: {args.held_out} held-out targets (seed {args.target_seed})")
    print("| map targets | needed the pair | cells | grown | marked | lost | pair runs | "
          "lane-its per target, all -> map | slowest lane, all -> map |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['map_targets']} | {r['needed']} | {r['cells']} | {r['grow']} | "
              f"{r['marked']} | {r['lost']} | "
              f"{r['pair_runs']:.0%} | {r['lane_its_all']:.1f} -> {r['lane_its_map']:.1f} | "
              f"{r['slowest_all']:.1f} -> {r['slowest_map']:.1f} |")
    if own is not None:
        print(f"the table's own map equals the row of {top_map.MAP_TARGETS} targets and "
              f"{top_map.CELLS[0]}x{top_map.CELLS[1]} cells: {'yes' if own else 'no'}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"arm": table.arm.name, "held_out": args.held_out,
                       "target_seed": args.target_seed, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
