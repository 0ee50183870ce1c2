"""Task and result files of the CLI: TASKS.csv in, OUT.csv out (formats in the README).

Every error is a one-line ValueError naming the file and the row; outputs are written to a
temporary file and renamed, so a failed run leaves no partial output.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from .kinematics import absolute_to_relative, wrap_angle
from .newton import STATUS_LABELS, Solution
from .files import atomic_write

TASK_COLUMNS = ("px", "py")


def read_tasks(path: str | Path) -> np.ndarray:
    """Targets (T, 2) from a CSV with header `px,py`; rows are counted from 1 after it."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")  # tolerates a byte-order mark
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a UTF-8 text file") from None
    rows = list(csv.reader(io.StringIO(text, newline="")))
    if not rows:
        raise ValueError(f"{path}: empty file (expected a header px,py)")
    header = [c.strip() for c in rows[0]]
    if tuple(header) != TASK_COLUMNS:
        raise ValueError(f"{path}: header must be exactly 'px,py', got {','.join(header)!r}")
    body = rows[1:]
    if not body:
        raise ValueError(f"{path}: no task rows after the header")
    targets = np.empty((len(body), 2))
    for i, row in enumerate(body, start=1):
        if len(row) != 2:
            what = "is empty" if not row or row == [""] else f"has {len(row)} columns, expected 2"
            raise ValueError(f"{path}: row {i} {what}")
        for j, cell in enumerate(row):
            try:
                value = float(cell)
            except ValueError:
                raise ValueError(f"{path}: row {i}, column {TASK_COLUMNS[j]}: "
                                 f"not a number: {cell!r}") from None
            if not math.isfinite(value):
                raise ValueError(f"{path}: row {i}, column {TASK_COLUMNS[j]}: "
                                 f"must be finite, got {cell.strip()!r}")
            targets[i - 1, j] = value
    return targets


def write_solutions(path: str | Path, targets: np.ndarray, solution: Solution) -> None:
    """OUT.csv: px,py,status,iterations,residual,eta,q1..qn,theta1..thetan (radians)."""
    q = np.asarray(solution.q)
    n = q.shape[1]
    theta = np.asarray(wrap_angle(absolute_to_relative(q)))
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["px", "py", "status", "iterations", "residual", "eta",
                     *(f"q{i + 1}" for i in range(n)), *(f"theta{i + 1}" for i in range(n))])
    status = np.asarray(solution.status)
    for k in range(len(targets)):
        writer.writerow([repr(float(targets[k, 0])), repr(float(targets[k, 1])),
                         STATUS_LABELS[status[k]], int(solution.iterations[k]),
                         f"{float(solution.residual[k]):.3e}", repr(float(solution.eta[k])),
                         *(repr(float(v)) for v in q[k]), *(repr(float(v)) for v in theta[k])])
    atomic_write(path, out.getvalue().encode())
