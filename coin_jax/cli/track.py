"""`coin-jax track`: spatial COIN trajectory tracking (Fig 7).

Trains the arm along rays from its COIN centre (or loads --table), tracks the trajectory in
one jitted call, optionally checks a subsample against the multistart optimum, and writes
DIR/track.csv (columns index,px,py,pz,status,iterations,residual,eta,q1..qn),
DIR/summary.json, the figure DIR/spatial_track.png and the animation DIR/track.gif (or the
PNG strip DIR/track_strip.png without a GIF writer).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from .arms import add_arm_options, resolve_arm, table_for
from .options import finite_float, non_negative_int, output_dir, positive_float, positive_int

TRACK_TRAINING = {"samples": 32, "seeds": 32}


def add_parser(subparsers) -> None:
    """Register `track --arm PRESET|ROBOT.urdf | --table TABLE.npz --trajectory ... --out DIR`."""
    t = subparsers.add_parser("track", help="spatial COIN trajectory tracking (Fig 7)")
    add_arm_options(t, "spatial preset name or ROBOT.urdf (or give --table)")
    t.add_argument("--table", help="TABLE.npz from `coin-jax train` (skips training)")
    t.add_argument("--trajectory", default="knot",
                   help="knot (trefoil), circle, line, or FILE.csv with header px,py,pz")
    t.add_argument("--mode", choices=("coin", "keyed", "continuation"), default="coin",
                   help="coin: every waypoint by COIN; keyed: every --stride-th by COIN, those "
                        "between from their keys' optima; continuation: each from the last")
    t.add_argument("--stride", type=positive_int,
                   help="keyed mode: waypoints per key (default 8)")
    t.add_argument("--points", type=positive_int, default=500,
                   help="waypoints of a built-in trajectory (default 500)")
    t.add_argument("--distance", type=finite_float, help="trajectory middle ahead of the COIN centre, m "
                   "(default 0.55 of the reach)")
    t.add_argument("--size", type=positive_float, help="trajectory scale, m (default 0.05 of the reach)")
    t.add_argument("--samples", type=positive_int, default=TRACK_TRAINING["samples"],
                   help=f"training samples along each ray (default {TRACK_TRAINING['samples']})")
    t.add_argument("--seeds", type=positive_int, default=TRACK_TRAINING["seeds"],
                   help="multistart seeds per sample and for --check "
                        f"(default {TRACK_TRAINING['seeds']})")
    t.add_argument("--check", type=non_negative_int, default=0,
                   help="compare this many evenly spaced waypoints with the multistart optimum")
    t.add_argument("--out", required=True, help="output directory")
    t.set_defaults(func=run)


# ------------------------------------------------------------------------------- track
REFERENCE_SEED = 1  # the --check multistart draws other seeds than training (seed 0)


def _points(args, centre, reach):
    from ..spatial.tracking import DISTANCE, SIZE, TRAJECTORIES
    from .tasks import read_tasks

    name = "trefoil" if args.trajectory == "knot" else args.trajectory
    if name in TRAJECTORIES:
        distance = args.distance if args.distance is not None else DISTANCE * reach
        size = args.size if args.size is not None else SIZE * reach
        return TRAJECTORIES[name](args.points, centre, distance, size)
    if not Path(args.trajectory).is_file():
        raise ValueError(f"--trajectory: {args.trajectory!r} is neither knot, circle, line nor "
                         "an existing FILE.csv")
    return read_tasks(args.trajectory, "spatial")


def _write_track_csv(path: Path, chain, points, solution) -> None:
    from ..core.files import atomic_open
    from .tasks import output_header, write_rows

    with atomic_open(path, "w", newline="") as f:
        f.write(",".join(output_header(chain.n, "spatial", index=True)) + "\n")
        write_rows(f, points, solution, chain, first_index=0)


def run(args) -> None:
    import jax
    import numpy as np

    from ..core.files import atomic_write
    from ..core.selection import reaches_reference
    from ..core.solution import Status
    from ..plotting import animate_spatial_tracking, plot_spatial_tracking
    from ..spatial import SpatialChain, multistart_solve
    from ..spatial.tracking import KEY_STRIDE, summary, table_reach, track

    if not args.arm and not args.table:
        raise ValueError("--arm or --table is required")
    if args.stride is not None and args.mode != "keyed":
        raise ValueError(f"--stride: only for --mode keyed (not {args.mode})")
    stride = KEY_STRIDE if args.stride is None else args.stride
    out = output_dir(args.out)
    chain = resolve_arm(args.arm, args.tip, args.base) if args.arm else None
    if chain is not None and not isinstance(chain, SpatialChain):
        raise ValueError(f"--arm: track needs a spatial arm (a spatial preset or ROBOT.urdf), "
                         f"not the planar {args.arm!r}")
    if chain is None:
        from ..api import load_table
        table = load_table(args.table)
        if not isinstance(table.arm, SpatialChain):
            raise ValueError(f"{args.table}: a planar table; track needs a spatial one")
    else:
        table = table_for(chain, args.table, args.samples, args.seeds)
    chain = table.arm
    points = _points(args, table.centre, table_reach(table))
    out.mkdir(exist_ok=True)
    t0 = time.perf_counter()
    result = jax.block_until_ready(track(table, points, args.mode, stride=stride))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    result = jax.block_until_ready(track(table, points, args.mode, stride=stride))
    run_s = time.perf_counter() - t0
    training = {"table": args.table} if args.table else {"samples": args.samples,
                                                         "seeds": args.seeds}
    report = {"arm": chain.name, "mode": args.mode,
              **({"stride": stride} if args.mode == "keyed" else {}), **summary(result),
              "compile_and_run_s": first, "run_s": run_s,
              "us_per_point": 1e6 * run_s / len(points),
              "training": {**training, "jumps": int(np.sum(table.jumps))}}
    if args.check:
        idx = np.linspace(0, len(points) - 1, args.check).round().astype(int)
        ref = multistart_solve(chain, points[idx], n_seeds=args.seeds, seed=REFERENCE_SEED)
        ours = type(result.solution)(*(x[idx] for x in result.solution))
        graded = ref.status == Status.CONVERGED
        report["global_rate"] = float(np.mean(reaches_reference(ours, ref, where=graded)[graded])) \
            if graded.any() else None
        report["checked_points"] = int(graded.sum())
        report["reference_failed_points"] = int((~graded).sum())
    _write_track_csv(out / "track.csv", chain, points, result.solution)
    plot_spatial_tracking(chain, points, result, out / "spatial_track.png",
                          every=max(1, len(points) // 20))
    report["animation"] = animate_spatial_tracking(chain, points, result, out).name
    atomic_write(out / "summary.json", (json.dumps(report, indent=2) + "\n").encode())
    print(json.dumps(report, indent=2))
