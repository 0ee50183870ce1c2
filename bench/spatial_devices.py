"""Spatial COIN on every core: `spatial.coin_solve_sharded` over N host CPU devices against
`spatial.coin_solve` on one, per task at each batch size, with the answers compared.

XLA_FLAGS=--xla_force_host_platform_device_count=N must be set before JAX starts, so each
device count runs in a process of its own (this script again, with --child): N devices
(sharded and single-device `coin_solve` in that process) and 1 device (a plain process, as
users run it). Targets as bench/spatial_newton.py. Timings: the min and median of
--repeats calls after a compiling one; CPU/wall of the sharded calls shows whether the
devices ran side by side.

    python bench/spatial_devices.py [--devices 2] [--table T.npz | --train-samples N
        --train-seeds N] [--targets 2000,10000] [--repeats 3] [--json OUT]

(without --table, spatial11 trained with the library's defaults or the given sizes)
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from spatial_newton import log, print_json


def timed(fn, repeats):
    """(result, first-call s, [wall s], [cpu / wall]) of fn() over 1 + repeats calls."""
    start = time.perf_counter()
    result = fn()
    first = time.perf_counter() - start
    walls, cpu_per_wall = [], []
    for _ in range(repeats):
        start, cpu = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - start)
        cpu_per_wall.append((time.process_time() - cpu) / walls[-1])
    return result, first, walls, cpu_per_wall


def child(args):
    """One process: N devices (sharded and single) or 1 (single); JSON on stdout."""
    import jax
    jax.config.update("jax_enable_x64", True)
    from spatial_newton import random_targets
    from coin_jax import spatial
    table = spatial.SpatialTable.load(args.table)
    devices = len(jax.devices())
    out = {"devices": devices, "load_at_start": os.getloadavg()[0]}
    solvers = {"single": spatial.coin_solve}
    if devices > 1:
        solvers["sharded"] = spatial.coin_solve_sharded
    for count in args.targets:
        targets = random_targets(table, count, seed=1)
        for name, solve in solvers.items():
            sol, first, walls, cpu = timed(lambda: solve(table, targets), args.repeats)
            out[f"{name}_{count}"] = {
                "us_per_task_min": min(walls) / count * 1e6,
                "us_per_task_median": float(np.median(walls)) / count * 1e6,
                "first_call_s": first, "cpu_per_wall": float(np.median(cpu)),
                "status": np.asarray(sol.status).tolist(), "load": os.getloadavg()[0]}
            log(f"  {devices} device(s), {name}, {count} targets: "
                f"{out[f'{name}_{count}']['us_per_task_min']:.0f} us/task (min), "
                f"CPU/wall {np.median(cpu):.2f}")
            out[f"{name}_{count}_q"] = np.asarray(sol.q).tolist()
    print(json.dumps(out))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--devices", type=int, default=2)
    parser.add_argument("--table", help="a saved spatial table (default: train spatial11)")
    parser.add_argument("--train-samples", type=int, help="default: the library's")
    parser.add_argument("--train-seeds", type=int, help="default: the library's")
    parser.add_argument("--targets", default="2000,10000",
                        type=lambda s: [int(x) for x in s.split(",") if x])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--json")
    args = parser.parse_args(argv)
    if args.child:
        return child(args)
    if args.devices < 2:
        parser.error("--devices: expected at least 2")
    table = args.table
    if table is None:
        import jax
        jax.config.update("jax_enable_x64", True)
        from coin_jax import spatial
        from coin_jax.spatial.training import training_defaults
        chain = spatial.spatial_presets()["spatial11"]
        samples, seeds = training_defaults(chain)
        samples, seeds = args.train_samples or samples, args.train_seeds or seeds
        log(f"training spatial11 ({samples} radii x {seeds} seeds) ...")
        table = os.path.join(tempfile.mkdtemp(prefix="spatial_devices_"), "spatial11.npz")
        spatial.train(chain, n_samples=samples, n_seeds=seeds).save(table)
    runs = {}
    for devices in (1, args.devices):
        flags = os.environ.get("XLA_FLAGS", "")
        if devices > 1:
            flags = f"{flags} --xla_force_host_platform_device_count={devices}".strip()
        cmd = [sys.executable, os.path.abspath(__file__), "--child", "--table", table,
               "--targets", ",".join(map(str, args.targets)), "--repeats", str(args.repeats)]
        run = subprocess.run(cmd, env=dict(os.environ, XLA_FLAGS=flags), check=True,
                             stdout=subprocess.PIPE, text=True)
        runs[devices] = json.loads(run.stdout)
    one, many = runs[1], runs[args.devices]
    result = {"devices": args.devices, "table": table, "rows": {}}
    for count in args.targets:
        key = f"sharded_{count}"
        same = many[key]["status"] == one[f"single_{count}"]["status"]
        gap = float(np.max(np.abs(np.subtract(many[f"{key}_q"], one[f"single_{count}_q"]))))
        result["rows"][str(count)] = {
            "one_device_us": one[f"single_{count}"]["us_per_task_min"],
            "sharded_us": many[key]["us_per_task_min"],
            "single_in_sharded_process_us": many[f"single_{count}"]["us_per_task_min"],
            "sharded_cpu_per_wall": many[key]["cpu_per_wall"],
            "speedup": one[f"single_{count}"]["us_per_task_min"] / many[key]["us_per_task_min"],
            "same_statuses": same, "max_q_gap": gap,
            "sharded_first_call_s": many[key]["first_call_s"],
            "load": [one[f"single_{count}"]["load"], many[key]["load"]]}
    print_json(result, args.json)


if __name__ == "__main__":
    main()
