"""`coin-jax track`: spatial COIN trajectory tracking (Fig 7).

Registered by `coin_jax.cli` with `add_spatial_parser(subparsers)`. Trains the arm along the
x-axis from its COIN centre, tracks the trajectory in one jitted call, optionally checks a
subsample against the multistart optimum, and writes DIR/track.csv (columns
index,px,py,pz,status,iterations,residual,eta,q1..qn), DIR/summary.json and the figure
DIR/spatial_track.png. Heavy imports happen in the handler.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

TRAJECTORY_NAMES = ("knot", "trefoil", "circle", "line")


def add_spatial_parser(subparsers) -> None:
    """Register `track --arm PRESET|ROBOT.urdf [--tip LINK] --trajectory ... --out DIR`."""
    t = subparsers.add_parser("track", help="spatial COIN trajectory tracking (Fig 7)")
    t.add_argument("--arm", required=True, help="spatial preset name or ROBOT.urdf")
    t.add_argument("--tip", help="tip link of a URDF arm")
    t.add_argument("--base", help="base link of a URDF arm (default: the root link)")
    t.add_argument("--trajectory", default="knot",
                   help="knot (trefoil), circle, line, or FILE.csv with header px,py,pz")
    t.add_argument("--mode", choices=("coin", "continuation"), default="coin")
    t.add_argument("--points", type=int, default=500, help="waypoints of a built-in trajectory")
    t.add_argument("--distance", type=float, help="trajectory middle ahead of the COIN centre, m "
                   "(default 0.55 of the reach)")
    t.add_argument("--size", type=float, help="trajectory scale, m (default 0.05 of the reach)")
    t.add_argument("--samples", type=int, default=32, help="training samples along x")
    t.add_argument("--seeds", type=int, default=32, help="multistart seeds per sample")
    t.add_argument("--check", type=int, default=0,
                   help="compare this many evenly spaced waypoints with the multistart optimum")
    t.add_argument("--out", required=True, help="output directory")
    t.set_defaults(func=cmd_track)


def _chain(args):
    from .spatial import spatial_presets
    from .urdf import load_urdf

    if args.arm.endswith(".urdf"):
        if not args.tip:
            raise ValueError("--tip LINK is required with a URDF arm")
        return load_urdf(args.arm, tip=args.tip, base=args.base)
    presets = spatial_presets()
    if args.arm not in presets:
        raise ValueError(f"--arm: {args.arm!r} is neither a spatial preset "
                         f"({', '.join(presets)}) nor a .urdf file")
    return presets[args.arm]


def _points(args, centre, reach):
    import numpy as np

    from .tracking import TRAJECTORIES

    name = "trefoil" if args.trajectory == "knot" else args.trajectory
    if name in TRAJECTORIES:
        distance = args.distance if args.distance is not None else 0.55 * reach
        size = args.size if args.size is not None else 0.05 * reach
        return TRAJECTORIES[name](args.points, centre, distance, size)
    data = np.genfromtxt(args.trajectory, delimiter=",", names=True)
    if data.dtype.names is None or not {"px", "py", "pz"} <= set(data.dtype.names):
        raise ValueError(f"{args.trajectory}: expected a CSV with header px,py,pz")
    return np.stack([data["px"], data["py"], data["pz"]], -1).reshape(-1, 3)


def cmd_track(args) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    from .multistart import reaches_reference
    from .newton import STATUS_LABELS
    from .plotting import plot_spatial_tracking
    from .spatial import multistart_solve, spatial_train
    from .tracking import summary, track

    try:
        chain = _chain(args)
        table = spatial_train(chain, n_samples=args.samples, n_seeds=args.seeds)
        reach = float(table.radii[-1] / 0.95)
        points = _points(args, table.centre, reach)
    except (ValueError, OSError) as exc:
        print(f"coin-jax track: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    result = jax.block_until_ready(track(table, points, args.mode))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    result = jax.block_until_ready(track(table, points, args.mode))
    run = time.perf_counter() - t0
    report = {"arm": chain.name, "mode": args.mode, **summary(result),
              "compile_and_run_s": first, "run_s": run,
              "us_per_point": 1e6 * run / len(points),
              "training": {"samples": args.samples, "seeds": args.seeds,
                           "jumps": int(table.jumps.sum())}}
    if args.check:
        idx = np.linspace(0, len(points) - 1, args.check).round().astype(int)
        ref = multistart_solve(chain, points[idx], n_seeds=args.seeds)
        ours = type(result.solution)(*(x[idx] for x in result.solution))
        report["global_rate"] = float(np.mean(reaches_reference(ours, ref)))
        report["checked_points"] = int(len(idx))
    sol = result.solution
    header = "index,px,py,pz,status,iterations,residual,eta," + ",".join(
        f"q{i + 1}" for i in range(chain.n))
    rows = [",".join([str(k), *(f"{v:.9g}" for v in points[k]), STATUS_LABELS[sol.status[k]],
                      str(sol.iterations[k]), f"{sol.residual[k]:.3g}", f"{sol.eta[k]:.9g}",
                      *(f"{v:.9g}" for v in sol.q[k])]) for k in range(len(points))]
    (out / "track.csv").write_text(header + "\n" + "\n".join(rows) + "\n")
    (out / "summary.json").write_text(json.dumps(report, indent=2) + "\n")
    plot_spatial_tracking(chain, points, result, out / "spatial_track.png",
                          every=max(1, len(points) // 20))
    print(json.dumps(report, indent=2))
    return 0


def main(argv=None) -> int:
    """Stand-alone entry (python -m coin_jax.spatial_cli track ...) until cli.py registers it."""
    parser = argparse.ArgumentParser(prog="coin-jax")
    add_spatial_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
