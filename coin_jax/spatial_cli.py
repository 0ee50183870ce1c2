"""The spatial side of the `coin-jax` command: spatial arms in `train` and `solve`, and
`coin-jax track` (Fig 7).

A spatial arm is a spatial preset (`coin-jax presets`, kind spatial) or ROBOT.urdf with
`--tip LINK` (and optionally `--base LINK`). `coin_jax.cli` uses `arm_kind`,
`resolve_chain`, `spatial_table` and `train_spatial`, and registers `track` with
`add_spatial_parser(subparsers)`. `track` trains the arm along rays from its COIN centre
(or loads `--table`), tracks the trajectory in one jitted call, optionally checks a
subsample against the multistart optimum, and writes DIR/track.csv (columns
index,px,py,pz,status,iterations,residual,eta,q1..qn), DIR/summary.json, the figure
DIR/spatial_track.png and the animation DIR/track.gif (or the PNG strip
DIR/track_strip.png without a GIF writer). Errors are ValueErrors (one line, exit
2 in `cli.main`). Heavy imports happen in the handlers.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from .cli_types import (check_output_file, finite_float, non_negative_int, positive_float,
                        positive_int)

SPATIAL_TRAINING = {"samples": 40, "seeds": 128}  # `spatial_train`'s defaults
TRACK_TRAINING = {"samples": 32, "seeds": 32}


def add_spatial_parser(subparsers) -> None:
    """Register `track --arm PRESET|ROBOT.urdf | --table TABLE.npz --trajectory ... --out DIR`."""
    t = subparsers.add_parser("track", help="spatial COIN trajectory tracking (Fig 7)")
    add_arm_options(t, "spatial preset name or ROBOT.urdf (or give --table)")
    t.add_argument("--table", help="TABLE.npz from `coin-jax train` (skips training)")
    t.add_argument("--trajectory", default="knot",
                   help="knot (trefoil), circle, line, or FILE.csv with header px,py,pz")
    t.add_argument("--mode", choices=("coin", "continuation"), default="coin")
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
    t.set_defaults(func=cmd_track)


def add_arm_options(parser, arm_help: str, required: bool = False) -> None:
    """--arm, and --tip / --base for a URDF arm."""
    parser.add_argument("--arm", required=required, help=arm_help)
    parser.add_argument("--tip", help="tip link of a URDF arm (required with ROBOT.urdf)")
    parser.add_argument("--base", help="base link of a URDF arm (default: the root link)")


# ------------------------------------------------------------------------------- arms
def _is_urdf(spec: str) -> bool:
    return spec.lower().endswith(".urdf")


def arm_kind(spec: str, tip: str | None = None, base: str | None = None) -> str:
    """'spatial' for a spatial preset or ROBOT.urdf, else 'planar' (a planar preset or
    ARM.json); --tip and --base belong to a URDF arm only."""
    from .spatial import spatial_preset_descriptions

    if (tip or base) and not _is_urdf(spec):
        raise ValueError(f"--tip/--base: only for a URDF arm, not for --arm {spec!r}")
    return "spatial" if _is_urdf(spec) or spec in spatial_preset_descriptions() else "planar"


def resolve_chain(spec: str, tip: str | None = None, base: str | None = None,
                  ignore_limits: bool = False):
    """The `SpatialChain` of --arm: a spatial preset or ROBOT.urdf from --base to --tip;
    `ignore_limits` (--ignore-limits) drops its joint limits."""
    from .spatial import spatial_presets, without_limits
    from .urdf import load_urdf

    if arm_kind(spec, tip, base) == "planar":
        raise ValueError(f"--arm: {spec!r} is neither a spatial preset "
                         f"({', '.join(spatial_presets())}) nor a .urdf file")
    if not _is_urdf(spec):
        chain = spatial_presets()[spec]
    elif not tip:
        raise ValueError(f"--tip LINK is required with the URDF arm {spec}")
    else:
        try:
            chain = load_urdf(spec, tip=tip, base=base)
        except ValueError as exc:  # name the file in the errors about its contents too
            prefix = f"{Path(spec)}: "
            raise ValueError(str(exc) if str(exc).startswith(prefix) else prefix + str(exc)) \
                from None
    return without_limits(chain) if ignore_limits else chain


def spatial_table(table_path, chain, samples: int, seeds: int, degree: int = 10):
    """--table (checked against the chain of --arm when given), else train the chain."""
    from .spatial import load_spatial_table

    if table_path:
        return load_spatial_table(table_path, chain)
    print(f"no --table given: training {chain.name} ({samples} samples x {seeds} seeds on each "
          "ray; save a table with `coin-jax train` to skip this)", file=sys.stderr)
    return _train(chain, samples, seeds, degree)


def _train(chain, samples: int, seeds: int, degree: int):
    from .spatial import spatial_train
    return spatial_train(chain, n_samples=samples, n_seeds=seeds, degree=degree, progress=True)


# ------------------------------------------------------------------------------- train
def train_spatial(args) -> None:
    """`coin-jax train` for a spatial arm: a table saved with `save_spatial_table`."""
    import numpy as np

    from .spatial import save_spatial_table

    chain = resolve_chain(args.arm, args.tip, args.base, args.ignore_limits)
    check_output_file(args.out)
    table = _train(chain, args.samples, args.seeds, args.degree)
    save_spatial_table(table, args.out)
    residual = float(np.max(np.asarray(table.fits.residual)[..., :chain.n]))
    print(f"trained {chain.name} (spatial, {chain.n} joints): {len(table.radii)} samples x "
          f"{args.seeds} seeds on {len(table.directions)} rays from the COIN centre "
          f"{np.round(table.centre, 4).tolist()}, R = {table.radii[0]:.3f}..."
          f"{table.radii[-1]:.3f} m, {int(np.sum(table.jumps))} family jumps; max fit "
          f"residual q {residual:.2e} rad -> {args.out}")


# ------------------------------------------------------------------------------- track
def _points(args, centre, reach):
    from .io import read_tasks
    from .tracking import TRAJECTORIES

    name = "trefoil" if args.trajectory == "knot" else args.trajectory
    if name in TRAJECTORIES:
        distance = args.distance if args.distance is not None else 0.55 * reach
        size = args.size if args.size is not None else 0.05 * reach
        return TRAJECTORIES[name](args.points, centre, distance, size)
    if not Path(args.trajectory).is_file():
        raise ValueError(f"--trajectory: {args.trajectory!r} is neither knot, circle, line nor "
                         "an existing FILE.csv")
    return read_tasks(args.trajectory, "spatial")


def _output_dir(path: str) -> Path:
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out: {out} exists and is not a directory")
    check_output_file(out)  # its parent must exist
    return out


def _write_track_csv(path: Path, chain, points, solution) -> None:
    from .files import atomic_open
    from .io import output_header, write_rows

    with atomic_open(path, "w", newline="") as f:
        f.write(",".join(output_header(chain.n, "spatial", index=True)) + "\n")
        write_rows(f, points, solution, "spatial", first_index=0)


def cmd_track(args) -> None:
    import jax
    import numpy as np

    from .files import atomic_write
    from .multistart import reaches_reference
    from .plotting import animate_spatial_tracking, plot_spatial_tracking
    from .spatial import multistart_solve
    from .tracking import summary, track

    if not args.arm and not args.table:
        raise ValueError("--arm or --table is required")
    out = _output_dir(args.out)
    chain = resolve_chain(args.arm, args.tip, args.base) if args.arm else None
    table = spatial_table(args.table, chain, args.samples, args.seeds)
    chain = table.chain
    reach = float(table.radii[-1] / 0.95)
    points = _points(args, table.centre, reach)
    out.mkdir(exist_ok=True)
    t0 = time.perf_counter()
    result = jax.block_until_ready(track(table, points, args.mode))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    result = jax.block_until_ready(track(table, points, args.mode))
    run = time.perf_counter() - t0
    training = {"table": args.table} if args.table else {"samples": args.samples,
                                                         "seeds": args.seeds}
    report = {"arm": chain.name, "mode": args.mode, **summary(result),
              "compile_and_run_s": first, "run_s": run,
              "us_per_point": 1e6 * run / len(points),
              "training": {**training, "jumps": int(np.sum(table.jumps))}}
    if args.check:
        idx = np.linspace(0, len(points) - 1, args.check).round().astype(int)
        ref = multistart_solve(chain, points[idx], n_seeds=args.seeds)
        ours = type(result.solution)(*(x[idx] for x in result.solution))
        report["global_rate"] = float(np.mean(reaches_reference(ours, ref)))
        report["checked_points"] = int(len(idx))
    _write_track_csv(out / "track.csv", chain, points, result.solution)
    plot_spatial_tracking(chain, points, result, out / "spatial_track.png",
                          every=max(1, len(points) // 20))
    report["animation"] = animate_spatial_tracking(chain, points, result, out).name
    atomic_write(out / "summary.json", (json.dumps(report, indent=2) + "\n").encode())
    print(json.dumps(report, indent=2))


if __name__ == "__main__":  # `python -m coin_jax.spatial_cli track ...`, as `coin-jax track ...`
    from coin_jax.cli import main
    sys.exit(main())
