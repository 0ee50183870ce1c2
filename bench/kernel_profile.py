"""Where one jitted COIN call spends its time, kernel by kernel, attributed to coin_jax's
source lines.

    python bench/kernel_profile.py --kind spatial [--table T.npz] [--targets 1] [--repeats 20]
    python bench/kernel_profile.py --kind planar  [--table T.npz] [--targets 1] [--by function]

A small batch on XLA:CPU costs a fixed amount per executed kernel (a fusion, a dot, a LAPACK
call), whatever its flops (docs/benchmarks.md), so the figure that matters is how many kernels
a call runs and which source lines they come from. The call is the jitted program
`coin_solve` runs (spatial: `coin.coin_batch`; planar: the table's solver), traced `--repeats`
times with `jax.profiler` (a Perfetto trace); every kernel's events are matched to its
instruction in the compiled program, whose metadata names the Python frames that built it.
Printed: kernels executed per call, their total time per call, and the top source lines (or
functions, `--by function`) with their kernels per call and time; while loops and
conditionals are containers, counted apart (their time is their kernels'). Times under the
profiler are inflated (several times over for one target); the counts are exact. Without
--table, a small table is trained first (a minute). Progress on stderr.
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import re
import sys
import tempfile

SECTIONS = ("FileNames", "FunctionNames", "FileLocations", "StackFrames")


def log(*args):
    print(*args, file=sys.stderr, flush=True)


CONTAINERS = re.compile(r" (while|conditional|call)\(")  # their events span their kernels'


def source_of_instructions(hlo_text: str, by: str) -> tuple[dict, set]:
    """Compiled instruction name -> the innermost coin_jax frame that built it
    ("file.py:line function" or "file.py function"), from the HLO text's stack frames; and
    the names of the container instructions (while loops, conditionals, calls)."""
    tables = {name: {} for name in SECTIONS}
    section = None
    for line in hlo_text.splitlines():  # each table: its name, then rows "ID TEXT"
        row = re.match(r"(\d+) (.*)$", line)
        if line in SECTIONS:
            section = line
        elif section and row:
            tables[section][int(row.group(1))] = row.group(2).strip().strip('"')
        else:
            section = None
    locations = {}
    for key, text in tables["FileLocations"].items():
        m = re.search(r"file_name_id=(\d+) function_name_id=(\d+) line=(\d+)", text)
        locations[key] = (tables["FileNames"][int(m.group(1))],
                          tables["FunctionNames"][int(m.group(2))], int(m.group(3)))
    frames = {}
    for key, text in tables["StackFrames"].items():
        m = re.search(r"file_location_id=(\d+) parent_frame_id=(\d+)", text)
        frames[key] = (int(m.group(1)), int(m.group(2)))

    def innermost(frame):
        seen = set()
        while frame in frames and frame not in seen:
            seen.add(frame)
            location, parent = frames[frame]
            file, function, line = locations[location]
            if "coin_jax" in file:
                name = file.split("coin_jax/")[-1]
                return f"{name} {function}" if by == "function" else f"{name}:{line} {function}"
            frame = parent
        return "(no coin_jax frame)"

    out, containers = {}, set()
    for line in hlo_text.splitlines():
        m = re.match(r"\s*(?:ROOT )?%?([\w.\-]+) = ", line)
        frame = re.search(r"stack_frame_id=(\d+)", line)
        if m:
            out[m.group(1)] = innermost(int(frame.group(1))) if frame else \
                "(no metadata: copies, loop plumbing)"
            if CONTAINERS.search(line):
                containers.add(m.group(1))
    return out, containers


def profile(jitted, args, repeats: int, by: str, top: int):
    import jax
    jax.block_until_ready(jitted(*args))  # compile apart
    sources, containers = source_of_instructions(jitted.lower(*args).compile().as_text(), by)
    folder = tempfile.mkdtemp(prefix="kernel_profile_")
    jax.profiler.start_trace(folder, create_perfetto_trace=True)
    for _ in range(repeats):
        jax.block_until_ready(jitted(*args))
    jax.profiler.stop_trace()
    path = glob.glob(f"{folder}/**/*.trace.json.gz", recursive=True)[0]
    events = [e for e in json.load(gzip.open(path))["traceEvents"]
              if e.get("ph") == "X" and e["name"] in sources]
    time_us, count = collections.Counter(), collections.Counter()
    trips = sum(e["name"] in containers for e in events) / repeats
    for e in events:
        if e["name"] in containers:
            continue
        where = sources[e["name"]]
        time_us[where] += e["dur"] / repeats
        count[where] += 1 / repeats
    total = sum(time_us.values())
    print(f"kernels executed per call: {sum(count.values()):.0f}, their time per call: "
          f"{total:.0f} us (under the profiler); loop and conditional entries: {trips:.0f}")
    print(f"{'us/call':>9} {'kernels':>8}  source")
    for where, t in time_us.most_common(top):
        print(f"{t:9.1f} {count[where]:8.1f}  {where}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--kind", choices=("spatial", "planar"), default="spatial")
    parser.add_argument("--table", help="a saved table (default: train a small one)")
    parser.add_argument("--targets", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--by", choices=("line", "function"), default="line")
    parser.add_argument("--top", type=int, default=30)
    args = parser.parse_args(argv)
    import jax
    jax.config.update("jax_enable_x64", True)
    import numpy as np
    if args.kind == "spatial":
        from coin_jax import spatial
        from coin_jax.core.solution import SolverOptions
        from coin_jax.spatial.coin import coin_arguments, coin_batch
        if args.table:
            table = spatial.SpatialTable.load(args.table)
        else:
            log("training a small spatial11 table (16 radii x 32 seeds per ray) ...")
            table = spatial.train(spatial.spatial11(), n_samples=16, n_seeds=32)
        data, n_cand, over, axis, floor = coin_arguments(table, "coin", 2, None, True, None)
        targets = spatial.random_targets(table.arm, args.targets, seed=1)
        options = SolverOptions()
        jitted = jax.jit(lambda t: coin_batch(table.arm, data, table.centre, t, options, axis,
                                               n_cand, over, None, floor))
    else:
        from coin_jax import planar
        if args.table:
            table = planar.TrainingTable.load(args.table)
        else:
            log("training a small planar4 table (80 samples x 256 seeds per ray) ...")
            table = planar.train(planar.preset("planar4"), n_samples=80, n_seeds=256)
        targets = planar.random_targets(table.arm, args.targets, seed=1)
        jitted = jax.jit(lambda t: planar.coin_solve(table, t))
    log(f"{args.kind}, {args.targets} target(s), {args.repeats} traced calls ...")
    profile(jitted, (np.asarray(targets),), args.repeats, args.by, args.top)


if __name__ == "__main__":
    main()
