"""`coin-jax adapt --robot ROBOT.json`: the 3-D closed loop (Section III over a support
polygon, `mobile.closed_loop`) on a whole robot from its robot file (`mobile.load_robot`).

The task is a reach and lift: the arm holds the object at `--target` (robot frame, m;
default: in front of the shoulder, 0.6 of the arm's reach forward and 0.25 of it down) from
the posture that minimises the tilting moment about the edge critical without a load
(multistart), while the load ramps up to `--load` kg over `--ramp` s. Defaults scale with
the robot: the load is 1.25 times the static tipping load at that posture (the smallest
load that tips the fixed base over an edge), delta_eta a quarter of the smallest no-load
margin.
Runs with and without adaptation, then a what-if sweep in one vmapped call per mode
(`mobile.sweep`): `--scenarios` random scenarios (load 0.5-1.5 times, base mass 0.8-1.2
times, the pull up to 0.6 rad from the vertical in any direction; `mobile.random_scenarios`)
and the grid of loads x base masses of the planar sweep figure. Writes DIR/summary.json,
DIR/timeseries.csv, DIR/mobile_top_view.png (support polygon, centre-of-mass and zero-moment-
point tracks), DIR/mobile_timeseries.png and DIR/mobile_sweep.png; progress on stderr. Bad
input: one line, exit 2, nothing written.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

from .options import output_dir

TARGET_FORWARD, TARGET_DOWN = 0.6, 0.25  # of the arm's reach, from the shoulder
LOAD_FACTOR = 1.25                       # default load / static tipping load
DELTA_ETA_SHARE = 0.25                   # default delta_eta / smallest no-load margin
TASK_DEFAULTS = {"ramp": 3.0, "duration": 4.0, "period": 0.02, "max_accel": 1.0,
                 "max_speed": 0.5, "pull_tilt": 0.0, "pull_azimuth": 0.0, "noise": 0.0}
SCENARIOS = 64  # random what-if scenarios by default (the sweep compiles once, then ~30 ms each)


def add_arguments(parser) -> None:
    """The options of `adapt --robot` (the task; every one has a default)."""
    g = parser.add_argument_group("with --robot (the 3-D closed loop on a whole robot)")
    g.add_argument("--robot", help="robot file (JSON, docs/mobile.md): run the 3-D loop on it")
    g.add_argument("--target", type=float, nargs=3, metavar=("X", "Y", "Z"),
                   help="grasp point in the robot frame, m (default: in front of the shoulder)")
    g.add_argument("--load", type=float, help="full tip load, kg (default: 1.25 times the "
                                              "static tipping load)")
    g.add_argument("--delta-eta", type=float, help="eq 20 safety margin, kg m (default: a "
                                                   "quarter of the smallest no-load margin)")
    for name, unit in (("ramp", "s"), ("duration", "s"), ("period", "s"), ("max_accel", "m/s^2"),
                       ("max_speed", "m/s"), ("pull_tilt", "deg from the vertical"),
                       ("pull_azimuth", "deg from x towards z"), ("noise", "kg, force sensor")):
        g.add_argument(f"--{name.replace('_', '-')}", type=float,
                       help=f"{unit} (default {TASK_DEFAULTS[name]:g})")


def _progress(message: str) -> None:
    print(f"coin-jax adapt: {message}", file=sys.stderr, flush=True)


def _task(args) -> dict:
    """The task options, checked (ValueError naming the option)."""
    task = {k: getattr(args, k) if getattr(args, k) is not None else v
            for k, v in TASK_DEFAULTS.items()}
    for k, v in task.items():
        if not math.isfinite(v):
            raise ValueError(f"--{k.replace('_', '-')}: expected a finite number, got {v}")
        if k in ("ramp", "duration", "period", "max_accel", "max_speed") and v <= 0:
            raise ValueError(f"--{k.replace('_', '-')}: must be positive, got {v}")
    if task["noise"] < 0:
        raise ValueError(f"--noise: must be non-negative, got {task['noise']}")
    for k in ("load", "delta_eta"):
        v = getattr(args, k)
        if v is not None and (not math.isfinite(v) or v < 0):
            raise ValueError(f"--{k.replace('_', '-')}: must be a non-negative number, got {v}")
    if args.target is not None and not all(math.isfinite(v) for v in args.target):
        raise ValueError(f"--target: expected three finite numbers, got {args.target}")
    steps = int(round(task["duration"] / task["period"]))
    if steps < 3:
        raise ValueError(f"--duration: needs at least 3 periods, got {task['duration']} s")
    return {**task, "steps": steps}


def default_target(arm):
    """In front of the shoulder (the arm's first joint): TARGET_FORWARD of the reach along
    x, TARGET_DOWN of it down."""
    import numpy as np
    shoulder = np.asarray(arm.origin_xyz[0])
    return shoulder + arm.reach * np.array([TARGET_FORWARD, -TARGET_DOWN, 0.0])


def static_tipping_load(case, q) -> float:
    """The smallest weight at the tip (kg) that makes some no-load margin zero at posture q
    (inf where no edge loses margin)."""
    import jax.numpy as jnp
    import numpy as np

    from ..mobile import margins
    free = np.asarray(margins(case, q, jnp.zeros(3)))
    per_kg = free - np.asarray(margins(case, q, jnp.array([0.0, -1.0, 0.0])))
    return float(np.min(np.where(per_kg > 0, free / np.where(per_kg > 0, per_kg, 1.0), np.inf)))


def run_robot(args) -> dict:
    """The handler of `adapt --robot`: validate everything, then compute, then write."""
    import jax
    import numpy as np

    from .. import mobile, plotting
    from ..core.files import atomic_write
    from .adapt import _print_table, _scalars

    out = output_dir(args.out)
    task = _task(args)
    robot = mobile.load_robot(args.robot)
    start = time.perf_counter()
    target = np.asarray(args.target, float) if args.target is not None else \
        default_target(robot.arm)
    case = robot.case(target, period=task["period"], steps=task["steps"],
                      max_speed=task["max_speed"])
    _progress(f"{robot.name}: {robot.arm.n}-joint arm {robot.mount} -> {robot.tip}, "
              f"{robot.arm.total_mass:.2f} kg, {len(robot.support.vertices)}-edge polygon; "
              f"initial posture at {np.round(target, 3).tolist()} (multistart)")
    q0 = mobile.initial_posture(case)
    free = np.asarray(mobile.margins(case, q0, jax.numpy.zeros(3)))
    tipping = static_tipping_load(case, q0)
    load = args.load if args.load is not None else LOAD_FACTOR * tipping
    if not math.isfinite(load):
        raise ValueError("--load: no load at the tip tips this robot from that posture; give "
                         "one")
    delta_eta = args.delta_eta if args.delta_eta is not None else \
        DELTA_ETA_SHARE * float(np.min(free))
    scenario = mobile.make_scenario(
        load_mass=load, ramp_time=task["ramp"], base_mass=float(robot.arm.base_mass),
        delta_eta=delta_eta, force_noise=task["noise"], max_accel=task["max_accel"],
        pull_tilt=math.radians(task["pull_tilt"]), pull_azimuth=math.radians(task["pull_azimuth"]),
        seed=0)
    runs = {}
    for adapt, label in ((True, "with adaptation"), (False, "without adaptation")):
        _progress(f"closed loop {label}: {task['steps']} samples, load {load:.2f} kg"
                  + (" (compiling first)" if adapt else ""))
        t0 = time.perf_counter()
        runs[adapt] = jax.device_get(mobile.simulate(case, scenario, q0, adapt))
        _progress(f"  done in {time.perf_counter() - t0:.1f} s")
    sweep = _sweep(case, scenario, q0, args.scenarios or SCENARIOS, args.seed)
    elapsed = time.perf_counter() - start

    def scalars(run):
        s = mobile.summarize(run)
        return {**_scalars(s), "tip_edge": None if int(s.tip_edge) < 0 else int(s.tip_edge)}
    summary = {
        "adapted": scalars(runs[True]), "baseline": scalars(runs[False]),
        "robot": {"file": str(args.robot), "name": robot.name, "urdf": str(robot.urdf),
                  "mount": robot.mount, "tip": robot.tip, "joints": list(robot.arm.joint_names),
                  "total_mass": robot.arm.total_mass, "base_mass": float(robot.arm.base_mass),
                  "base_com": np.asarray(robot.arm.base_com).tolist(),
                  "polygon": np.asarray(robot.support.vertices).tolist(),
                  "floor": float(robot.support.floor), "contacts": list(robot.contacts),
                  "base_configuration": robot.base_configuration},
        "task": {"target": np.asarray(target).tolist(), "load_mass": float(load),
                 "static_tipping_load": tipping, "delta_eta": float(delta_eta),
                 "ramp_time": task["ramp"], "duration": task["steps"] * task["period"],
                 "period": task["period"], "max_accel": task["max_accel"],
                 "max_speed": task["max_speed"], "pull_tilt_deg": task["pull_tilt"],
                 "pull_azimuth_deg": task["pull_azimuth"], "force_noise": task["noise"],
                 "initial_posture": np.asarray(q0).tolist(),
                 "initial_margins": free.tolist()},
        "sweep": sweep["summary"], "seconds": elapsed}
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "summary.json", (json.dumps(summary, indent=2) + "\n").encode())
    _write_timeseries(out / "timeseries.csv", runs[True], runs[False])
    plotting.plot_support_top_view(robot.support, target, runs[True], runs[False],
                                   out / "mobile_top_view.png", title=robot.name)
    plotting.plot_mobile_timeseries(runs[True], runs[False], float(delta_eta),
                                    out / "mobile_timeseries.png")
    plotting.plot_adaptive_sweep(*sweep["grid"], out / "mobile_sweep.png")
    _print_table(summary)
    return summary


def _sweep(case, scenario, q0, n: int, seed: int) -> dict:
    """n random what-if scenarios and the load x base mass grid (`adapt.GRID`) around
    `scenario`, with and without adaptation, in one vmapped batch per mode: the summary's
    entry and the sweep figure's arrays."""
    import jax
    import numpy as np

    from .. import mobile
    from ..adaptive import grid_scenarios
    from .adapt import GRID
    loads = np.linspace(0.5, 1.5, GRID[0]) * float(scenario.load_mass)
    masses = np.linspace(0.75, 1.25, GRID[1]) * float(scenario.base_mass)
    batch = jax.tree_util.tree_map(lambda a, b: jax.numpy.concatenate([a, b]),
                                   mobile.random_scenarios(scenario, n, seed),
                                   grid_scenarios(scenario, loads, masses))
    _progress(f"what-if sweep: {n} random scenarios and the {GRID[0]} x {GRID[1]} grid of load "
              "x base mass, with and without adaptation (compiling first)")
    t0 = time.perf_counter()
    tipped, travel = {}, None
    for adapt in (True, False):
        s = jax.device_get(mobile.sweep(case, batch, q0, adapt))
        tipped[adapt] = np.asarray(s.tipped)
        travel = np.asarray(s.travel) if adapt else travel
    _progress(f"  done in {time.perf_counter() - t0:.1f} s")
    shape = (len(loads), len(masses))
    return {"summary": {"scenarios": n, "seed": seed,
                        "upright_rate_adapted": 1.0 - float(np.mean(tipped[True][:n])),
                        "upright_rate_baseline": 1.0 - float(np.mean(tipped[False][:n])),
                        "grid_loads": loads.tolist(), "grid_base_masses": masses.tolist()},
            "grid": (loads, masses, travel[n:].reshape(shape), tipped[True][n:].reshape(shape),
                     tipped[False][n:].reshape(shape))}


def _write_timeseries(path: Path, run, baseline) -> None:
    import numpy as np

    from .adapt import write_samples
    k_edges, n = run.margins.shape[-1], run.q.shape[-1]
    header = ["t", "load", "min_margin", "min_margin_baseline", "critical_edge", "violated",
              "base_x", "base_z", "accel_x", "accel_z", "com_x", "com_y", "com_z", "zmp_x",
              "zmp_z", "zmp_x_baseline", "zmp_z_baseline",
              *(f"margin_{e}" for e in range(k_edges)), *(f"q{i + 1}" for i in range(n)),
              "status"]
    rows = ([run.time[k], run.load[k], np.min(run.margins[k]), np.min(baseline.margins[k]),
             run.critical[k], int(run.violated[k]), *run.base[k], *run.base_accel[k],
             *run.com[k], *run.zmp[k], *baseline.zmp[k], *run.margins[k], *run.q[k]]
            for k in range(len(run.time)))
    write_samples(path, header, rows, run.status)
