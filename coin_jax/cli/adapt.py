"""`coin-jax adapt`: the Section III closed loop (case study, baseline and what-if sweep).

Writes DIR/summary.json, DIR/timeseries.csv
and DIR/adaptive_{snapshots,timeseries,sweep}.png; prints a short table. Heavy imports
(JAX, matplotlib) happen in the handler, so building the parser stays cheap.

--scenario takes `case-study` (the default, `adaptive.case_study`) or a JSON object that
overrides any of its fields: arm (preset name or arm object), base_com, pivot, target
([x, y] m, arm frame), period, duration, max_speed, servo_time, and the scenario fields
load_mass, ramp_time, base_mass, delta_eta, force_noise, max_accel, seed.

--robot ROBOT.json runs the 3-D loop on a whole robot instead (`adapt_robot`).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

from . import adapt_robot
from .options import output_dir, positive_int

PRESET = "case-study"
DEFAULT_SCENARIOS = 1000
GRID = (8, 8)  # loads x base masses of the sweep figure
_VECTORS = ("base_com", "pivot", "target")
_POSITIVE = ("period", "duration", "max_speed", "servo_time", "ramp_time", "base_mass",
             "max_accel")
_NON_NEGATIVE = ("load_mass", "delta_eta", "force_noise")


def add_parser(subparsers) -> None:
    """Register `adapt [--scenario PRESET|FILE.json] [--scenarios N] [--no-adapt] --out DIR`
    and `adapt --robot ROBOT.json [task options] --out DIR` (`adapt_robot`)."""
    a = subparsers.add_parser("adapt", help="adaptive manipulation (Section III): case study, "
                                            "baseline without adaptation, what-if sweep")
    a.add_argument("--scenario", "--config", dest="scenario", default=PRESET,
                   help=f"{PRESET!r} (default) or FILE.json overriding its fields")
    a.add_argument("--scenarios", type=positive_int,
                   help=f"random what-if scenarios (default {DEFAULT_SCENARIOS}; with --robot "
                        f"{adapt_robot.SCENARIOS})")
    a.add_argument("--seed", type=int, default=0, help="seed of the what-if draw (default 0)")
    a.add_argument("--no-adapt", action="store_true",
                   help="timeseries.csv and the snapshots show the run without adaptation")
    a.add_argument("--out", required=True, help="directory for summary.json, CSV and figures")
    adapt_robot.add_arguments(a)
    a.set_defaults(func=run)


def run(args) -> None:
    robot_only = [k for k in adapt_robot.TASK_DEFAULTS.keys() | {"target", "load", "delta_eta"}
                  if getattr(args, k) is not None]
    if args.robot is not None:
        if args.scenario != PRESET or args.no_adapt:
            raise ValueError("--robot: runs the 3-D loop on a whole robot; --scenario and "
                             "--no-adapt are for the planar case study")
        adapt_robot.run_robot(args)
        return
    if robot_only:
        raise ValueError(f"--{sorted(robot_only)[0].replace('_', '-')}: needs --robot")
    run_adapt(args.scenario, args.out, args.scenarios or DEFAULT_SCENARIOS, args.seed,
              show_baseline=args.no_adapt)


def load_case(spec: str):
    """(Case, Scenario) from the preset name or a JSON file; ValueError names file and field."""
    import dataclasses

    import jax.numpy as jnp

    from ..adaptive import Scenario, case_study, make_scenario
    from ..planar import PlanarArm, arm_from_dict
    from .arms import resolve_arm

    case, scenario = case_study()
    if spec == PRESET:
        return case, scenario
    path = Path(spec)
    if not path.is_file():
        raise ValueError(f"--scenario: {spec!r} is neither the preset {PRESET!r} nor a file")
    try:
        d = json.loads(path.read_text(encoding="utf-8-sig"))
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: invalid JSON at line {exc.lineno}: {exc.msg}") from None
    if not isinstance(d, dict):
        raise ValueError(f"{path}: top level must be a JSON object")
    fields = [f.name for f in dataclasses.fields(Scenario)]
    known = {"arm", "duration", "period", "max_speed", "servo_time", *_VECTORS, *fields}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(f"{path}: unknown keys {unknown} (allowed: {', '.join(sorted(known))})")
    values = {k: _number(path, k, v) for k, v in d.items() if k not in ("arm", *_VECTORS)}
    vectors = {k: _pair(path, k, d[k]) for k in _VECTORS if k in d}
    arm = case.arm
    if "arm" in d:
        arm = resolve_arm(d["arm"]) if isinstance(d["arm"], str) else \
            arm_from_dict(d["arm"], f"{path}: arm")
        if not isinstance(arm, PlanarArm):
            raise ValueError(f"{path}: arm: the Section III case study takes a planar arm, "
                             f"got {d['arm']!r}")
    period = values.get("period", case.period)
    duration = values.get("duration", case.steps * case.period)
    steps = int(round(duration / period))
    if steps < 3:
        raise ValueError(f"{path}: duration: needs at least 3 periods, got {duration} s")
    case = dataclasses.replace(
        case, arm=arm, period=period, steps=steps,
        max_speed=values.get("max_speed", case.max_speed),
        servo_time=values.get("servo_time", case.servo_time),
        **{k: jnp.asarray(v) for k, v in vectors.items()})
    merged = {f: values.get(f, getattr(scenario, f)) for f in fields}
    return case, make_scenario(**merged)


def _number(path, field, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{path}: {field}: expected a finite number, got {value!r}")
    if field in _POSITIVE and value <= 0:
        raise ValueError(f"{path}: {field}: must be positive, got {value}")
    if field in _NON_NEGATIVE and value < 0:
        raise ValueError(f"{path}: {field}: must be non-negative, got {value}")
    if field == "seed" and value != int(value):
        raise ValueError(f"{path}: seed: expected an integer, got {value}")
    return float(value)


def _pair(path, field, value) -> list[float]:
    if not isinstance(value, list) or len(value) != 2 or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            for v in value):
        raise ValueError(f"{path}: {field}: expected [x, y] in metres, got {value!r}")
    return [float(v) for v in value]


def _scalars(summary, index=None) -> dict:
    pick = (lambda x: x) if index is None else (lambda x: x[index])  # noqa: E731
    s = {k: float(pick(v)) for k, v in summary._asdict().items()}
    return {"total_displacement_m": s["travel"], "min_margin": s["min_margin"],
            "final_margin": s["final_margin"], "tipped_over": bool(s["tipped"]),
            "tip_time_s": None if math.isnan(s["tip_time"]) else s["tip_time"],
            "first_violation_s": None if math.isnan(s["first_violation"])
            else s["first_violation"], "solver_failures": int(s["solver_failures"])}


def run_adapt(spec: str, out_dir: str | Path, n_scenarios: int = DEFAULT_SCENARIOS,
              seed: int = 0, show_baseline: bool = False) -> dict:
    """The handler: case study with and without adaptation, sweeps, files; returns summary."""
    import jax
    import numpy as np

    from .. import plotting
    from ..adaptive import (grid_scenarios, initial_posture, random_scenarios, simulate,
                            summarize, sweep)
    from ..core.files import atomic_write

    out = output_dir(out_dir)
    case, scenario = load_case(spec)
    start = time.perf_counter()
    q0 = initial_posture(case)
    adapted, baseline = (jax.device_get(simulate(case, scenario, q0, a)) for a in (True, False))
    draws = random_scenarios(scenario, n_scenarios, seed)
    upright = {a: 1.0 - float(np.mean(np.asarray(sweep(case, draws, q0, a).tipped, float)))
               for a in (True, False)}
    load_mass, base_mass = float(scenario.load_mass), float(scenario.base_mass)
    loads = np.linspace(0.5, 1.5, GRID[0]) * load_mass
    masses = np.linspace(0.75, 1.25, GRID[1]) * base_mass
    grid = grid_scenarios(scenario, loads, masses)
    on_grid = {a: sweep(case, grid, q0, a) for a in (True, False)}
    elapsed = time.perf_counter() - start

    summary = {"adapted": _scalars(summarize(adapted)),
               "baseline": _scalars(summarize(baseline)),
               "sweep": {"scenarios": n_scenarios, "seed": seed,
                         "upright_rate_adapted": upright[True],
                         "upright_rate_baseline": upright[False]},
               "case": {"arm": case.arm.to_dict(), "base_com": np.asarray(case.base_com).tolist(),
                        "pivot": np.asarray(case.pivot).tolist(),
                        "target": np.asarray(case.target).tolist(), "period": case.period,
                        "duration": case.steps * case.period, "max_speed": case.max_speed,
                        "servo_time": case.servo_time,
                        **{k: v.item() for k, v in vars(scenario).items()}},
               "seconds": elapsed}
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "summary.json", (json.dumps(summary, indent=2) + "\n").encode())
    shown = baseline if show_baseline else adapted
    _write_timeseries(out / "timeseries.csv", shown, baseline)
    plotting.plot_adaptive_snapshots(case.arm, case.base_com, case.pivot, case.target, shown,
                                     out / "adaptive_snapshots.png")
    plotting.plot_adaptive_timeseries(adapted, baseline, float(scenario.delta_eta),
                                      out / "adaptive_timeseries.png")
    shape = (len(loads), len(masses))
    plotting.plot_adaptive_sweep(loads, masses, np.asarray(on_grid[True].travel).reshape(shape),
                                 np.asarray(on_grid[True].tipped).reshape(shape),
                                 np.asarray(on_grid[False].tipped).reshape(shape),
                                 out / "adaptive_sweep.png")
    _print_table(summary)
    return summary


def _write_timeseries(path: Path, run, baseline) -> None:
    import numpy as np
    n = run.q.shape[-1]
    header = ["t", "load", "margin", "margin_baseline", "violated", "base_x", "base_accel",
              "lever_target", *(f"q{i + 1}" for i in range(n)), "status"]
    rows = ([run.time[k], run.load[k], run.margin[k], baseline.margin[k], int(run.violated[k]),
             run.base_x[k], run.base_accel[k], run.lever_target[k], *np.asarray(run.q[k])]
            for k in range(len(run.time)))
    write_samples(path, header, rows, run.status)


def write_samples(path: Path, header, rows, statuses) -> None:
    """A time series CSV (atomically): the header, then per sample its numbers (%.9g) and
    its solver status label last."""
    from ..core.files import atomic_write
    from ..core.solution import STATUS_LABELS
    lines = [",".join(header)] + [",".join(f"{v:.9g}" for v in values) + f",{STATUS_LABELS[s]}"
                                  for values, s in zip(rows, statuses)]
    atomic_write(path, ("\n".join(lines) + "\n").encode())


def _print_table(summary: dict) -> None:
    a, b = summary["adapted"], summary["baseline"]
    tip = lambda r: f"yes, t = {r['tip_time_s']:.2f} s" if r["tipped_over"] else "no"  # noqa: E731
    print(f"{'run':<16}{'travel [m]':>11}{'min margin':>12}  tips over")
    print(f"{'adaptive':<16}{a['total_displacement_m']:>11.3f}{a['min_margin']:>12.2f}  {tip(a)}")
    print(f"{'no adaptation':<16}{b['total_displacement_m']:>11.3f}{b['min_margin']:>12.2f}  "
          f"{tip(b)}")
    if "sweep" not in summary:
        print(f"({summary['seconds']:.1f} s)")
        return
    s = summary["sweep"]
    print(f"sweep of {s['scenarios']} scenarios: upright {100 * s['upright_rate_adapted']:.1f} % "
          f"adaptive, {100 * s['upright_rate_baseline']:.1f} % without "
          f"({summary['seconds']:.1f} s)")
