"""Trajectory tracking's modes on one knot: time, and keyed mode's answers against coin mode's.

    python bench/keyed_tracking.py --table T.npz [--points 500] [--strides 4,8,16,32]
        [--repeats 7]

The trajectory is `coin-jax track`'s default knot for the table (`tracking.default_knot`: a
trefoil 0.55 of the reach ahead of the COIN centre, 0.05 of the reach in size; reach = the
table's last radius / 0.95).
Every mode is timed as `spatial.track` after its first (compiling) call, median of --repeats.
coin mode solves every waypoint by COIN on its own; keyed mode at each stride is graded
against it waypoint by waypoint: above coin's eta by more than REFERENCE_TOL (a missed global
optimum), below it, and not converged. Progress on stderr, the table on stdout.
"""

from __future__ import annotations

import argparse
import sys

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

from coin_jax import spatial  # noqa: E402
from coin_jax.core.selection import REFERENCE_TOL  # noqa: E402
from coin_jax.core.solution import Status  # noqa: E402
from coin_jax.core.timing import time_call  # noqa: E402
from coin_jax.spatial import tracking  # noqa: E402


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--table", required=True, help="a spatial TABLE.npz (`coin-jax train`)")
    parser.add_argument("--points", type=int, default=500)
    parser.add_argument("--strides", default="4,8,16,32")
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args(argv)
    table = spatial.SpatialTable.load(args.table)
    points = tracking.default_knot(table, args.points)
    rows = []
    for mode, stride in [("coin", None), ("continuation", None)] + [
            ("keyed", int(s)) for s in args.strides.split(",")]:
        print(f"{mode} {stride or ''} ...", file=sys.stderr, flush=True)
        kw = {} if stride is None else {"stride": stride}
        _, seconds = time_call(lambda: tracking.track(table, points, mode, **kw),
                               repeats=args.repeats)
        result = tracking.track(table, points, mode, **kw)
        sol = result.solution
        if mode == "coin":
            coin = sol
        rows.append((mode if stride is None else f"keyed, stride {stride}", seconds * 1e3,
                     int(np.sum(sol.status != Status.CONVERGED)),
                     int(np.sum(sol.eta > coin.eta + REFERENCE_TOL)),
                     int(np.sum(sol.eta < coin.eta - REFERENCE_TOL)),
                     float(np.median(sol.iterations)), int(result.jumps.sum())))
    print(f"{args.points} waypoints, {len(table.directions)} rays x {len(table.radii)} radii; "
          f"eta compared with coin mode's at every waypoint (tolerance {REFERENCE_TOL} kg m)")
    print("| mode | ms | not converged | above coin's eta | below | median iterations | jumps |")
    print("|---|---|---|---|---|---|---|")
    for name, ms, failed, above, below, its, jumps in rows:
        print(f"| {name} | {ms:.1f} | {failed} | {above} | {below} | {its:.0f} | {jumps} |")


if __name__ == "__main__":
    main()
