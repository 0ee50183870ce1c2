"""The `coin-jax` command. Errors in user input print one line and exit with status 2."""

from __future__ import annotations

import argparse
import sys

from .adaptive_cli import add_adaptive_parser
from .audit_cli import add_audit_parser
from .bench import add_bench_parser
from .cli_types import check_output_file, positive_int
from .spatial_cli import add_spatial_parser


def _table_for(arm, table_path, samples, seeds, degree, devices=None, limited=False):
    from .training import TrainingTable
    if table_path:
        return TrainingTable.load(table_path, arm)
    print(f"no --table given: training {arm.name} ({samples} samples x {seeds} seeds on each "
          "of 7 rays; save a table with `coin-jax train` to skip this)", file=sys.stderr)
    return _train(arm, samples, seeds, degree, devices, limited)


def _train(arm, samples, seeds, degree, devices, limited=False):
    import functools

    from .training import train
    if limited:
        if devices is not None:
            raise ValueError("--devices: not supported for arms with joint_limits yet")
        from .limits import train_limited
        return train_limited(arm, samples, seeds, degree, progress=True)
    if devices is None:
        return train(arm, samples, seeds, degree, progress=True)
    from .sharding import multistart_solve_sharded
    return train(arm, samples, seeds, degree, progress=True,
                 global_search=functools.partial(multistart_solve_sharded, devices=devices))


def _limited(arm, args) -> bool:
    """Arms with joint_limits go through coin_jax.limits unless --ignore-limits."""
    return arm.has_limits and not args.ignore_limits


def _devices(spec):
    """--devices: None keeps the single-device path; otherwise a list of JAX devices."""
    if spec is None:
        return None
    from .sharding import resolve_devices
    return resolve_devices(spec)


def cmd_presets(args) -> None:
    from .arm import preset, preset_description, preset_names
    from .spatial import spatial_preset_descriptions, spatial_presets
    for name in preset_names():
        print(f"{name} planar {preset(name).n} {preset_description(name)}")
    chains = spatial_presets()
    for name, text in spatial_preset_descriptions().items():
        print(f"{name} spatial {chains[name].n} {text}")


def cmd_train(args) -> None:
    from .arm import resolve_arm
    arm = resolve_arm(args.arm)
    check_output_file(args.out)
    table = _train(arm, args.samples, args.seeds, args.degree, _devices(args.devices),
                   _limited(arm, args))
    table.save(args.out)
    report = table.fit_report()
    print(f"trained {arm.name}: {args.samples} samples, jumps at R = "
          f"{[round(r, 4) for r in report['jump_radii']]}; max fit residual q: piecewise "
          f"{report['piecewise']['max_residual_q_rad']:.2e} rad, paper "
          f"{report['paper']['max_residual_q_rad']:.2e} rad -> {args.out}")


def cmd_solve(args) -> None:
    import functools
    import itertools

    import numpy as np
    from tqdm import tqdm

    from .arm import resolve_arm
    from .coin import SolvePath
    from .coin import as_numpy, coin_solve, solve_with_fallback
    from .files import atomic_open
    from .io import iter_tasks, output_header, write_rows
    from .multistart import multistart_solve
    from .newton import STATUS_LABELS
    arm = resolve_arm(args.arm)
    check_output_file(args.out)
    if args.update_table and (args.method != "coin" or not args.table):
        raise ValueError("--update-table: needs --table and --method coin")
    devices = _devices(args.devices)
    limited = _limited(arm, args)
    if limited and args.method == "paper":
        raise ValueError("--method paper: the paper's method has no joint limits; "
                         "use --ignore-limits or another method")
    if limited and args.update_table:
        raise ValueError("--update-table: not supported for arms with joint_limits yet")
    chunks = iter_tasks(args.tasks, args.chunk)
    first = next(chunks)  # the header and first rows are checked before any training
    table = None if args.method == "multistart" else \
        _table_for(arm, args.table, args.samples, args.seeds, args.degree, devices, limited)
    if devices is None:
        batch_solve, global_search = coin_solve, multistart_solve
    else:
        from .sharding import coin_solve_sharded, multistart_solve_sharded
        batch_solve = functools.partial(coin_solve_sharded, devices=devices)
        global_search = functools.partial(multistart_solve_sharded, devices=devices)

    batch = len(first)  # a short file is one batch; otherwise every chunk is padded to it

    def solve(targets):
        """One chunk, padded to the batch size so every chunk reuses one compilation."""
        size = len(targets)
        padded = np.concatenate([targets, np.repeat(targets[:1], batch - size, 0)])
        path = np.zeros(batch, np.int8)
        if limited:
            from .limits import coin_solve_limited, multistart_solve_limited
            sol, _ = multistart_solve_limited(arm, padded, n_seeds=args.seeds) \
                if args.method == "multistart" else coin_solve_limited(table, padded)
        elif args.method == "multistart":
            sol = global_search(arm, padded, n_seeds=args.seeds)
        elif args.method == "paper":
            sol = as_numpy(batch_solve(table, padded, "paper"))
        else:
            sol, path = solve_with_fallback(table, padded, solver=batch_solve)
        return type(sol)(*(a[:size] for a in sol)), path[:size]

    counts = np.zeros(len(STATUS_LABELS), int)
    rescued = []
    with atomic_open(args.out, "w", newline="") as f, \
            tqdm(desc="solve", unit=" targets", file=sys.stderr, leave=False) as bar:
        f.write(",".join(output_header(arm.n)) + "\n")
        for targets in itertools.chain([first], chunks):
            sol, path = solve(targets)
            write_rows(f, targets, sol)
            counts += np.bincount(sol.status, minlength=len(STATUS_LABELS))
            hit = path == SolvePath.FALLBACK
            rescued.append((targets[hit], sol.q[hit], sol.lam[hit]))
            bar.update(len(targets))
    extra = [np.concatenate(parts) for parts in zip(*rescued)]
    note = f"; {len(extra[0])} needed the multistart fallback" \
        if args.method == "coin" and not limited else ""
    if args.update_table and len(extra[0]):
        table.with_extra_samples(*extra).save(args.table)
        note += f", added to {args.table}"
    summary = ", ".join(f"{c} {label}" for c, label in zip(counts, STATUS_LABELS) if c)
    print(f"solved {counts.sum()} targets with {args.method}: {summary}{note} -> {args.out}")


def cmd_demo(args) -> None:
    from .arm import resolve_arm
    from .demo import run_demo
    run_demo(resolve_arm(args.arm), args.out, quick=args.quick)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="coin-jax", description="Globally optimal, tip-over-aware "
                                "postures for redundant arms (the COIN algorithm) in JAX.")
    sub = p.add_subparsers(dest="command", required=True)

    sub.add_parser("presets", help="list the built-in arms").set_defaults(func=cmd_presets)

    def training_options(sp, seeds_help="multistart seeds per training sample"):
        sp.add_argument("--samples", type=positive_int, default=200,
                        help="training samples along the x-axis (default 200)")
        sp.add_argument("--seeds", type=positive_int, default=1024,
                        help=f"{seeds_help} (default 1024)")
        sp.add_argument("--degree", type=int, default=10, help="polynomial degree (default 10)")
        sp.add_argument("--devices", help="shard over JAX devices: all, local, a count, or "
                                          "ids like 0,2, (default: one device)")
        sp.add_argument("--ignore-limits", action="store_true",
                        help="solve without the arm's joint_limits (default: respect them)")

    t = sub.add_parser("train", help="train along the x-axis and save a table")
    t.add_argument("--arm", required=True, help="preset name or ARM.json")
    t.add_argument("--out", required=True, help="TABLE.npz to write")
    training_options(t)
    t.set_defaults(func=cmd_train)

    s = sub.add_parser("solve", help="solve the targets of a CSV")
    s.add_argument("--arm", required=True, help="preset name or ARM.json")
    s.add_argument("--tasks", required=True, help="TASKS.csv with header px,py")
    s.add_argument("--out", required=True, help="OUT.csv to write")
    s.add_argument("--table", help="TABLE.npz from `coin-jax train` (trains first if absent)")
    s.add_argument("--method", choices=("coin", "paper", "multistart"), default="coin",
                   help="coin (default): rays + multistart fallback; paper: the paper's "
                        "single-axis COIN; multistart: the global reference")
    s.add_argument("--chunk", type=positive_int, default=65536,
                   help="targets solved per batch; bounds memory (default 65536)")
    s.add_argument("--update-table", action="store_true",
                   help="add the targets the fallback solved to --table (atomic save)")
    training_options(s, "multistart seeds (training, or --method multistart)")
    s.set_defaults(func=cmd_solve)

    d = sub.add_parser("demo", help="the paper's 4-link case study with figures")
    d.add_argument("--arm", default="planar4", help="preset name or ARM.json (default planar4)")
    d.add_argument("--out", default="coin_demo", help="directory for the figures")
    d.add_argument("--quick", action="store_true", help="smaller training and sweep (~30 s)")
    d.set_defaults(func=cmd_demo)

    add_audit_parser(sub)
    add_adaptive_parser(sub)
    add_bench_parser(sub)
    add_spatial_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    import jax
    jax.config.update("jax_enable_x64", True)  # the CLI works in float64 (DESIGN.md)
    try:
        args.func(args)
    except (ValueError, RuntimeError) as exc:
        print(f"coin-jax {args.command}: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
