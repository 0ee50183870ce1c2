"""The `coin-jax` command. Errors in user input print one line and exit with status 2."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .audit_cli import add_audit_parser


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def _table_for(arm, table_path, samples, seeds, degree):
    from .training import TrainingTable, train
    if table_path:
        return TrainingTable.load(table_path, arm)
    print(f"no --table given: training {arm.name} ({samples} samples x {seeds} seeds on each "
          "of 7 rays; save a table with `coin-jax train` to skip this)", file=sys.stderr)
    return train(arm, samples, seeds, degree, progress=True)


def cmd_presets(args) -> None:
    from .arm import preset, preset_description, preset_names
    for name in preset_names():
        print(f"{name} planar {preset(name).n} {preset_description(name)}")


def cmd_train(args) -> None:
    from .arm import resolve_arm
    from .training import train
    arm = resolve_arm(args.arm)
    _check_writable(args.out)
    table = train(arm, args.samples, args.seeds, args.degree, progress=True)
    table.save(args.out)
    report = table.fit_report()
    print(f"trained {arm.name}: {args.samples} samples, jumps at R = "
          f"{[round(r, 4) for r in report['jump_radii']]}; max fit residual q: piecewise "
          f"{report['piecewise']['max_residual_q_rad']:.2e} rad, paper "
          f"{report['paper']['max_residual_q_rad']:.2e} rad -> {args.out}")


def cmd_solve(args) -> None:
    import numpy as np

    from .arm import resolve_arm
    from .coin import Path as SolvePath
    from .coin import coin_solve, solve_with_fallback
    from .io import read_tasks, write_solutions
    from .multistart import multistart_solve
    from .newton import STATUS_LABELS
    arm = resolve_arm(args.arm)
    targets = read_tasks(args.tasks)
    _check_writable(args.out)
    if args.update_table and (args.method != "coin" or not args.table):
        raise ValueError("--update-table: needs --table and --method coin")
    note = ""
    if args.method == "multistart":
        solution = multistart_solve(arm, targets, n_seeds=args.seeds, progress=True)
    elif args.method == "paper":
        table = _table_for(arm, args.table, args.samples, args.seeds, args.degree)
        solution = coin_solve(table, targets, "paper")
    else:
        table = _table_for(arm, args.table, args.samples, args.seeds, args.degree)
        solution, path = solve_with_fallback(table, targets, progress=True)
        rescued = np.flatnonzero(path == SolvePath.FALLBACK)
        note = f"; {rescued.size} needed the multistart fallback"
        if args.update_table and rescued.size:
            table.with_extra_samples(targets[rescued], solution.q[rescued],
                                     solution.lam[rescued]).save(args.table)
            note += f", added to {args.table}"
    write_solutions(args.out, targets, solution)
    counts = np.bincount(np.asarray(solution.status), minlength=len(STATUS_LABELS))
    summary = ", ".join(f"{c} {label}" for c, label in zip(counts, STATUS_LABELS) if c)
    print(f"solved {len(targets)} targets with {args.method}: {summary}{note} -> {args.out}")


def cmd_demo(args) -> None:
    from .arm import resolve_arm
    from .demo import run_demo
    run_demo(resolve_arm(args.arm), args.out, quick=args.quick)


def _check_writable(path: str) -> None:
    parent = Path(path).resolve().parent
    if not parent.is_dir():
        raise ValueError(f"{path}: directory {parent} does not exist")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="coin-jax", description="Globally optimal, tip-over-aware "
                                "postures for redundant arms (the COIN algorithm) in JAX.")
    sub = p.add_subparsers(dest="command", required=True)

    sub.add_parser("presets", help="list the built-in arms").set_defaults(func=cmd_presets)

    def training_options(sp, seeds_help="multistart seeds per training sample"):
        sp.add_argument("--samples", type=_positive_int, default=200,
                        help="training samples along the x-axis (default 200)")
        sp.add_argument("--seeds", type=_positive_int, default=1024,
                        help=f"{seeds_help} (default 1024)")
        sp.add_argument("--degree", type=int, default=10, help="polynomial degree (default 10)")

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
