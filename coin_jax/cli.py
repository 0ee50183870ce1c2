"""The `coin-jax` command. Errors in user input print one line and exit with status 2."""

from __future__ import annotations

import argparse
import sys

from .adaptive_cli import add_adaptive_parser
from .audit_cli import add_audit_parser
from .bench import add_bench_parser
from .cli_types import check_output_file, positive_int
from .spatial_cli import (SPATIAL_TRAINING, add_arm_options, add_spatial_parser, arm_kind,
                          resolve_chain, spatial_table, train_spatial)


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


TRAINING_DEFAULTS = {"planar": {"samples": 200, "seeds": 1024}, "spatial": SPATIAL_TRAINING}


def _for_kind(args, kind: str) -> str:
    """Fill --samples / --seeds left unset with the defaults of the arm's kind, and reject
    the options that kind does not have."""
    if kind == "spatial" and args.devices is not None:
        raise ValueError("--devices: not supported for spatial arms yet")
    for key, value in TRAINING_DEFAULTS[kind].items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    return kind


def cmd_train(args) -> None:
    from .arm import resolve_arm
    if _for_kind(args, arm_kind(args.arm, args.tip, args.base)) == "spatial":
        return train_spatial(args)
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


def _solve_kind(args) -> str:
    """'planar' or 'spatial': the kind of --table's file, which --arm must share, else
    --arm's."""
    from .spatial.table_file import table_kind
    arm = args.arm and arm_kind(args.arm, args.tip, args.base)
    if not args.table:
        if not arm:
            raise ValueError("--arm or --table is required")
        return arm
    kind = table_kind(args.table)
    if arm and arm != kind:
        raise ValueError(f"{args.table}: a {kind} table, but --arm {args.arm!r} is a {arm} arm")
    if not arm and kind == "planar":
        raise ValueError(f"--arm: required with the planar table {args.table}")
    return kind


def cmd_solve(args) -> None:
    """TASKS.csv -> OUT.csv for a planar or spatial arm; see `_solve_planar`, `_solve_spatial`."""
    if args.update_table and (args.method != "coin" or not args.table):
        raise ValueError("--update-table: needs --table and --method coin")
    if _for_kind(args, _solve_kind(args)) == "spatial":
        _solve_spatial(args)
    else:
        _solve_planar(args)


def _solve_planar(args) -> None:
    import functools

    import numpy as np

    from .arm import resolve_arm
    from .coin import as_numpy, coin_solve, solve_with_fallback
    from .io import iter_tasks
    from .multistart import multistart_solve
    from .training import TrainingTable
    arm = resolve_arm(args.arm)
    check_output_file(args.out)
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

    def solve_batch(targets):
        path = np.zeros(len(targets), np.int8)
        if limited:
            from .limits import coin_solve_limited, multistart_solve_limited
            sol, _ = multistart_solve_limited(arm, targets, n_seeds=args.seeds) \
                if args.method == "multistart" else coin_solve_limited(table, targets)
        elif args.method == "multistart":
            sol = global_search(arm, targets, n_seeds=args.seeds)
        elif args.method == "paper":
            sol = as_numpy(batch_solve(table, targets, "paper"))
        else:
            sol, path = solve_with_fallback(table, targets, solver=batch_solve)
        return sol, path

    _stream_solutions(args, "planar", arm.n, first, chunks, solve_batch, table,
                      TrainingTable.save, fallback=args.method == "coin" and not limited)


def _solve_spatial(args) -> None:
    import numpy as np

    from .coin import as_numpy
    from .io import iter_tasks
    from .spatial import (multistart_solve, save_spatial_table, spatial_coin_solve,
                          spatial_solve_with_fallback)
    if args.ignore_limits and not args.arm:
        raise ValueError("--ignore-limits: needs --arm (a --table is used as it was trained)")
    chain = resolve_chain(args.arm, args.tip, args.base, args.ignore_limits) \
        if args.arm else None
    check_output_file(args.out)
    chunks = iter_tasks(args.tasks, args.chunk, "spatial")
    first = next(chunks)  # the header and first rows are checked before any training
    table = None if args.method == "multistart" and chain is not None else \
        spatial_table(args.table, chain, args.samples, args.seeds, args.degree)
    chain = chain or table.chain

    def solve_batch(targets):
        path = np.zeros(len(targets), np.int8)
        if args.method == "multistart":
            sol = multistart_solve(chain, targets, n_seeds=args.seeds)
        elif args.method == "paper":
            sol = as_numpy(spatial_coin_solve(table, targets, method="paper"))
        else:
            sol, path = spatial_solve_with_fallback(table, targets)
        return sol, path

    _stream_solutions(args, "spatial", chain.n, first, chunks, solve_batch, table,
                      save_spatial_table, fallback=args.method == "coin")


def _stream_solutions(args, kind, n, first, chunks, solve_batch, table, save_table,
                      fallback: bool) -> None:
    """Solve every chunk (`solve_batch`: padded targets -> Solution and `coin.SolvePath` per
    target) into OUT.csv; with --update-table, add the targets the fallback solved to the
    table (`save_table(table, path)`, atomic); print the summary line."""
    import itertools

    import numpy as np

    from .coin import SolvePath
    from .io import padded_batches, status_summary, write_solutions
    # the multistarts chunk internally; COIN chunks reuse one compilation (a short file is one
    # batch)
    solve_padded = solve_batch if args.method == "multistart" else \
        padded_batches(solve_batch, len(first))
    rescued = []

    def solve(targets):
        sol, path = solve_padded(targets)
        hit = path == SolvePath.FALLBACK
        rescued.append((targets[hit], sol.q[hit], sol.lam[hit]))
        return sol

    counts = write_solutions(args.out, itertools.chain([first], chunks), solve, n, kind)
    extra = [np.concatenate(parts) for parts in zip(*rescued)]
    note = f"; {len(extra[0])} needed the multistart fallback" if fallback else ""
    if args.update_table and len(extra[0]):
        save_table(table.with_extra_samples(*extra), args.table)
        note += f", added to {args.table}"
    print(f"solved {counts.sum()} targets with {args.method}: {status_summary(counts)}{note} "
          f"-> {args.out}")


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
        sp.add_argument("--samples", type=positive_int,
                        help="training samples along each training ray (default 200 planar, "
                             f"{SPATIAL_TRAINING['samples']} spatial)")
        sp.add_argument("--seeds", type=positive_int,
                        help=f"{seeds_help} (default 1024 planar, "
                             f"{SPATIAL_TRAINING['seeds']} spatial)")
        sp.add_argument("--degree", type=int, default=10, help="polynomial degree (default 10)")
        sp.add_argument("--devices", help="shard over JAX devices: all, local, a count, or "
                                          "ids like 0,2, (default: one device)")
        sp.add_argument("--ignore-limits", action="store_true",
                        help="solve without the arm's joint limits (default: respect them)")

    arms = "preset name, ARM.json or ROBOT.urdf (with --tip)"
    t = sub.add_parser("train", help="train along rays (planar or spatial) and save a table")
    add_arm_options(t, arms, required=True)
    t.add_argument("--out", required=True, help="TABLE.npz to write")
    training_options(t)
    t.set_defaults(func=cmd_train)

    s = sub.add_parser("solve", help="solve the targets of a CSV")
    add_arm_options(s, f"{arms}; optional with a spatial --table, checked against it")
    s.add_argument("--tasks", required=True,
                   help="TASKS.csv with header px,py (planar) or px,py,pz (spatial)")
    s.add_argument("--out", required=True, help="OUT.csv to write")
    s.add_argument("--table", help="TABLE.npz from `coin-jax train`, planar or spatial (trains "
                                   "first if absent)")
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
