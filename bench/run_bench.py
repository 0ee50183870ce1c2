"""The script behind `coin-jax bench`: python bench/run_bench.py [--quick] [--json OUT.json]."""

import argparse

import jax

from coin_jax.cli.bench import add_parser

if __name__ == "__main__":
    jax.config.update("jax_enable_x64", True)  # the bench runs in float64, as the CLI
    parser = argparse.ArgumentParser(description=__doc__)
    add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["bench", *__import__("sys").argv[1:]])
    args.func(args)
