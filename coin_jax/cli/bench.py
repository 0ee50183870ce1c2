"""`coin-jax bench`: coin_jax against its peers on the same tasks, and the speed targets.

Tasks (planar4 preset): the graded tasks are targets on the R = 1.4 m circle, beta in
[-20, 70] deg (the paper's case study), and random reachable targets, uniform over the
annulus; the batch is 100,000 random reachable targets. The global reference is a multistart
(`multistart.multistart_solve`, seed 1; the table is trained on seed 0); every answer is
graded by `reaches_reference`, the timed batch on a uniform sample of its own tasks.

Two comparisons, each on the same tasks and with medians on both sides:
  latency: one task per call, on one process: coin_jax's jitted `coin_solve` (the warm start
      counted in) and through the Python API, each also in a fresh process with JAX's
      synchronous CPU dispatch (what a control loop solving one target per call may set),
      against scipy SLSQP and IPOPT from the same warm starts (`peers.py`), and SLSQP from
      100 random starts.
  throughput: tasks per second on the machine's cores: coin_jax solves the graded tasks as
      one batch (and the 100,000-target batch), the peers run in a pool of worker processes
      (`peers.PeerPool`, one per core).
Timings are medians of repeated calls after a warm-up (compile apart); the machine's load is
recorded with them. float32 (`core.precision.float32_options`, x64 off) is timed and graded too.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

BATCH_KEYS = (1, 100, 10_000, 100_000)
CIRCLE_RADIUS = 1.4
FLOAT32_ETA_RTOL = 10.0  # x FLOAT32_TOL x moment scale: a float32 answer at float64's minimum


@dataclasses.dataclass(frozen=True)
class BenchConfig:
    """Sizes of one bench run; FULL the published figures', QUICK the CI smoke test's."""

    train_samples: int | None = None  # the default table (None: `train`'s defaults)
    train_seeds: int | None = None
    batches: tuple = BATCH_KEYS    # coin_jax batch sizes to time (others are reported null)
    batch_graded: int = 2000       # tasks of the largest timed batch graded against the reference
    circle_tasks: int = 181        # graded tasks on the circle
    random_tasks: int = 200        # graded tasks at random reachable targets
    multistart_tasks: int = 40     # of those, the ones given to the 100-start SLSQP
    multistart_starts: int = 100
    reference_seeds: int = 2048    # seeds of the global reference
    repeats: int = 5               # timed repeats after the warm-up
    compile_repeats: int = 3       # first calls of the largest batch (compile figure: median)
    latency_repeats: int = 5       # repeats of every graded task's one-task call
    processes: int | None = None   # peer pool (None: one per core)
    float32_batch: int = 100_000   # float32: the batch timed
    spatial_samples: int = 32      # spatial11: training samples along each ray
    spatial_seeds: int = 32        # ... and multistart seeds per sample / reference target
    spatial_grid: tuple = (5, 8)   # ... training rays: sphere_directions(*grid), the default
    spatial_tasks: int = 500       # spatial11: trefoil waypoints timed as one batch
    spatial_reference_tasks: int = 20  # ... of which graded against the multistart


FULL = BenchConfig()
QUICK = BenchConfig(train_samples=64, train_seeds=64, batches=(1, 100, 10_000), batch_graded=100,
                    circle_tasks=19, random_tasks=12, multistart_tasks=2, multistart_starts=100,
                    reference_seeds=512, repeats=3, compile_repeats=1, latency_repeats=3,
                    float32_batch=10_000,
                    spatial_samples=12, spatial_seeds=16, spatial_grid=(3, 4), spatial_tasks=50,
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
            "load_average_1min": _load()}


def _load():
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else None


def versions() -> dict:
    from importlib import metadata
    out = {"python": platform.python_version()}
    for name in ("coin_jax", "jax", "jaxlib", "numpy", "scipy", "casadi"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def _per_task_latency(fn, tasks, repeats):
    """Median over every task and repeat of one call on that task alone (seconds)."""
    import jax
    jax.block_until_ready(fn(tasks[:1]))  # compile apart
    times = []
    for i in range(len(tasks)):
        one = tasks[i:i + 1]
        for _ in range(repeats):
            start = time.perf_counter()
            jax.block_until_ready(fn(one))
            times.append(time.perf_counter() - start)
    return statistics.median(times)


_SYNC_LATENCY = """
import sys
import jax
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_cpu_enable_async_dispatch", False)  # before the backend starts
import numpy as np
from coin_jax.cli.bench import _per_task_latency
from coin_jax.planar import TrainingTable, coin_solve
table = TrainingTable.load(sys.argv[1])
tasks, repeats = np.load(sys.argv[2]), int(sys.argv[3])
jitted = jax.jit(lambda t: coin_solve(table, t))
print(_per_task_latency(jitted, tasks, repeats),
      _per_task_latency(lambda t: coin_solve(table, t), tasks, repeats))
"""


def _sync_latency(table, tasks, repeats) -> tuple[float, float]:
    """`_per_task_latency` of the jitted `coin_solve` and of `coin_solve` itself in a fresh
    process whose JAX runs every CPU computation on the calling thread
    (jax_cpu_enable_async_dispatch off: a process-wide setting, read when the backend starts)
    (seconds, seconds)."""
    import coin_jax
    with tempfile.TemporaryDirectory() as tmp:
        table.save(Path(tmp) / "table.npz")
        np.save(Path(tmp) / "tasks.npy", tasks)
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(
            [str(Path(coin_jax.__file__).parents[1]), os.environ.get("PYTHONPATH", "")])}
        out = subprocess.run([sys.executable, "-c", _SYNC_LATENCY, str(Path(tmp) / "table.npz"),
                              str(Path(tmp) / "tasks.npy"), str(repeats)],
                             capture_output=True, text=True, env=env, check=False)
    if out.returncode:
        raise RuntimeError("the synchronous-dispatch latency process failed:\n"
                           + out.stderr[-2000:])
    jitted, api = out.stdout.split()[-2:]
    return float(jitted), float(api)


def _subset(sol, idx):
    import jax
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[idx], sol)


def run_bench(config: BenchConfig = FULL, progress: bool = True, devices=None) -> dict:
    """Every figure as a JSON-ready dict (see the module docstring).

    With `devices` (a list of JAX devices) the batched solves are sharded over them
    (`sharding.coin_solve_sharded`); the single-task latency stays on one device.
    """
    import jax

    from ..core.selection import reaches_reference
    from ..core.timing import time_call
    from ..planar import coin_solve, multistart_solve, preset, random_targets, train
    from ..planar.coin import candidate_starts

    log = (lambda msg: print(msg, file=sys.stderr, flush=True)) if progress else (lambda m: None)
    arm = preset("planar4")
    processes = config.processes or os.cpu_count() or 1
    out = {"date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
           "machine": machine_info(), "versions": versions(),
           "config": dataclasses.asdict(config), "load_average_1min": {"start": _load()}}
    sizes = {k: v for k, v in (("n_samples", config.train_samples),
                               ("n_seeds", config.train_seeds)) if v is not None}
    log(f"training the default table twice (the first call compiles) {sizes or ''} ...")
    start = time.perf_counter()
    train(arm, **sizes)
    first_train_s = time.perf_counter() - start
    start = time.perf_counter()
    table = train(arm, **sizes)
    out["training"] = {"rays": int(len(table.directions)), "samples": int(len(table.radii)),
                       "seeds": int(table.n_seeds), "seconds": time.perf_counter() - start,
                       "first_call_seconds": first_train_s}

    circle = circlecheck_targets(config.circle_tasks)
    rand = random_targets(arm, config.random_tasks)
    tasks = np.concatenate([circle, rand])
    sets = {"circle": slice(0, len(circle)), "random": slice(len(circle), len(tasks))}
    largest = max(config.batches)
    pool = random_targets(arm, largest, seed=2)
    graded_idx = np.sort(np.random.default_rng(4).choice(largest, min(config.batch_graded,
                                                                      largest), replace=False))
    log(f"multistart reference: {len(tasks)} + {len(graded_idx)} tasks x "
        f"{config.reference_seeds} seeds ...")
    reference = multistart_solve(arm, np.concatenate([tasks, pool[graded_idx]]),
                                 n_seeds=config.reference_seeds, seed=1, progress=progress)
    batch_reference = _subset(reference, slice(len(tasks), None))
    reference = _subset(reference, slice(0, len(tasks)))

    def grade(sol, idx=slice(None), ref=reference):
        ok = reaches_reference(_subset(sol, idx), _subset(ref, idx))
        return float(ok.mean()) if ok.size else None

    if devices is None:
        batch_solve = coin_solve
    else:
        import functools

        from ..planar.sharding import coin_solve_sharded
        batch_solve = functools.partial(coin_solve_sharded, devices=devices)

    p4 = {"tasks": {"circle": len(circle), "random": len(rand), "graded": len(tasks),
                    "batch": largest, "batch_graded": len(graded_idx),
                    "batch_targets": "random reachable (whole annulus)"},
          "reference": f"{config.reference_seeds}-seed multistart, seed 1",
          "devices": 1 if devices is None else len(devices)}
    sol = batch_solve(table, tasks)
    it = np.asarray(sol.iterations)
    starts, _, used = candidate_starts(table, tasks, with_used=True)
    used = np.asarray(used)
    p4["iterations"] = {"mean": float(it.mean()), "median": float(np.median(it)),
                        "max": int(it.max())}
    p4["starts_per_task"] = float(used.sum(1).mean())
    p4["global_rate"] = grade(sol)
    p4["global_rate_by_set"] = {k: grade(sol, s) for k, s in sets.items()}

    # ---- batches: the largest one is graded on a sample of its own tasks
    log("coin_jax: batches " + ", ".join(map(str, config.batches)) + " ...")
    p4["coin_us_per_task"], p4["coin_us_per_task_reason"], p4["first_call_s"] = {}, {}, {}
    for size in BATCH_KEYS:
        if size not in config.batches:
            p4["coin_us_per_task"][str(size)] = None
            p4["coin_us_per_task_reason"][str(size)] = "not measured in --quick"
            continue
        first, run_s = time_call(lambda t: batch_solve(table, t), pool[:size],
                                    repeats=config.repeats)
        p4["coin_us_per_task"][str(size)] = run_s / size * 1e6
        p4["first_call_s"][str(size)] = first
        log(f"  batch {size}: {run_s / size * 1e6:.3f} us/task")
    batch_sol = batch_solve(table, pool[:largest])  # the timed batch, graded
    status = np.asarray(batch_sol.status)
    p4["batch"] = {"size": largest, "tasks_per_s": 1e6 / p4["coin_us_per_task"][str(largest)],
                   "global_rate_graded_sample": float(reaches_reference(
                       _subset(batch_sol, graded_idx), batch_reference).mean()),
                   "converged_share": float(np.mean(status == 0)),
                   "statuses": {str(k): int(v) for k, v in
                                zip(*np.unique(status, return_counts=True))}}
    # compile apart: the first call at the largest batch minus a steady-state call; the median
    # of compile_repeats first calls (each after jax.clear_caches()): one drifts with the VM
    firsts = [p4["first_call_s"][str(largest)]]
    for _ in range(config.compile_repeats - 1):
        jax.clear_caches()
        start = time.perf_counter()
        jax.block_until_ready(batch_solve(table, pool[:largest]))
        firsts.append(time.perf_counter() - start)
    p4["compile_first_calls_s"] = firsts
    p4["compile_s"] = statistics.median(firsts) - \
        p4["coin_us_per_task"][str(largest)] * largest * 1e-6
    p4["compile_batch"] = largest
    circle_pool = circlecheck_targets(largest)
    p4["coin_us_per_task_circle"] = {str(largest): time_call(
        lambda t: batch_solve(table, t), circle_pool, repeats=config.repeats)[1] / largest * 1e6}

    # ---- latency: one task per call, every graded task
    log("coin_jax: one task per call ...")
    jitted = jax.jit(lambda t: coin_solve(table, t))  # a control loop's jitted step
    latency = {"coin_jax_jitted": _per_task_latency(jitted, tasks, config.latency_repeats),
               "coin_jax_api": _per_task_latency(lambda t: coin_solve(table, t), tasks,
                                                 config.latency_repeats)}
    p4["single_task_us"] = latency["coin_jax_jitted"] * 1e6
    p4["single_task_api_us"] = latency["coin_jax_api"] * 1e6
    sync_jitted, sync_api = _sync_latency(table, tasks, config.latency_repeats)
    p4["single_task_sync_dispatch_us"] = sync_jitted * 1e6
    p4["single_task_api_sync_dispatch_us"] = sync_api * 1e6
    p4["single_task_first_call_s"] = time_call(
        jax.jit(lambda t: coin_solve(table, t)), tasks[:1], repeats=1)[0]

    # ---- throughput of coin_jax on the graded tasks as one batch
    _, graded_s = time_call(lambda t: batch_solve(table, t), tasks, repeats=config.repeats)
    throughput = {"coin_jax": len(tasks) / graded_s}

    # ---- peers: from the same warm starts (the ones a task uses), or from random starts
    warm = np.where(used[..., None], np.asarray(starts), np.nan)
    ms_idx = np.concatenate([np.arange(len(circle))[:config.multistart_tasks // 2],
                             len(circle) + np.arange(len(rand))[:config.multistart_tasks -
                                                               config.multistart_tasks // 2]])
    rng = np.random.default_rng(3)
    random_starts = rng.uniform(-np.pi, np.pi, (len(ms_idx), config.multistart_starts, arm.n))
    peers = {}
    for name, peer, idx, q0 in (("slsqp_warm", "slsqp", np.arange(len(tasks)), warm),
                                ("ipopt_warm", "ipopt", np.arange(len(tasks)), warm),
                                ("slsqp_multistart100", "slsqp", ms_idx, random_starts)):
        log(f"{name}: {len(idx)} tasks x {q0.shape[1]} starts, one process then "
            f"{processes} ...")
        peers[name] = _peer_figures(peer, arm, tasks[idx], q0, _subset(reference, idx), processes,
                                    progress)
        if peers[name]["global_rate"] is None:
            continue
        peers[name]["coin_global_rate_same_tasks"] = grade(sol, idx)
        latency[name] = peers[name]["latency_ms"] * 1e-3
        throughput[name] = peers[name]["tasks_per_s"]
        if name == "slsqp_multistart100":  # coin_jax's throughput on these same tasks
            _, sub_s = time_call(lambda t: batch_solve(table, t), tasks[idx],
                                    repeats=config.repeats)
            throughput["coin_jax_multistart_tasks"] = len(idx) / sub_s
    p4["peers"] = peers
    p4["latency_us"] = {k: v * 1e6 for k, v in latency.items()}
    p4["throughput_tasks_per_s"] = throughput
    p4["processes"] = processes
    p4["speedup"] = {"basis": "same tasks, medians on both sides: latency = peer's median "
                              "one-task time / coin_jax's jitted one; throughput = coin_jax's "
                              f"tasks/s as one batch / the peer's in a pool of {processes}"}
    for name in peers:
        if name not in latency:
            p4["speedup"][f"latency_vs_{name}"] = p4["speedup"][f"throughput_vs_{name}"] = None
            continue
        p4["speedup"][f"latency_vs_{name}"] = latency[name] / latency["coin_jax_jitted"]
        own = throughput["coin_jax_multistart_tasks" if name == "slsqp_multistart100"
                         else "coin_jax"]
        p4["speedup"][f"throughput_vs_{name}"] = own / throughput[name]
    p4["float32"] = _float32(table, tasks, reference, pool[:config.float32_batch], config, log)
    out["planar4"] = p4
    out["spatial11"] = _spatial11(config, log, devices)
    out["load_average_1min"]["end"] = _load()
    return out


def _peer_figures(peer, arm, targets, starts, reference, processes, progress) -> dict:
    """A peer's latency (one process, median per task) and throughput (pool) on tasks."""
    from ..core.selection import reaches_reference
    from .peers import PeerPool, peer_solve
    try:
        psol, seconds = peer_solve(peer, arm, targets, starts, progress=progress)
        with PeerPool(peer, arm, processes) as pool:
            pool_sol, _, wall = pool.solve(targets, starts)
    except ImportError as exc:
        return {"latency_ms": None, "tasks_per_s": None, "global_rate": None,
                "reason": f"peer not installed ({exc}); pip install coin_jax[peers]"}
    ok = reaches_reference(psol, reference)
    return {"latency_ms": float(np.median(seconds) * 1e3),
            "latency_ms_mean": float(np.mean(seconds) * 1e3),
            "tasks_per_s": len(targets) / wall, "processes": processes,
            "global_rate": float(ok.mean()),
            "pool_global_rate": float(reaches_reference(pool_sol, reference).mean()),
            "tasks": int(len(targets)),
            "starts_per_task": float(np.mean(np.sum(np.all(np.isfinite(starts), -1), 1))),
            "iterations": {"median": float(np.median(psol.iterations)),
                           "max": int(np.max(psol.iterations))}}


def _float32(table, tasks, reference, pool, config, log) -> dict:
    """The default method in float32 (x64 off; table loaded as float32, `float32_options`):
    batch and one-task timings, and whether every graded task reaches float64's minimum
    within FLOAT32_ETA_RTOL x FLOAT32_TOL x moment scale."""
    import jax

    from ..core.precision import FLOAT32_TOL, float32_options
    from ..core.timing import time_call
    from ..planar import TrainingTable, coin_solve, moment_scale
    log(f"float32: batch {len(pool)}, one task ...")
    options = float32_options()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "table.npz"
        table.save(path)
        import warnings
        with jax.enable_x64(False), warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # float64 inputs truncated to float32
            table32 = TrainingTable.load(path)
            first, run_s = time_call(lambda t: coin_solve(table32, t, options=options),
                                        pool, repeats=config.repeats)
            jitted = jax.jit(lambda t: coin_solve(table32, t, options=options))
            one = _per_task_latency(jitted, tasks, config.latency_repeats)
            sol = _subset(coin_solve(table32, tasks, options=options), slice(None))
    tol = FLOAT32_ETA_RTOL * FLOAT32_TOL * float(moment_scale(table.arm))
    same = (sol.status == 0) & (np.abs(sol.eta.astype(float) - reference.eta) <= tol)
    return {"us_per_task": {str(len(pool)): run_s / len(pool) * 1e6},
            "compile_s": first - run_s, "single_task_us": one * 1e6,
            "converged_share": float(np.mean(sol.status == 0)),
            "global_rate": float(same.mean()), "eta_tol_kg_m": tol,
            "max_eta_error_kg_m": float(np.max(np.abs(sol.eta.astype(float) - reference.eta))),
            "iterations_mean": float(np.mean(sol.iterations)), "tol": options.tol}


def _spatial11(config: BenchConfig, log, devices=None) -> dict:
    """The 11-joint preset on the trefoil knot of Fig 7 (tracking's test trajectory), sharded
    over `devices` where given."""
    import functools

    import jax

    from ..core.selection import REFERENCE_TOL, reaches_reference
    from ..core.timing import time_call
    from ..spatial import (coin_solve, coin_solve_sharded, multistart_solve, spatial_presets,
                           sphere_directions, train, trefoil)
    from ..spatial.tracking import KEY_STRIDE, track
    solve = coin_solve if devices is None else functools.partial(coin_solve_sharded,
                                                                 devices=devices)
    directions = sphere_directions(*config.spatial_grid)
    log(f"spatial11: training {len(directions)} rays x {config.spatial_samples} samples x "
        f"{config.spatial_seeds} seeds ...")
    table = train(spatial_presets()["spatial11"], n_samples=config.spatial_samples,
                  n_seeds=config.spatial_seeds, directions=directions)
    targets = trefoil(config.spatial_tasks, table.centre, 1.4, 0.12)
    compile_s, run_s = time_call(lambda t: solve(table, t), targets, repeats=config.repeats)
    sol = solve(table, targets)
    graded = np.linspace(0, len(targets) - 1, config.spatial_reference_tasks).astype(int)
    reference = multistart_solve(table.arm, targets[graded], n_seeds=config.spatial_seeds,
                                 seed=1)
    ok = reaches_reference(jax.tree_util.tree_map(lambda x: np.asarray(x)[graded], sol), reference)
    # keyed tracking (one device): COIN at every KEY_STRIDE-th waypoint, Newton from the keys
    log(f"spatial11: keyed tracking, stride {KEY_STRIDE} ...")
    _, keyed_s = time_call(lambda t: track(table, t, "keyed").solution, targets,
                           repeats=config.repeats)
    keyed = track(table, targets, "keyed").solution
    keyed_ok = reaches_reference(jax.tree_util.tree_map(lambda x: x[graded], keyed), reference)
    return {"coin_us_per_task": run_s / len(targets) * 1e6, "global_rate": float(ok.mean()),
            "tasks": len(targets), "graded_tasks": len(graded), "compile_s": compile_s,
            "rays": len(table.directions), "devices": 1 if devices is None else len(devices),
            "reference": f"{config.spatial_seeds}-seed spatial multistart",
            "keyed": {"stride": KEY_STRIDE, "ms": keyed_s * 1e3,
                      "global_rate": float(keyed_ok.mean()),
                      "reaches_coin_share": float(np.mean(
                          (keyed.status == 0) & (keyed.eta <= np.asarray(sol.eta) + REFERENCE_TOL)))}}


def _fmt(x, spec):
    return "n/a" if x is None else format(x, spec)


def _met(value, limit, lower_is_better=True):
    if value is None:
        return "n/a"
    ok = value <= limit if lower_is_better else value >= limit
    return "yes" if ok else f"no ({value / limit:.1f}x)" if lower_is_better else "no"


def _first_calls(count: int) -> str:
    return "one first call" if count == 1 else f"median of {count} first calls"


def format_table(result: dict) -> str:
    """The bench's figures against the targets, as a Markdown table."""
    p4, tr = result["planar4"], result["training"]
    largest = p4["compile_batch"]
    thr, sp = p4["throughput_tasks_per_s"], p4["speedup"]
    us = p4["coin_us_per_task"]
    rows = [(f"coin_jax, batch {k}", _fmt(v, ".3f") + " us/task",
             "<= 1 us" if k == "100000" else "", _met(v, 1.0) if k == "100000" else "")
            for k, v in us.items()]
    rows += [
        ("JAX devices of the batched solves (planar and spatial)", f"{p4['devices']}", "", ""),
        (f"timed batch {largest}: graded sample, converged", f"{p4['batch']['global_rate_graded_sample']:.3f}"
         f" of {p4['tasks']['batch_graded']}, {p4['batch']['converged_share']:.4f}", "1.0", ""),
        (f"coin_jax, circle targets, batch {largest}",
         _fmt(p4["coin_us_per_task_circle"][str(largest)], ".3f") + " us/task", "", ""),
        ("one jitted task (median over the graded tasks)", _fmt(p4["single_task_us"], ".1f") + " us",
         "<= 50 us", _met(p4["single_task_us"], 50.0)),
        ("one jitted task, synchronous CPU dispatch (fresh process)",
         _fmt(p4.get("single_task_sync_dispatch_us"), ".1f") + " us", "", ""),
        ("one task through coin_solve", _fmt(p4["single_task_api_us"], ".1f") + " us", "<= 100 us",
         _met(p4["single_task_api_us"], 100.0)),
        ("one task through coin_solve, synchronous CPU dispatch (fresh process)",
         _fmt(p4.get("single_task_api_sync_dispatch_us"), ".1f") + " us", "", ""),
        (f"compile, batch {largest} ({_first_calls(len(p4['compile_first_calls_s']))})",
         _fmt(p4["compile_s"], ".2f") + " s", "<= 3 s",
         _met(p4["compile_s"], 3.0)),
        (f"training the default table ({tr['rays']} rays x {tr['samples']} x {tr['seeds']}), "
         "warm / first call", f"{tr['seconds']:.2f} / {tr['first_call_seconds']:.2f} s", "<= 10 s",
         _met(tr["seconds"], 10.0)),
        ("iterations mean / max; starts per task", f"{p4['iterations']['mean']:.2f} / "
         f"{p4['iterations']['max']}; {p4['starts_per_task']:.3f}", "", ""),
        ("global rate, graded tasks (circle / random)", f"{_fmt(p4['global_rate'], '.3f')} ("
         f"{_fmt(p4['global_rate_by_set']['circle'], '.3f')} / "
         f"{_fmt(p4['global_rate_by_set']['random'], '.3f')})", "1.0", ""),
    ]
    for name, v in p4["peers"].items():
        rows.append((f"{name} ({_fmt(v.get('starts_per_task'), '.2f')} starts/task), rate "
                     f"{_fmt(v['global_rate'], '.3f')}",
                     f"latency {_fmt(v['latency_ms'], '.2f')} ms ({_fmt(sp.get('latency_vs_' + name), ',.0f')}x"
                     f" coin_jax's); {_fmt(v['tasks_per_s'], ',.0f')} tasks/s in {p4['processes']} "
                     f"processes ({_fmt(sp.get('throughput_vs_' + name), ',.0f')}x)", "", ""))
    rows.append((f"coin_jax throughput, graded tasks / batch {largest}",
                 f"{thr['coin_jax']:,.0f} / {p4['batch']['tasks_per_s']:,.0f} tasks/s", "", ""))
    f32 = p4["float32"]
    (size, f32_us), = f32["us_per_task"].items()
    rows.append((f"float32: batch {size}, one jitted task, compile", f"{f32_us:.3f} us/task, "
                 f"{f32['single_task_us']:.1f} us, {f32['compile_s']:.2f} s; rate "
                 f"{f32['global_rate']:.3f}", "", ""))
    sp11 = result["spatial11"]
    rows.append(("spatial 11-joint, trefoil batch", f"{sp11['coin_us_per_task']:.1f} us/task, rate "
                 f"{sp11['global_rate']:.3f} ({sp11['graded_tasks']} graded)", "<= 20 us",
                 _met(sp11["coin_us_per_task"], 20.0)))
    keyed = sp11["keyed"]
    rows.append((f"spatial 11-joint, trefoil tracked, keyed (stride {keyed['stride']})",
                 f"{keyed['ms']:.1f} ms for {sp11['tasks']} waypoints, rate "
                 f"{keyed['global_rate']:.3f}; coin's eta at {keyed['reaches_coin_share']:.3f}",
                 "<= 100 ms for 500", _met(keyed["ms"], 100.0) if sp11["tasks"] == 500
                 else "not graded (the target is for 500)"))
    load = result.get("load_average_1min", {})
    rows.append(("load average (1 min) at start / end", f"{_fmt(load.get('start'), '.2f')} / "
                 f"{_fmt(load.get('end'), '.2f')} on {result['machine']['cores']} cores", "", ""))
    width = max(len(r[0]) for r in rows)
    lines = [f"| {'figure':<{width}} | value | target | met? |", f"|{'-' * (width + 2)}|---|---|---|"]
    lines += [f"| {a:<{width}} | {b} | {c} | {d} |" for a, b, c, d in rows]
    return "\n".join(lines)


def add_parser(subparsers) -> None:
    """Register `coin-jax bench [--quick] [--json OUT.json]` on the CLI's subparsers."""
    b = subparsers.add_parser("bench", help="benchmark against the peers and the speed targets")
    b.add_argument("--quick", action="store_true",
                   help="smaller batches and fewer peer tasks (a smoke test, ~1 min)")
    b.add_argument("--json", metavar="OUT.json", help="write every figure to this file")
    b.add_argument("--devices", help="shard the batched solves over JAX devices: all, local, "
                                     "a count, or ids like 0,2, (default: one device; a CPU "
                                     "is one device unless XLA_FLAGS="
                                     "--xla_force_host_platform_device_count=N)")
    b.set_defaults(func=run, compile_cache=False)  # it times compiling


def run(args) -> None:
    from .options import check_output_file
    if args.json:
        check_output_file(args.json)
    devices = None
    if args.devices is not None:
        from ..core.sharding import resolve_devices
        devices = resolve_devices(args.devices)
    result = run_bench(QUICK if args.quick else FULL, devices=devices)
    if args.json:
        from ..core.files import atomic_write
        atomic_write(args.json, (json.dumps(result, indent=2) + "\n").encode())
    print(format_table(result))
