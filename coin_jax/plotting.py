"""Figures (matplotlib, Agg). Never imported by the solver modules."""

from __future__ import annotations

from pathlib import Path

import jax
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .core.fits import evaluate_fit  # noqa: E402
from .planar.kinematics import joint_positions  # noqa: E402
from .planar.training import TrainingTable  # noqa: E402


def plot_training_history(table: TrainingTable, path: str | Path) -> None:
    """Fig 4: global joint angles and multipliers along the x-axis ray, with both fits."""
    n = table.arm.n
    grid = np.linspace(table.radii[0], table.radii[-1], 600)
    x_axis = {mode: table.axis_fit(mode) for mode in ("paper", "piecewise")}
    fits = {mode: np.asarray(jax.vmap(evaluate_fit, (None, 0))(fit, grid))
            for mode, fit in x_axis.items()}
    fig, (ax_q, ax_l) = plt.subplots(1, 2, figsize=(11, 4.2))
    samples = np.concatenate([table.q[0], table.lam[0]], 1)
    for j in range(n + 2):
        ax = ax_q if j < n else ax_l
        label = f"q{j + 1}" if j < n else f"lambda{j - n + 1}"
        line, = ax.plot(table.radii, samples[:, j], ".", ms=3, label=f"{label} (multistart)")
        ax.plot(grid, fits["piecewise"][:, j], "-", color=line.get_color(), lw=1)
        ax.plot(grid, fits["paper"][:, j], ":", color=line.get_color(), lw=1)
    for ax in (ax_q, ax_l):
        for radius in table.jump_radii(0):
            ax.axvline(radius, color="grey", lw=0.8, ls="--")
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


def plot_workspace_maps(radii, betas_deg, maps: dict, path: str | Path, title: str,
                        front_deg=None, ncols: int = 3) -> None:
    """Polar heatmaps over the (R, beta) grid of the audit, one panel per (NR, NB) map.

    Boolean maps are drawn in two colours (green = holds); maps of both signs on a diverging
    scale centred on 0; other maps on viridis. `front_deg` = (lo, hi) outlines that wedge.
    """
    radii, betas = np.asarray(radii, float), np.deg2rad(np.asarray(betas_deg, float))
    r_edges = _cell_edges(radii)
    b_edges = _cell_edges(betas)
    rows = -(-len(maps) // ncols)
    fig, axes = plt.subplots(rows, ncols, figsize=(3.4 * ncols, 3.3 * rows),
                             subplot_kw={"projection": "polar"}, squeeze=False)
    for ax, (name, values) in zip(axes.flat, maps.items()):
        values = np.asarray(values)
        if values.dtype == bool:
            share = values.mean()
            mesh = ax.pcolormesh(b_edges, r_edges, values.astype(float), cmap="RdYlGn",
                                 vmin=0, vmax=1, shading="flat")
            name = f"{name}\n{share:.0%} of cells hold"
        elif values.min() < 0 < values.max():
            mesh = ax.pcolormesh(b_edges, r_edges, values, cmap="RdBu", shading="flat",
                                 norm=matplotlib.colors.TwoSlopeNorm(0.0))
            fig.colorbar(mesh, ax=ax, shrink=0.7, pad=0.1)
        else:
            mesh = ax.pcolormesh(b_edges, r_edges, values, cmap="viridis", shading="flat")
            fig.colorbar(mesh, ax=ax, shrink=0.7, pad=0.1)
        if front_deg is not None:
            for b in np.deg2rad(front_deg):
                ax.plot([b, b], [0, r_edges[-1]], "k--", lw=1)
        ax.set_title(name, fontsize=8)
        ax.set_yticks(np.round(np.linspace(0, r_edges[-1], 4)[1:], 2))
        ax.tick_params(labelsize=6)
    for ax in axes.flat[len(maps):]:
        ax.set_visible(False)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _cell_edges(centres):
    """Edges of cells around sorted, evenly or unevenly spaced centres."""
    if len(centres) == 1:
        return np.array([centres[0] - 0.5, centres[0] + 0.5])
    mids = (centres[1:] + centres[:-1]) / 2
    return np.concatenate([[2 * centres[0] - mids[0]], mids, [2 * centres[-1] - mids[-1]]])


# ----------------------------------------------------------------------------- Section III
def _draw_robot(ax, arm, q, base_x, base_com, pivot, color):
    """Base (a box from the rear wheel to the front contact, mirrored about its COM) and arm,
    in world coordinates: the arm frame moved forward by the base's travel."""
    px, py = float(pivot[0]) + base_x, float(pivot[1])
    rear = 2 * (float(base_com[0]) + base_x) - px
    top = 2 * float(base_com[1]) - py
    ax.fill([rear, px, px, rear], [py + 0.05, py + 0.05, top, top], color=color, alpha=0.15)
    for wheel in (rear, px):
        ax.add_patch(plt.Circle((wheel, py + 0.05), 0.05, color=color, alpha=0.6))
    joints = np.asarray(joint_positions(arm, q)) + np.array([base_x, 0.0])
    ax.plot(joints[:, 0], joints[:, 1], "-o", color=color, ms=3, lw=2)


def plot_adaptive_snapshots(arm, base_com, pivot, target, traj, path: str | Path,
                            n_snapshots: int = 6) -> None:
    """Fig 9: arm and base at evenly spaced samples while the load ramps up."""
    time, base_x, q = (np.asarray(a) for a in (traj.time, traj.base_x, traj.q))
    picks = np.linspace(0, len(time) - 1, n_snapshots).astype(int)
    colors = plt.cm.viridis(np.linspace(0, 0.9, n_snapshots))
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    ground = float(pivot[1])
    ax.axhline(ground, color="k", lw=1)
    for k, color in zip(picks, colors):
        _draw_robot(ax, arm, q[k], float(base_x[k]), base_com, pivot, color)
        ax.plot([], [], color=color, label=f"t = {time[k]:.1f} s, load {float(traj.load[k]):.0f} kg,"
                f" x_b = {base_x[k]:.2f} m")
    ax.plot(*np.asarray(target), "s", color="tab:red", ms=9, label="object (fixed)")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (world, start of the arm frame)")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_title("adaptive manipulation: base travel and COIN postures", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _load_margin_base(time, load, margin, margin_baseline, delta_eta, ylabel, base_lines,
                      path) -> None:
    """Three stacked axes: the tip load; the margin with and without adaptation against
    delta_eta and 0; the base's lines [(values, label, line width)]."""
    t = np.asarray(time)
    fig, axes = plt.subplots(3, 1, figsize=(7, 6.4), sharex=True)
    axes[0].plot(t, np.asarray(load), color="k")
    axes[0].set_ylabel("tip load [kg]")
    axes[1].plot(t, np.asarray(margin), label="adaptive")
    axes[1].plot(t, np.asarray(margin_baseline), label="no adaptation")
    axes[1].axhline(delta_eta, color="grey", ls="--", lw=0.8, label="delta_eta")
    axes[1].axhline(0.0, color="tab:red", lw=0.8, label="tip-over")
    axes[1].set_ylabel(ylabel)
    for values, label, width in base_lines:
        axes[2].plot(t, np.asarray(values), lw=width, label=label)
    axes[2].set_xlabel("t [s]")
    for ax in axes[1:]:
        ax.legend(fontsize=7)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_adaptive_timeseries(adapted, baseline, delta_eta: float, path: str | Path) -> None:
    """Tip load, eq 20 margin with and without adaptation, base position and acceleration."""
    _load_margin_base(adapted.time, adapted.load, adapted.margin, baseline.margin, delta_eta,
                      "margin [kg m]", [(adapted.base_x, "base position [m]", 1.5),
                                        (adapted.base_accel, "base acceleration [m/s^2]", 0.8)],
                      path)


def plot_adaptive_sweep(loads, base_masses, travel, tipped, tipped_baseline,
                        path: str | Path) -> None:
    """What-if grid load x base mass: base travel (colour), tip-over with (x) and without
    (dot) adaptation. travel, tipped, tipped_baseline: (len(loads), len(base_masses))."""
    loads, masses = np.asarray(loads), np.asarray(base_masses)
    fig, ax = plt.subplots(figsize=(6, 4.2))
    mesh = ax.pcolormesh(_cell_edges(masses), _cell_edges(loads), np.asarray(travel),
                         cmap="viridis", shading="flat")
    fig.colorbar(mesh, ax=ax, label="base travel [m]")
    mm, ll = np.meshgrid(masses, loads)
    base_tips = np.asarray(tipped_baseline, bool)
    ax.plot(mm[base_tips], ll[base_tips], ".", color="w", ms=4, label="tips without adaptation")
    tips = np.asarray(tipped, bool)
    ax.plot(mm[tips], ll[tips], "x", color="tab:red", ms=6, label="tips with adaptation")
    ax.set_xlabel("base mass M0 [kg]")
    ax.set_ylabel("tip load [kg]")
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _top(xz):
    """Floor points (..., 2) in the robot frame (x, z) -> the top view's (x, left = -z)."""
    xz = np.asarray(xz)
    return xz[..., 0], -xz[..., 1]


def plot_support_top_view(polygon, target, adapted, baseline, path: str | Path,
                          title: str = "") -> None:
    """Top view in the robot frame (x forward, left up): the support polygon, the robot's
    centre of mass (load excluded) and zero-moment point tracks and the object's track,
    without and with adaptation (mobile.Trajectory); a cross where the robot tips."""
    vertices = np.asarray(polygon.vertices)
    ring = np.vstack([vertices, vertices[:1]])
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.6), sharex=True, sharey=True)
    for ax, run, label in ((axes[0], baseline, "without adaptation"),
                           (axes[1], adapted, "with adaptation")):
        ax.fill(*_top(ring), color="tab:green", alpha=0.12)
        ax.plot(*_top(ring), color="tab:green", lw=1.2, label="support polygon")
        ax.plot(*_top(np.asarray(run.com)[:, [0, 2]]), color="tab:blue", lw=3, alpha=0.6,
                label="centre of mass")
        ax.plot(*_top(run.zmp), color="tab:orange", lw=1.0, label="zero-moment point")
        obj = np.asarray(target)[[0, 2]] - np.asarray(run.base)
        ax.plot(*_top(obj), color="k", lw=1.0, ls=":", label="object")
        ax.plot(*_top(obj[:1]), "ko", ms=4)
        tipped = np.min(np.asarray(run.margins), -1) < 0
        if np.any(tipped):
            k = int(np.argmax(tipped))
            ax.plot(*_top(np.asarray(run.zmp)[k]), "x", color="tab:red", ms=9, mew=2,
                    label=f"tips, t = {float(run.time[k]):.2f} s")
        ax.set_title(label)
        ax.set_xlabel("x forward [m] (robot frame)")
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    axes[0].set_ylabel("left [m] (= -z)")
    if title:
        fig.suptitle(f"{title}: top view")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_mobile_timeseries(adapted, baseline, delta_eta: float, path: str | Path) -> None:
    """Tip load, smallest margin over the edges with and without adaptation, base travel and
    acceleration (mobile.Trajectory)."""
    norm = lambda v: np.linalg.norm(np.asarray(v), axis=-1)  # noqa: E731
    _load_margin_base(adapted.time, adapted.load, np.min(np.asarray(adapted.margins), -1),
                      np.min(np.asarray(baseline.margins), -1), delta_eta,
                      "smallest margin [kg m]",
                      [(norm(adapted.base), "base travel [m]", 1.5),
                       (norm(adapted.base_accel), "|base acceleration| [m/s^2]", 0.8)], path)


def plot_edge_margins(margins: dict, path: str | Path, title: str = "") -> None:
    """Every edge's stability margin (kg m) for several postures: {label: (K,)}, grouped
    bars per edge, the smallest margin of each posture as a dashed line."""
    labels = list(margins)
    k = len(next(iter(margins.values())))
    width = 0.8 / len(labels)
    fig, ax = plt.subplots(figsize=(8, 4))
    for i, label in enumerate(labels):
        m = np.asarray(margins[label])
        bars = ax.bar(np.arange(k) + (i - (len(labels) - 1) / 2) * width, m, width,
                      label=f"{label} (smallest {np.min(m):.2f})")
        ax.axhline(np.min(m), color=bars.patches[0].get_facecolor(), ls="--", lw=0.8)
    ax.set_xticks(np.arange(k), [f"edge {e}" for e in range(k)])
    ax.set_ylabel("stability margin [kg m]")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_spatial_tracking(chain, points, track, path: str | Path, every: int = 25,
                          title: str = "") -> None:
    """Fig 7: a spatial arm tracking a 3-D trajectory (every `every`-th posture drawn), and
    the tilting moment and Newton iterations along the path. `track` is a `tracking.Track`."""
    sol = track.solution
    q = np.asarray(sol.q)
    fig = plt.figure(figsize=(12, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    _path_axes(ax, points)
    for pts in _arm_polylines(chain, q[::every]):
        ax.plot(pts[:, 0], pts[:, 2], pts[:, 1], "-o", ms=2, lw=1, alpha=0.6)
    ax.set_title(title or f"{chain.name}: {len(q)} waypoints")
    ax_eta = fig.add_subplot(1, 2, 2)
    ok = np.asarray(sol.status) == 0
    index = np.arange(len(q))
    ax_eta.plot(index[ok], np.asarray(sol.eta)[ok], ".", ms=3, label="eta, converged")
    ax_eta.plot(index[~ok], np.asarray(sol.eta)[~ok], "rx", label="not converged")
    for k in np.flatnonzero(track.jumps):
        ax_eta.axvline(k, color="0.7", lw=0.8)
    ax_eta.set_xlabel("waypoint (grey: posture jumps)")
    ax_eta.set_ylabel("eta (kg m)")
    ax_it = ax_eta.twinx()
    ax_it.plot(index, np.asarray(sol.iterations), "g-", lw=0.6, alpha=0.6)
    ax_it.set_ylabel("Newton iterations", color="g")
    ax_eta.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _arm_polylines(chain, q):
    """Base origin, joints and tip of every posture q (K, n) of a spatial chain: (K, n + 2, 3)."""
    from .spatial import forward_kinematics, joint_frames

    def polyline(qk):
        return jax.numpy.concatenate([jax.numpy.zeros((1, 3)), joint_frames(chain, qk)[1],
                                      forward_kinematics(chain, qk)[None]])
    return np.asarray(jax.vmap(polyline)(jax.numpy.asarray(q)))


def _path_axes(ax, points, arms=None) -> None:
    """The trajectory on 3-D axes drawn in (x, z, y), so that the figure's vertical axis is
    coin_jax's up (y); with `arms` (K, m, 3), equal scales that hold every posture."""
    ax.plot(points[:, 0], points[:, 2], points[:, 1], "k-", lw=1, label="trajectory")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_zlabel("y (m, up)")
    if arms is not None:
        xyz = np.concatenate([points, arms.reshape(-1, 3)])[:, [0, 2, 1]]
        mid, half = (xyz.max(0) + xyz.min(0)) / 2, (xyz.max(0) - xyz.min(0)).max() / 2 + 1e-3
        ax.set(xlim=(mid[0] - half, mid[0] + half), ylim=(mid[1] - half, mid[1] + half),
               zlim=(mid[2] - half, mid[2] + half))


def animate_spatial_tracking(chain, points, track, out_dir: str | Path, frames: int = 48,
                             dpi: int = 75, strip: int = 6) -> Path:
    """The arm along the path: `out_dir`/track.gif (`frames` evenly spaced waypoints, Pillow
    writer, 12 frames/s), or, where no GIF writer is available, a PNG strip of `strip`
    postures, `out_dir`/track_strip.png. Returns the file written."""
    from matplotlib import animation

    q = np.asarray(track.solution.q)
    gif = animation.PillowWriter.isAvailable()
    picks = np.unique(np.linspace(0, len(q) - 1, frames if gif else strip).round().astype(int))
    arms = _arm_polylines(chain, q[picks])
    if not gif:
        path = Path(out_dir) / "track_strip.png"
        fig = plt.figure(figsize=(2.2 * len(picks), 2.6))
        for i, (k, pts) in enumerate(zip(picks, arms)):
            ax = fig.add_subplot(1, len(picks), i + 1, projection="3d")
            _path_axes(ax, points, arms)
            ax.plot(pts[:, 0], pts[:, 2], pts[:, 1], "-o", color="tab:blue", ms=2, lw=1.5)
            ax.set_title(f"waypoint {k}", fontsize=7)
            ax.tick_params(labelsize=5)
        fig.tight_layout()
        fig.savefig(path, dpi=dpi)
        plt.close(fig)
        return path
    path = Path(out_dir) / "track.gif"
    fig = plt.figure(figsize=(4, 4))
    ax = fig.add_subplot(projection="3d")
    _path_axes(ax, points, arms)
    ax.tick_params(labelsize=5)
    ax.locator_params(nbins=4)  # tick labels are most of the drawing time
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.label.set_size(7)
    arm, = ax.plot([], [], [], "-o", color="tab:blue", ms=2, lw=1.5)
    title = ax.set_title("", fontsize=8)
    writer = animation.PillowWriter(fps=12)
    with writer.saving(fig, path, dpi):  # one draw per frame (FuncAnimation.save draws two)
        for k, pts in zip(picks, arms):
            arm.set_data_3d(pts[:, 0], pts[:, 2], pts[:, 1])
            title.set_text(f"{chain.name}: waypoint {k} / {len(q)}")
            writer.grab_frame()
    plt.close(fig)
    return path
