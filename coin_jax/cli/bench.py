"""`coin-jax bench`: coin_jax against its peers on the same tasks, and the speed targets.

Tasks (planar4 preset): targets on the R = 1.4 m circle, beta in [-20, 70] deg (the paper's
case study), and random reachable targets, uniform over the annulus. The global reference is a
multistart (`multistart.multistart_solve`); every method is graded by `reaches_reference`.
Timings are medians of repeated calls after a warm-up (`timing.time_call`); compile time is
reported apart. Peers (`peers.py`) run from the same rotated warm starts coin_jax uses.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import os
import platform
import sys
import time

import numpy as np

BATCH_KEYS = (1, 100, 10_000, 100_000)
CIRCLE_RADIUS = 1.4


@dataclasses.dataclass(frozen=True)
class BenchConfig:
    """Sizes of one bench run; FULL the published figures', QUICK the CI smoke test's."""

    train_samples: int = 200       # training samples along the axis
    train_seeds: int = 1024        # multistart seeds per training sample
    batches: tuple = BATCH_KEYS    # coin_jax batch sizes to time (others are reported null)
    circle_tasks: int = 181        # peer/grading tasks on the circle
    random_tasks: int = 200        # peer/grading tasks at random reachable targets
    multistart_tasks: int = 40     # of those, the ones given to the 100-start SLSQP
    multistart_starts: int = 100
    reference_seeds: int = 2048    # seeds of the global reference
    repeats: int = 5               # timed repeats after the warm-up
    single_repeats: int = 200      # repeats of the single-task latency
    spatial_samples: int = 32      # spatial11: training samples along each ray
    spatial_seeds: int = 32        # ... and multistart seeds per sample / reference target
    spatial_grid: tuple = (5, 8)   # ... training rays: sphere_directions(*grid), the default
    spatial_tasks: int = 500       # spatial11: trefoil waypoints timed as one batch
    spatial_reference_tasks: int = 20  # ... of which graded against the multistart


FULL = BenchConfig()
QUICK = BenchConfig(train_samples=40, train_seeds=128, batches=(1, 100, 10_000), circle_tasks=19,
                    random_tasks=12, multistart_tasks=2, multistart_starts=100,
                    reference_seeds=512, repeats=3, single_repeats=50, spatial_samples=12,
                    spatial_seeds=16, spatial_grid=(3, 4), spatial_tasks=50,
                    spatial_reference_tasks=4)


def circlecheck_targets(n: int) -> np.ndarray:
    beta = np.deg2rad(np.linspace(-20.0, 70.0, n))
    return CIRCLE_RADIUS * np.stack([np.cos(beta), np.sin(beta)], -1)


def machine_info() -> dict:
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            model = next(line.split(":", 1)[1].strip() for line in f if "model name" in line)
    except (OSError, StopIteration):
        pass
    import jax
    return {"cpu": model, "cores": os.cpu_count(), "platform": platform.platform(),
            "jax_backend": jax.default_backend(), "x64": bool(jax.config.jax_enable_x64),
            "load_average_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None}


def versions() -> dict:
    from importlib import metadata
    out = {"python": platform.python_version()}
    for name in ("coin_jax", "jax", "jaxlib", "numpy", "scipy", "casadi"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def _train(arm, samples, seeds, progress):
    """The training figure is along the paper's single axis."""
    from ..planar import train
    return train(arm, n_samples=samples, n_seeds=seeds, progress=progress, n_rays=1)


def run_bench(config: BenchConfig = FULL, progress: bool = True, devices=None) -> dict:
    """Every figure as a JSON-ready dict (see the module docstring).

    With `devices` (a list of JAX devices) the batched solves are sharded over them
    (`sharding.coin_solve_sharded`); the single-task latency stays on one device.
    """
    import jax

    from ..core.selection import reaches_reference
    from ..core.timing import time_call
    from ..planar import (candidate_starts, coin_solve, multistart_solve, preset,
                          random_targets, train)
    from .peers import peer_solve

    log = (lambda msg: print(msg, file=sys.stderr, flush=True)) if progress else (lambda m: None)
    arm = preset("planar4")
    out = {"date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
           "machine": machine_info(), "versions": versions(),
           "config": dataclasses.asdict(config)}

    log(f"training {config.train_samples} samples x {config.train_seeds} seeds (twice: "
        "the first call compiles) ...")
    start = time.perf_counter()
    _train(arm, config.train_samples, config.train_seeds, progress)
    first_train_s = time.perf_counter() - start
    start = time.perf_counter()
    _train(arm, config.train_samples, config.train_seeds, progress)
    train_s = time.perf_counter() - start
    log("training the default table for the solves ...")
    start = time.perf_counter()
    table = train(arm, n_samples=config.train_samples, n_seeds=config.train_seeds,
                  progress=progress)
    out["training"] = {"samples": config.train_samples, "seeds": config.train_seeds, "rays": 1,
                       "seconds": train_s, "first_call_seconds": first_train_s,
                       "default_table": {"rays": int(len(np.atleast_1d(table.directions))),
                                         "seconds": time.perf_counter() - start}}

    circle = circlecheck_targets(config.circle_tasks)
    rand = random_targets(arm, config.random_tasks)
    tasks = np.concatenate([circle, rand])
    sets = {"circle": slice(0, len(circle)), "random": slice(len(circle), len(tasks))}
    log(f"multistart reference: {len(tasks)} tasks x {config.reference_seeds} seeds ...")
    reference = multistart_solve(arm, tasks, n_seeds=config.reference_seeds, seed=1,
                                 progress=progress)

    def grade(sol, idx=slice(None)):
        ok = reaches_reference(jax.tree_util.tree_map(lambda x: np.asarray(x)[idx], sol),
                               jax.tree_util.tree_map(lambda x: np.asarray(x)[idx], reference))
        return float(ok.mean()) if ok.size else None

    log("coin_jax: batches " + ", ".join(map(str, config.batches)) + " ...")
    if devices is None:
        batch_solve = coin_solve
    else:
        import functools

        from ..planar.sharding import coin_solve_sharded
        batch_solve = functools.partial(coin_solve_sharded, devices=devices)
    sol = batch_solve(table, tasks)
    it = np.asarray(sol.iterations)
    p4 = {"coin_us_per_task": {}, "coin_us_per_task_reason": {},
          "tasks": {"circle": len(circle), "random": len(rand),
                    "batch_targets": "random reachable (whole annulus)"}}
    pool = random_targets(arm, max(config.batches), seed=2)
    for size in BATCH_KEYS:
        if size not in config.batches:
            p4["coin_us_per_task"][str(size)] = None
            p4["coin_us_per_task_reason"][str(size)] = "not measured in --quick"
            continue
        compile_s, run_s = time_call(lambda t: batch_solve(table, t), pool[:size],
                                     repeats=config.repeats)
        p4["coin_us_per_task"][str(size)] = run_s / size * 1e6
        p4.setdefault("first_call_s", {})[str(size)] = compile_s
        log(f"  batch {size}: {run_s / size * 1e6:.3f} us/task")
    largest = max(config.batches)
    # compile apart: the first call at the largest batch minus a steady-state call
    p4["compile_s"] = p4["first_call_s"][str(largest)] - \
        p4["coin_us_per_task"][str(largest)] * largest * 1e-6
    p4["compile_batch"] = largest
    circle_pool = circlecheck_targets(largest)
    p4["coin_us_per_task_circle"] = {str(largest): time_call(
        lambda t: batch_solve(table, t), circle_pool, repeats=config.repeats)[1] / largest * 1e6}
    p4["devices"] = 1 if devices is None else len(devices)

    one = tasks[:1]
    jitted = jax.jit(lambda t: coin_solve(table, t))  # a control loop's jitted step
    p4["single_task_us"] = time_call(jitted, one, repeats=config.single_repeats)[1] * 1e6
    p4["single_task_api_us"] = time_call(lambda t: coin_solve(table, t), one,
                                         repeats=config.single_repeats)[1] * 1e6
    p4["iterations"] = {"median": float(np.median(it)), "max": int(it.max())}
    p4["global_rate"] = grade(sol)
    p4["global_rate_by_set"] = {k: grade(sol, s) for k, s in sets.items()}

    starts = np.asarray(candidate_starts(table, tasks)[0])  # peers start where COIN does
    ms_idx = np.concatenate([np.arange(len(circle))[:config.multistart_tasks // 2],
                             len(circle) + np.arange(len(rand))[:config.multistart_tasks -
                                                               config.multistart_tasks // 2]])
    rng = np.random.default_rng(3)
    random_starts = rng.uniform(-np.pi, np.pi, (len(ms_idx), config.multistart_starts, arm.n))
    peers = {}
    for name, peer, idx, q0 in (("slsqp_warm", "slsqp", slice(None), starts),
                                ("slsqp_multistart100", "slsqp", ms_idx, random_starts),
                                ("ipopt_warm", "ipopt", slice(None), starts)):
        log(f"{name}: {len(tasks[idx])} tasks x {q0.shape[1]} starts ...")
        try:
            psol, seconds = peer_solve(peer, arm, tasks[idx], q0, progress=progress)
        except ImportError as exc:
            peers[name] = {"ms_per_task": None, "global_rate": None,
                           "reason": f"peer not installed ({exc}); pip install coin_jax[peers]"}
            continue
        peer_ref = jax.tree_util.tree_map(lambda x: np.asarray(x)[idx], reference)
        ok = reaches_reference(psol, peer_ref)
        peers[name] = {"ms_per_task": float(np.median(seconds) * 1e3),
                       "ms_per_task_mean": float(np.mean(seconds) * 1e3),
                       "global_rate": float(ok.mean()), "tasks": int(len(seconds)),
                       "starts_per_task": int(q0.shape[1]),
                       "iterations": {"median": float(np.median(psol.iterations)),
                                      "max": int(np.max(psol.iterations))},
                       "coin_global_rate_same_tasks": grade(sol, idx)}
    p4["peers"] = peers
    batch_us = p4["coin_us_per_task"][str(largest)]
    p4["speedup"] = {f"vs_{k}": (v["ms_per_task"] * 1e3 / batch_us
                                 if v["ms_per_task"] is not None else None)
                     for k, v in peers.items()}
    p4["speedup"]["basis"] = f"peer median ms/task over coin_jax us/task at batch {largest}"
    out["planar4"] = p4
    out["spatial11"] = _spatial11(config, log)
    return out


def _spatial11(config: BenchConfig, log) -> dict:
    """The 11-joint preset on the trefoil knot of Fig 7 (tracking's test trajectory)."""
    import jax

    from ..core.selection import reaches_reference
    from ..core.timing import time_call
    from ..spatial import (coin_solve, multistart_solve, spatial_presets, sphere_directions,
                           train, trefoil)
    directions = sphere_directions(*config.spatial_grid)
    log(f"spatial11: training {len(directions)} rays x {config.spatial_samples} samples x "
        f"{config.spatial_seeds} seeds ...")
    table = train(spatial_presets()["spatial11"], n_samples=config.spatial_samples,
                  n_seeds=config.spatial_seeds, directions=directions)
    targets = trefoil(config.spatial_tasks, table.centre, 1.4, 0.12)
    compile_s, run_s = time_call(lambda t: coin_solve(table, t), targets,
                                 repeats=config.repeats)
    sol = coin_solve(table, targets)
    graded = np.linspace(0, len(targets) - 1, config.spatial_reference_tasks).astype(int)
    reference = multistart_solve(table.arm, targets[graded], n_seeds=config.spatial_seeds,
                                 seed=1)
    ok = reaches_reference(jax.tree_util.tree_map(lambda x: np.asarray(x)[graded], sol), reference)
    return {"coin_us_per_task": run_s / len(targets) * 1e6, "global_rate": float(ok.mean()),
            "tasks": len(targets), "graded_tasks": len(graded), "compile_s": compile_s,
            "rays": len(table.directions),
            "reference": f"{config.spatial_seeds}-seed spatial multistart"}


def _fmt(x, spec):
    return "n/a" if x is None else format(x, spec)


def format_table(result: dict) -> str:
    """The bench's figures against the targets, as a Markdown table."""
    p4, tr = result["planar4"], result["training"]
    largest = p4["compile_batch"]
    rows = [("coin_jax, batch " + k, _fmt(v, ".3f") + " us/task", "<= 1 us (100k)"
             if k == "100000" else "") for k, v in p4["coin_us_per_task"].items()]
    rows += [
        (f"coin_jax, circle targets, batch {largest}",
         _fmt(p4["coin_us_per_task_circle"][str(largest)], ".3f") + " us/task", ""),
        ("one jitted task", _fmt(p4["single_task_us"], ".1f") + " us", "<= 50 us"),
        ("one task through coin_solve (not jitted)", _fmt(p4["single_task_api_us"], ".1f") + " us",
         ""),
        (f"compile, batch {largest}", _fmt(p4["compile_s"], ".2f") + " s", "<= 3 s"),
        (f"training {tr['samples']} x {tr['seeds']}, one axis",
         _fmt(tr["seconds"], ".2f") + " s", "<= 10 s"),
        ("coin_jax iterations median / max", f"{p4['iterations']['median']:g} / "
         f"{p4['iterations']['max']}", ""),
        ("coin_jax global rate (circle / random)", f"{_fmt(p4['global_rate'], '.3f')} ("
         f"{_fmt(p4['global_rate_by_set']['circle'], '.3f')} / "
         f"{_fmt(p4['global_rate_by_set']['random'], '.3f')})", ""),
    ]
    for name, v in p4["peers"].items():
        speed = p4["speedup"][f"vs_{name}"]
        goal = {"slsqp_warm": ">= 1,000x", "slsqp_multistart100": ">= 100,000x"}.get(name, "")
        coin_rate = _fmt(v.get("coin_global_rate_same_tasks"), ".3f")
        rows.append((f"{name} ({v.get('starts_per_task', '?')} starts/task)",
                     f"{_fmt(v['ms_per_task'], '.2f')} ms/task, rate "
                     f"{_fmt(v['global_rate'], '.3f')} (coin {coin_rate}), "
                     f"speed-up {_fmt(speed, ',.0f')}x", goal))
    sp = result["spatial11"]
    rows.append(("spatial 11-joint, trefoil batch", f"{sp['coin_us_per_task']:.1f} us/task, rate "
                 f"{sp['global_rate']:.3f} ({sp['graded_tasks']} graded)", "<= 20 us"))
    width = max(len(r[0]) for r in rows)
    lines = [f"| {'figure':<{width}} | value | target |", f"|{'-' * (width + 2)}|---|---|"]
    lines += [f"| {a:<{width}} | {b} | {c} |" for a, b, c in rows]
    return "\n".join(lines)


def add_parser(subparsers) -> None:
    """Register `coin-jax bench [--quick] [--json OUT.json]` on the CLI's subparsers."""
    b = subparsers.add_parser("bench", help="benchmark against the peers and the speed targets")
    b.add_argument("--quick", action="store_true",
                   help="smaller batches and fewer peer tasks (a smoke test, ~1 min)")
    b.add_argument("--json", metavar="OUT.json", help="write every figure to this file")
    b.add_argument("--devices", help="shard the batched solves over JAX devices: all, local, "
                                     "a count, or ids like 0,2, (default: one device)")
    b.set_defaults(func=run)


def run(args) -> None:
    from .options import check_output_file
    if args.json:
        check_output_file(args.json)
    devices = None
    if args.devices is not None:
        from ..planar.sharding import resolve_devices
        devices = resolve_devices(args.devices)
    result = run_bench(QUICK if args.quick else FULL, devices=devices)
    if args.json:
        from ..core.files import atomic_write
        atomic_write(args.json, (json.dumps(result, indent=2) + "\n").encode())
    print(format_table(result))
