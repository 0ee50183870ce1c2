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

    python bench/kernel_profile.py --kind planar --table T.npz --targets 100000 --compile

`--compile` profiles the program's compilation instead of its run: XLA:CPU's own timers
(its verbose log, switched on for this process and kept off the terminal) give the HLO
passes' time and every kernel's LLVM compile time, attributed to source lines as above. The
LLVM times are CPU time on XLA's compile threads (they overlap); kernels emitted another way
(YNNPACK, LAPACK calls) have none.
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import os
import re
import sys
import tempfile
import time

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
            opcode = re.search(r" = [^=]*? ([a-z][\w-]*)\(", line)
            out[m.group(1)] = innermost(int(frame.group(1))) if frame else \
                f"(no metadata: {opcode.group(1) if opcode else '?'}, made by XLA)"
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


LLVM_MODULE = re.compile(r"Compiled LLVM module: (\S+) time: ([\d.]+) (us|ms|s) ")
HLO_PASSES = re.compile(r"Running HLO passes on \[(\S+)\] for CPU time: ([\d.]+) (us|ms|s) ")
UNIT_MS = {"us": 1e-3, "ms": 1.0, "s": 1e3}


def kernel_of_module(module: str) -> str:
    """The compiled instruction an LLVM module was emitted for:
    __compute_module_<name>[_elemental]_kernel_module (or __compute_module_<name>) -> <name>
    (a small dot is emitted elementally)."""
    while module.startswith("__compute_module_"):
        module = module[len("__compute_module_"):]
    return module.removesuffix("_kernel_module").removesuffix("_elemental")


def compile_profile(jitted, args, by: str, top: int, xla_log):
    """Compile jitted(*args) and print its HLO passes' time and its kernels' LLVM time per
    source, from XLA:CPU's log: `xla_log`, the file that fd 2 (the C++ log) goes to."""
    lowered = jitted.lower(*args)
    xla_log.seek(0, os.SEEK_END)
    begin = xla_log.tell()
    start = time.perf_counter()
    compiled = lowered.compile()
    wall = time.perf_counter() - start
    xla_log.seek(begin)
    text = xla_log.read()
    sources, _ = source_of_instructions(compiled.as_text(), by)
    passes = [float(m.group(2)) * UNIT_MS[m.group(3)] for m in HLO_PASSES.finditer(text)]
    modules = [(kernel_of_module(m.group(1)), float(m.group(2)) * UNIT_MS[m.group(3)])
               for m in LLVM_MODULE.finditer(text)]
    if not modules:
        raise SystemExit("no LLVM module timings in XLA's log (a compile-cache hit, or a "
                         "jaxlib without XLA:CPU's verbose timers?)")
    time_ms, count = collections.Counter(), collections.Counter()
    for kernel, ms in modules:
        where = sources.get(kernel, "(not in the compiled program's text)")
        time_ms[where] += ms
        count[where] += 1
    print(f"compile: {wall:.2f} s wall; HLO passes {sum(passes) / 1e3:.2f} s; "
          f"{len(modules)} kernels compiled by LLVM, {sum(time_ms.values()) / 1e3:.2f} s of "
          f"CPU on XLA's compile threads")
    print(f"{'LLVM ms':>9} {'kernels':>8}  source")
    for where, ms in time_ms.most_common(top):
        print(f"{ms:9.1f} {count[where]:8d}  {where}")


def capture_xla_log():
    """Switch XLA's verbose timers on (read when jax loads) and send fd 2, where XLA's C++
    log goes, to a temporary file; Python's stderr keeps the terminal. Returns the file."""
    os.environ["TF_CPP_MIN_LOG_LEVEL"] = "0"
    os.environ["TF_CPP_VMODULE"] = "ir_compiler=1,cpu_compiler=1"
    xla_log = tempfile.TemporaryFile(mode="w+")
    sys.stderr.flush()
    terminal = os.dup(2)
    os.dup2(xla_log.fileno(), 2)
    sys.stderr = os.fdopen(terminal, "w", buffering=1)
    return xla_log


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--kind", choices=("spatial", "planar"), default="spatial")
    parser.add_argument("--table", help="a saved table (default: train a small one)")
    parser.add_argument("--targets", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--by", choices=("line", "function"), default="line")
    parser.add_argument("--top", type=int, default=30)
    parser.add_argument("--compile", action="store_true",
                        help="profile the compilation instead of the run")
    args = parser.parse_args(argv)
    xla_log = capture_xla_log() if args.compile else None  # before jax loads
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
        data, n_cand, over, axis, floor = coin_arguments(table, "coin", 2, None, None, None)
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
    if args.compile:
        log(f"{args.kind}, {args.targets} target(s): compiling ...")
        compile_profile(jitted, (np.asarray(targets),), args.by, args.top, xla_log)
        return
    log(f"{args.kind}, {args.targets} target(s), {args.repeats} traced calls ...")
    profile(jitted, (np.asarray(targets),), args.repeats, args.by, args.top)


if __name__ == "__main__":
    main()
