"""The CLI's compilation cache: wall time of CLI commands into an empty cache, then rerun.

    python bench/cli_cache.py [--targets 16] [--json OUT.json]

Each command runs in a fresh process twice with COIN_JAX_CACHE_DIR pointing at a new empty
folder (the first run compiles and stores, the rerun loads), and the two output files are
compared. Commands: training and solving spatial11 and planar4 with the defaults, and
`coin-jax demo --quick`. Progress on stderr, a table and optionally JSON on stdout.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def timed_run(argv, cache, cwd) -> float:
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env["COIN_JAX_CACHE_DIR"] = str(cache)
    start = time.perf_counter()
    run = subprocess.run([sys.executable, "-m", "coin_jax", *argv], cwd=cwd, env=env,
                         capture_output=True, text=True)
    if run.returncode:
        raise SystemExit(f"coin-jax {' '.join(argv)} failed:\n{run.stderr[-2000:]}")
    return time.perf_counter() - start


def write_targets(path, arm_name, count):
    """count random targets of the preset in the CLI's task format."""
    import jax
    jax.config.update("jax_enable_x64", True)
    from coin_jax import planar, spatial
    from coin_jax.cli.arms import resolve_arm
    from coin_jax.cli.tasks import TASK_COLUMNS, arm_kind
    arm = resolve_arm(arm_name)
    kind = arm_kind(arm)
    targets = {"planar": planar, "spatial": spatial}[kind].random_targets(arm, count, seed=5)
    np.savetxt(path, targets, delimiter=",", header=",".join(TASK_COLUMNS[kind]), comments="")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--targets", type=int, default=16)
    parser.add_argument("--json")
    args = parser.parse_args(argv)
    rows = {}
    with tempfile.TemporaryDirectory(prefix="cli_cache_") as tmp:
        tmp = Path(tmp)
        for arm in ("spatial11", "planar4"):
            write_targets(tmp / f"{arm}.csv", arm, args.targets)
        commands = {}
        for arm in ("spatial11", "planar4"):
            commands[f"train {arm}"] = (["train", "--arm", arm, "--out", f"{arm}_RUN.npz"],
                                        f"{arm}_RUN.npz")
            commands[f"solve {arm} ({args.targets} targets)"] = (
                ["solve", "--table", f"{arm}_1.npz", "--tasks", f"{arm}.csv", "--out",
                 f"{arm}_RUN.csv"], f"{arm}_RUN.csv")
        commands["demo --quick"] = (["demo", "--quick", "--out", "demo_RUN"], None)
        for name, (argv_, output) in commands.items():
            cache = tmp / f"cache_{len(rows)}"
            times = []
            for run in (1, 2):
                print(f"{name}, run {run} ...", file=sys.stderr, flush=True)
                times.append(timed_run([a.replace("RUN", str(run)) for a in argv_], cache, tmp))
            same = None if output is None else \
                (tmp / output.replace("RUN", "1")).read_bytes() == \
                (tmp / output.replace("RUN", "2")).read_bytes()
            rows[name] = {"first_s": times[0], "rerun_s": times[1], "same_output": same}
    print(f"{'command':<34}{'empty cache':>12}{'rerun':>9}  same output")
    for name, r in rows.items():
        print(f"{name:<34}{r['first_s']:>11.1f}s{r['rerun_s']:>8.1f}s  {r['same_output']}")
    result = {"rows": rows, "load": os.getloadavg(), "date": time.strftime("%Y-%m-%d %H:%M")}
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
