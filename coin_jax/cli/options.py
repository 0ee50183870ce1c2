"""Argument types and output checks shared by the `coin-jax` commands."""

import argparse
import math
from pathlib import Path


def _int_at_least(text: str, lowest: int, what: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < lowest:
        raise argparse.ArgumentTypeError(f"expected a {what} integer, got {value}")
    return value


def positive_int(text: str) -> int:
    return _int_at_least(text, 1, "positive")


def non_negative_int(text: str) -> int:
    return _int_at_least(text, 0, "non-negative")


def finite_float(text: str) -> float:
    """A finite number: NaN and inf are refused here, not as non-finite targets later."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text}")
    return value


def positive_float(text: str) -> float:
    value = finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {value}")
    return value


def check_output_file(path: str | Path) -> None:
    """An output file's (or directory's) parent directory must exist (checked before any
    long computation)."""
    parent = Path(path).resolve().parent
    if not parent.is_dir():
        raise ValueError(f"{path}: directory {parent} does not exist")


def output_dir(path: str | Path) -> Path:
    """An output directory: it may exist (as a directory); its parent must (checked before
    any long computation). Created by the command when it writes."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out: {out} exists and is not a directory")
    check_output_file(out)
    return out
