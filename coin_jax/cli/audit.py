"""`coin-jax audit`: the eq 17-18 convexity and global-optimality audit over the workspace.

Writes DIR/report.json and
the heatmaps DIR/audit_conditions.png, DIR/audit_eigenvalues.png; prints a short summary.
Heavy imports (JAX, matplotlib) happen in the handler, so building the parser stays cheap.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from .arms import resolve_arm, table_for
from .options import output_dir, positive_int

DEFAULT_GRID = (24, 72)  # radii x betas: 5 deg cells; the planar4 audit runs in < 2 min
DEFAULT_SEEDS = 1024
TRAINING = dict(samples=200, degree=10)  # as `coin-jax train`'s defaults


def add_parser(subparsers) -> None:
    """Register `audit --arm ARM [--table TABLE.npz] [--grid NR NB] [--seeds N] --out DIR`."""
    a = subparsers.add_parser("audit", help="convexity (eq 17-18) and global-optimality audit")
    a.add_argument("--arm", required=True, help="preset name or ARM.json")
    a.add_argument("--table", help="TABLE.npz from `coin-jax train` (trains first if absent)")
    a.add_argument("--grid", nargs=2, type=positive_int, metavar=("NR", "NB"), default=DEFAULT_GRID,
                   help=f"radii x betas of the workspace grid (default {DEFAULT_GRID[0]} "
                        f"{DEFAULT_GRID[1]})")
    a.add_argument("--seeds", type=positive_int, default=DEFAULT_SEEDS,
                   help=f"multistart seeds per cell (reference) and per training sample "
                        f"(default {DEFAULT_SEEDS})")
    a.add_argument("--out", required=True, help="directory for report.json and the heatmaps")
    a.set_defaults(func=run)


def run(args) -> None:
    run_audit(args.arm, args.table, tuple(args.grid), args.out, args.seeds)


def run_audit(arm_spec: str, table_path: str | None, grid, out_dir: str | Path,
              seeds: int = DEFAULT_SEEDS, progress: bool = True) -> dict:
    """The handler: audit, write DIR/report.json and the heatmaps, print a summary."""
    import numpy as np

    from ..core.files import atomic_write
    from ..planar import PlanarArm
    from ..planar.audit import (FRONT_DOMAIN_DEG, audit_maps, audit_report, workspace_audit,
                                workspace_grid)

    arm = resolve_arm(arm_spec)
    if not isinstance(arm, PlanarArm):
        raise ValueError(f"--arm: the audit of eq 17-18 is planar; {arm_spec!r} is a spatial arm")
    out_dir = output_dir(out_dir)
    out_dir.mkdir(exist_ok=True)
    start = time.perf_counter()
    table = table_for(arm, table_path, TRAINING["samples"], seeds, TRAINING["degree"])
    radii, betas = workspace_grid(table, *grid)
    if progress:
        print(f"auditing {radii.size} x {betas.size} cells ({seeds} multistart seeds each)",
              file=sys.stderr)
    wa = workspace_audit(table, radii, betas, n_seeds=seeds, progress=progress)
    report = audit_report(wa)
    report["seconds"] = time.perf_counter() - start
    atomic_write(out_dir / "report.json", (json.dumps(report, indent=1) + "\n").encode())

    from .. import plotting  # figures only here: the audit itself never imports matplotlib
    maps = audit_maps(wa)
    title = f"{arm.name}: (R, beta) workspace audit; dashed: front domain"
    plotting.plot_workspace_maps(radii, betas, {
        "full Hessian PD at warm start (eq 17)": maps["full_hessian_pd_at_warm_start"],
        "full Hessian PD at optimum": maps["full_hessian_pd_at_optimum"],
        "reduced Hessian PD at optimum": maps["reduced_hessian_pd_at_optimum"],
        "paper mode reaches global optimum": maps["paper_mode_global"],
        "default (coin) mode reaches global optimum": maps["default_mode_global"],
        "default mode Newton iterations": wa.coin.iterations.astype(float)},
        out_dir / "audit_conditions.png", title, FRONT_DOMAIN_DEG)
    plotting.plot_workspace_maps(radii, betas, {
        "min eig, full Hessian at warm start": wa.audit.warm_start.hessian_eigs[..., 0],
        "min eig, full Hessian at optimum": wa.audit.optimum.hessian_eigs[..., 0],
        "min eig, reduced Hessian at optimum": wa.audit.optimum.reduced_eigs[..., 0]},
        out_dir / "audit_eigenvalues.png", title + " (kg m)", FRONT_DOMAIN_DEG)
    print(summary(report, out_dir))
    if not np.all(maps["valid"]):
        print(f"warning: no optimum found for {report['reference']['cells_without_optimum']} "
              "cells (excluded from the fractions); raise --seeds", file=sys.stderr)
    return report


def summary(report: dict, out_dir: Path) -> str:
    """A few lines: the fractions per region, iterations, eq 17 residual, the files."""
    regions = {"all": report, **report["regions"]}
    pct = lambda x: "n/a" if x is None else f"{x:.0%}"  # noqa: E731
    lines = [f"audit of {report['arm']['name']}: {len(report['grid']['radii'])} radii x "
             f"{len(report['grid']['betas_deg'])} betas in {report['seconds']:.0f} s",
             f"{'region':<8}{'full PD warm':>13}{'full PD opt':>12}{'reduced PD opt':>15}"
             f"{'paper global':>13}{'coin global':>12}"]
    for name, region in regions.items():
        f = region["fractions"]
        lines.append(f"{name:<8}" + "".join(
            f"{pct(f[k]):>{w}}" for k, w in (("full_hessian_pd_at_warm_start", 13),
                                             ("full_hessian_pd_at_optimum", 12),
                                             ("reduced_hessian_pd_at_optimum", 15),
                                             ("paper_mode_global", 13),
                                             ("default_mode_global", 12))))
    it = report["iterations"]
    lines.append(f"Newton iterations (globally solved cells) median/max: paper "
                 f"{it['paper_mode']['median']}/{it['paper_mode']['max']}, coin "
                 f"{it['default_mode']['median']}/{it['default_mode']['max']}; eq 17 residual "
                 f"{report['fractions']['eq17_max_residual']:.1e}")
    lines.append(f"-> {out_dir / 'report.json'}, {out_dir / 'audit_conditions.png'}, "
                 f"{out_dir / 'audit_eigenvalues.png'}")
    return "\n".join(lines)
