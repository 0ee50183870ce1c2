"""Task and result files of the CLI: TASKS.csv in, OUT.csv out (docs/file_formats.md);
planar targets are (px, py), spatial ones (px, py, pz).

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

from ..core.angles import wrap_angle
from ..core.interior import free_joints
from ..core.solution import STATUS_LABELS, Solution
from ..planar.arm import PlanarArm

TASK_COLUMNS = {"planar": ("px", "py"), "spatial": ("px", "py", "pz")}


def iter_tasks(path: str | Path, chunk: int = 65536,
               kind: str = "planar") -> Iterator[np.ndarray]:
    """Targets from a CSV with header `px,py` (planar) or `px,py,pz` (spatial), as arrays of
    at most `chunk` rows."""
    path = Path(path)
    columns = TASK_COLUMNS[kind]
    try:
        with open(path, encoding="utf-8-sig", newline="") as f:  # utf-8-sig: tolerate a BOM
            reader = csv.reader(f)
            header = next(reader, None)
            if header is None:
                raise ValueError(f"{path}: empty file (expected a header {','.join(columns)})")
            _check_header(path, [c.strip() for c in header], kind)
            block, count = [], 0
            for count, row in enumerate(reader, start=1):
                block.append(_parse_row(path, count, row, columns))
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


def _check_header(path: Path, header: list[str], kind: str) -> None:
    """The header must be the columns of `kind`; name the other kind when it is that one's."""
    columns = TASK_COLUMNS[kind]
    if tuple(header) == columns:
        return
    other = [k for k, c in TASK_COLUMNS.items() if c == tuple(header)]
    hint = f" (targets for a {other[0]} arm, but this is a {kind} one)" if other else ""
    raise ValueError(f"{path}: header must be exactly {','.join(columns)!r}, "
                     f"got {','.join(header)!r}{hint}")


def _parse_row(path: Path, i: int, row: list[str], columns: tuple) -> tuple:
    if len(row) != len(columns):
        what = "is empty" if not row or row == [""] else \
            f"has {len(row)} columns, expected {len(columns)}"
        raise ValueError(f"{path}: row {i} {what}")
    values = []
    for name, cell in zip(columns, row):
        try:
            value = float(cell)
        except ValueError:
            raise ValueError(f"{path}: row {i}, column {name}: not a number: {cell!r}") from None
        if not math.isfinite(value):
            raise ValueError(f"{path}: row {i}, column {name}: must be finite, "
                             f"got {cell.strip()!r}")
        values.append(value)
    return tuple(values)


def read_tasks(path: str | Path, kind: str = "planar") -> np.ndarray:
    """All targets of a TASKS.csv, shape (T, 2) planar or (T, 3) spatial."""
    return np.concatenate(list(iter_tasks(path, kind=kind)))


def output_header(n: int, kind: str = "planar", index: bool = False) -> list[str]:
    """OUT.csv columns: [index,] the target, status, iterations, residual, eta, q1..qn, and
    for a planar arm theta1..thetan (planar q are absolute angles, spatial q joint angles)."""
    return [*(["index"] if index else []), *TASK_COLUMNS[kind], "status", "iterations",
            "residual", "eta", *(f"q{i + 1}" for i in range(n)),
            *(f"theta{i + 1}" for i in range(n) if kind == "planar")]


def arm_kind(arm) -> str:
    """'planar' or 'spatial', the kind of the arm's task and result files."""
    return "planar" if isinstance(arm, PlanarArm) else "spatial"


def write_rows(f, targets: np.ndarray, solution: Solution, arm,
               first_index: int | None = None) -> None:
    """Append OUT.csv rows to an open text file, in radians, the angles as solved; a planar
    arm's unlimited theta are wrapped to [-pi, pi), its limited ones stay within their
    limits. With `first_index`, each row starts with its index (track.csv)."""
    q = np.asarray(solution.q)
    kind = arm_kind(arm)
    if kind == "planar":
        theta = np.concatenate([q[:, :1], np.diff(q, axis=1)], 1)
        free = np.asarray(free_joints(arm.joint_limits))
        angles = np.concatenate([q, np.where(free, np.asarray(wrap_angle(theta)), theta)], -1)
    else:
        angles = q
    status = np.asarray(solution.status)
    writer = csv.writer(f, lineterminator="\n")
    for k in range(len(targets)):
        writer.writerow([*([first_index + k] if first_index is not None else []),
                         *map(repr, np.asarray(targets[k], float).tolist()),
                         STATUS_LABELS[status[k]], int(solution.iterations[k]),
                         f"{float(solution.residual[k]):.3e}", repr(float(solution.eta[k])),
                         *map(repr, angles[k].tolist())])


def padded_batches(solve, batch: int):
    """`solve` (targets -> a pytree of per-target arrays, e.g. a Solution) run on every chunk
    padded to `batch` rows, so all chunks reuse one compilation; results are trimmed back.
    The padding rows are NaN targets: every solver marks them `nonfinite` at once, and the
    fallback never retries them."""
    import jax

    def run(targets):
        size = len(targets)
        padded = np.concatenate([targets, np.full((batch - size, targets.shape[1]), np.nan)])
        return jax.tree_util.tree_map(lambda a: np.asarray(a)[:size], solve(padded))
    return run


def write_solutions(path: str | Path, chunks, solve, arm) -> np.ndarray:
    """Solve the target chunks one by one (`solve`: targets -> Solution) and stream OUT.csv to
    `path`, which appears only once every row is written; returns the count of each status."""
    import sys

    from tqdm import tqdm

    from ..core.files import atomic_open

    counts = np.zeros(len(STATUS_LABELS), int)
    with atomic_open(path, "w", newline="") as f, \
            tqdm(desc="solve", unit=" targets", file=sys.stderr, leave=False) as bar:
        f.write(",".join(output_header(arm.n, arm_kind(arm))) + "\n")
        for targets in chunks:
            solution = solve(targets)
            write_rows(f, targets, solution, arm)
            counts += np.bincount(np.asarray(solution.status), minlength=len(STATUS_LABELS))
            bar.update(len(targets))
    return counts


def status_summary(counts) -> str:
    """'3 converged, 1 unreachable' from the counts of `write_solutions`."""
    return ", ".join(f"{c} {label}" for c, label in zip(counts, STATUS_LABELS) if c)
