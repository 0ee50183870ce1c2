"""Figures (matplotlib, Agg). Never imported by the solver modules."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .kinematics import joint_positions  # noqa: E402
from .training import TrainingTable, evaluate_fit  # noqa: E402


def plot_training_history(table: TrainingTable, path: str | Path) -> None:
    """Fig 4: global joint angles and multipliers along the training axis, with both fits."""
    n = table.arm.n
    grid = np.linspace(table.radii[0], table.radii[-1], 600)
    fits = {mode: np.stack([np.asarray(evaluate_fit(table.fit(mode), r)) for r in grid])
            for mode in ("paper", "piecewise")}
    fig, (ax_q, ax_l) = plt.subplots(1, 2, figsize=(11, 4.2))
    samples = np.concatenate([table.q, table.lam], 1)
    for j in range(n + 2):
        ax = ax_q if j < n else ax_l
        label = f"q{j + 1}" if j < n else f"lambda{j - n + 1}"
        line, = ax.plot(table.radii, samples[:, j], ".", ms=3, label=f"{label} (multistart)")
        ax.plot(grid, fits["piecewise"][:, j], "-", color=line.get_color(), lw=1)
        ax.plot(grid, fits["paper"][:, j], ":", color=line.get_color(), lw=1)
    for ax in (ax_q, ax_l):
        for k in table.jumps:
            ax.axvline((table.radii[k - 1] + table.radii[k]) / 2, color="grey", lw=0.8, ls="--")
        ax.set_xlabel("R = x on the training axis [m]")
        ax.legend(fontsize=7, ncol=2)
        ax.grid(alpha=0.3)
    ax_q.set_ylabel("absolute link angle [rad]")
    ax_l.set_ylabel("Lagrange multiplier")
    fig.suptitle(f"{table.arm.name}: training history (dots), piecewise fit (solid), "
                 "paper degree-10 fit (dotted); dashed: family jumps", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_postures(arm, initial_q, warm_q, optimal_q, targets, path: str | Path) -> None:
    """Fig 5: the training posture on the axis, its rotation onto each target, the optimum."""
    fig, ax = plt.subplots(figsize=(6.5, 6))
    for q, style, label in ((initial_q[None], "b--", "training posture (beta = 0)"),
                            (warm_q, "k--", "rotated warm start"),
                            (optimal_q, "r-", "COIN optimum")):
        for k, qk in enumerate(np.atleast_2d(q)):
            pts = np.asarray(joint_positions(arm, qk))
            ax.plot(pts[:, 0], pts[:, 1], style, marker="o", ms=2.5, lw=1.2,
                    label=label if k == 0 else None, alpha=0.8)
    radius = np.linalg.norm(targets[0])
    t = np.linspace(0, 2 * np.pi, 400)
    ax.plot(radius * np.cos(t), radius * np.sin(t), color="tab:red", lw=0.5, alpha=0.5)
    ax.plot(targets[:, 0], targets[:, 1], "rx", ms=5, label="targets")
    ax.axhline(0, color="grey", lw=0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m] (up)")
    ax.set_title(f"{arm.name}: initial, rotated and optimal postures, R = {radius:.2f} m",
                 fontsize=9)
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
