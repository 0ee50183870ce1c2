"""Argument types and checks shared by the `coin-jax` subcommands."""

import argparse
from pathlib import Path


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def check_output_file(path: str) -> None:
    """An output file's directory must exist (checked before any long computation)."""
    parent = Path(path).resolve().parent
    if not parent.is_dir():
        raise ValueError(f"{path}: directory {parent} does not exist")
