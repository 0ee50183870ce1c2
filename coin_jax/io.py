"""Task and result files of the CLI: TASKS.csv in, OUT.csv out (formats in the README).

Both stream: tasks are read in chunks and results appended chunk by chunk to a temporary
file that replaces OUT.csv only when every row is done, so memory stays bounded for millions
of targets and a failed run leaves no partial output. Every input error is a one-line
ValueError naming the file and the row (counted from 1 after the header).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Iterator

import numpy as np

from .kinematics import absolute_to_relative, wrap_angle
from .newton import STATUS_LABELS, Solution

TASK_COLUMNS = ("px", "py")


def iter_tasks(path: str | Path, chunk: int = 65536) -> Iterator[np.ndarray]:
    """Targets from a CSV with header `px,py`, as arrays of at most `chunk` rows."""
    path = Path(path)
    try:
        with open(path, encoding="utf-8-sig", newline="") as f:  # utf-8-sig: tolerate a BOM
            reader = csv.reader(f)
            header = next(reader, None)
            if header is None:
                raise ValueError(f"{path}: empty file (expected a header px,py)")
            header = [c.strip() for c in header]
            if tuple(header) != TASK_COLUMNS:
                raise ValueError(f"{path}: header must be exactly 'px,py', "
                                 f"got {','.join(header)!r}")
            block, count = [], 0
            for count, row in enumerate(reader, start=1):
                block.append(_parse_row(path, count, row))
                if len(block) == chunk:
                    yield np.asarray(block)
                    block = []
            if count == 0:
                raise ValueError(f"{path}: no task rows after the header")
            if block:
                yield np.asarray(block)
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a UTF-8 text file") from None
    except csv.Error as exc:
        raise ValueError(f"{path}: malformed CSV: {exc}") from None


def _parse_row(path: Path, i: int, row: list[str]) -> tuple[float, float]:
    if len(row) != 2:
        what = "is empty" if not row or row == [""] else f"has {len(row)} columns, expected 2"
        raise ValueError(f"{path}: row {i} {what}")
    values = []
    for name, cell in zip(TASK_COLUMNS, row):
        try:
            value = float(cell)
        except ValueError:
            raise ValueError(f"{path}: row {i}, column {name}: not a number: {cell!r}") from None
        if not math.isfinite(value):
            raise ValueError(f"{path}: row {i}, column {name}: must be finite, "
                             f"got {cell.strip()!r}")
        values.append(value)
    return values[0], values[1]


def read_tasks(path: str | Path) -> np.ndarray:
    """All targets of a TASKS.csv, shape (T, 2)."""
    return np.concatenate(list(iter_tasks(path)))


def output_header(n: int) -> list[str]:
    return ["px", "py", "status", "iterations", "residual", "eta",
            *(f"q{i + 1}" for i in range(n)), *(f"theta{i + 1}" for i in range(n))]


def write_rows(f, targets: np.ndarray, solution: Solution) -> None:
    """Append OUT.csv rows (radians, angles wrapped to [-pi, pi)) to an open text file."""
    q = np.asarray(solution.q)
    theta = np.asarray(wrap_angle(absolute_to_relative(q)))
    status = np.asarray(solution.status)
    writer = csv.writer(f, lineterminator="\n")
    for k in range(len(targets)):
        writer.writerow([repr(float(targets[k, 0])), repr(float(targets[k, 1])),
                         STATUS_LABELS[status[k]], int(solution.iterations[k]),
                         f"{float(solution.residual[k]):.3e}", repr(float(solution.eta[k])),
                         *map(repr, q[k].tolist()), *map(repr, theta[k].tolist())])
