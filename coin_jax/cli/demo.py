"""`coin-jax demo`: the Section II.F case study (4-link preset, R = 1.4 m circle)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from ..core.selection import reaches_reference
from ..core.timing import time_call
from ..planar import PlanarArm, coin_solve, multistart_solve, paper_warm_start, train
from .arms import resolve_arm

DEMO_RADIUS = 1.4
FULL = dict(samples=200, seeds=1024, targets=181, reference_seeds=2048)
QUICK = dict(samples=60, seeds=256, targets=37, reference_seeds=512)


def circlecheck_targets(radius: float, betas_deg) -> np.ndarray:
    b = np.deg2rad(np.asarray(betas_deg, dtype=float))
    return np.stack([radius * np.cos(b), radius * np.sin(b)], -1)


def run_demo(arm: PlanarArm, out_dir: str | Path, quick: bool = False,
             progress: bool = True) -> dict:
    """Train, solve the circle sweep beta in [-20, 70] deg, compare with multistart, plot."""
    cfg = QUICK if quick else FULL
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    log = (lambda msg: print(msg, file=sys.stderr)) if progress else (lambda msg: None)

    log(f"training {arm.name}: {cfg['samples']} samples x {cfg['seeds']} seeds per ray ...")
    start = time.perf_counter()
    table = train(arm, n_samples=cfg["samples"], n_seeds=cfg["seeds"], progress=progress)
    train_s = time.perf_counter() - start

    betas = np.linspace(-20.0, 70.0, cfg["targets"])
    targets = circlecheck_targets(DEMO_RADIUS, betas)
    log(f"multistart reference: {len(targets)} targets x {cfg['reference_seeds']} seeds ...")
    ms = lambda t: multistart_solve(arm, t, n_seeds=cfg["reference_seeds"], seed=1,  # noqa: E731
                                    progress=progress)
    ms(targets[:64])  # compile the chunk shape apart from the timing
    start = time.perf_counter()
    reference = ms(targets)
    ms_us = (time.perf_counter() - start) / len(targets) * 1e6

    rows = {}
    for method in ("coin", "paper"):
        compile_s, run_s = time_call(lambda t, m=method: coin_solve(table, t, method=m), targets)
        sol = coin_solve(table, targets, method=method)
        it = np.asarray(sol.iterations)
        rows[method] = dict(global_rate=float(reaches_reference(sol, reference).mean()),
                            iterations=(int(it.min()), float(np.median(it)), int(it.max())),
                            us_per_task=run_s / len(targets) * 1e6, compile_s=compile_s,
                            speedup=ms_us / (run_s / len(targets) * 1e6), solution=sol)

    from .. import plotting  # figures only here: the solver never imports matplotlib
    plotting.plot_training_history(table, out_dir / "training_history.png")
    shown = np.linspace(0, len(targets) - 1, 7).round().astype(int)
    q0, _ = paper_warm_start(arm, table.axis_fit("paper"), jnp.asarray(targets[shown]))
    initial = table.q[0, np.argmin(np.abs(table.radii - DEMO_RADIUS))]
    plotting.plot_postures(arm, initial, np.asarray(q0[:, 0]),
                           rows["coin"]["solution"].q[shown], targets[shown],
                           out_dir / "postures.png")

    print(f"COIN demo: {arm.name}, {len(targets)} targets on R = {DEMO_RADIUS} m, "
          f"beta {betas[0]:g}..{betas[-1]:g} deg; training {train_s:.1f} s "
          f"({len(table.directions)} rays x {cfg['samples']} samples x {cfg['seeds']} seeds), "
          f"family jumps at R = {[round(r, 3) for r in table.jump_radii(0)]}")
    print(f"{'method':<12}{'global rate':>12}{'iters min/med/max':>20}{'us/task':>10}"
          f"{'speed-up vs multistart':>24}")
    for method, r in rows.items():
        lo, med, hi = r["iterations"]
        print(f"{method:<12}{r['global_rate']:>12.1%}{f'{lo}/{med:g}/{hi}':>20}"
              f"{r['us_per_task']:>10.1f}{r['speedup']:>23.0f}x")
    print(f"{'multistart':<12}{'(reference)':>12}{'':>20}{ms_us:>10.0f}"
          f"   ({cfg['reference_seeds']} seeds per task)")
    print(f"figures: {out_dir / 'training_history.png'}, {out_dir / 'postures.png'}")
    return {"train_s": train_s, "multistart_us_per_task": ms_us,
            "methods": {m: {k: v for k, v in r.items() if k != "solution"}
                        for m, r in rows.items()}}


def add_parser(subparsers) -> None:
    d = subparsers.add_parser("demo", help="the paper's 4-link case study with figures")
    d.add_argument("--arm", default="planar4", help="planar preset or ARM.json (default planar4)")
    d.add_argument("--out", default="coin_demo", help="directory for the figures")
    d.add_argument("--quick", action="store_true", help="smaller training and sweep (~30 s)")
    d.set_defaults(func=run)


def run(args) -> None:
    arm = resolve_arm(args.arm)
    if not isinstance(arm, PlanarArm):
        raise ValueError(f"--arm: the demo is the planar case study; {args.arm!r} is spatial")
    run_demo(arm, args.out, quick=args.quick)
