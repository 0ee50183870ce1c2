"""The `coin-jax` command: one module per subcommand, each with `add_parser(subparsers)` and
`run(args)`. Errors in user input (ValueError) print one line and exit with status 2;
anything else is an internal error and surfaces with its traceback (exit status 1).
Compiled programs are kept between runs (`compile_cache`), except by a command that sets
`compile_cache=False` (the benchmark, which times compiling)."""

from __future__ import annotations

import argparse
import sys

from . import adapt, audit, bench, demo, presets, solve, track, train
from .compile_cache import use_compile_cache

COMMANDS = (presets, train, solve, demo, audit, adapt, track, bench)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="coin-jax", description="Globally optimal, tip-over-aware "
                                "postures for redundant arms (the COIN algorithm) in JAX.")
    sub = p.add_subparsers(dest="command", required=True)
    for command in COMMANDS:
        command.add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    import jax
    jax.config.update("jax_enable_x64", True)  # the CLI works in float64 (docs/design.md)
    if getattr(args, "compile_cache", True):
        use_compile_cache()
    try:
        args.func(args)
    except ValueError as exc:
        print(f"coin-jax {args.command}: error: {exc}", file=sys.stderr)
        return 2
    return 0
