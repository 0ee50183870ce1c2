"""Spatial Newton cost: the dense step of the base commit against the structured null-space
step of coin_jax/spatial/newton.py per lane-iteration, the compacted batch
(`newton_solve_batch`) against one vmap over all lanes, the stages of one `coin_batch` call
(`stage_figures`), and `spatial.coin_solve` end to end.

Lanes: the COIN candidates of random targets (directions uniform on the sphere around the COIN
centre, radii uniform in volume over 32 %..93 % of the reach from the pitch joint, as
bench/spatial_global.py), `warm_starts` of a table of --train-samples radii x --train-seeds seeds on the default 22 rays
(16 x 32 by default: enough for the step's cost; the default table, 40 x 64, has 2.5x the
samples that the nearest-sample search reads), all starts of
`spatial.coin_solve`'s default (2 rays turned two ways, 2 nearest samples). One
`jax.vmap(newton_solve)` over all lanes
runs every lane until the slowest stops (docs/design.md, measured facts), so

    per lane-iteration = wall time / (lanes x loop trips),  trips = max iterations,
    useful share       = sum of iterations / (lanes x trips).

The old solver is `git show BASE:coin_jax/spatial/{newton,problem}.py` loaded as a module
(BASE: the last commit with the dense step). float32 runs in a child process with
jax_enable_x64 off, on the float64 table (saved and reloaded), with
`precision.float32_options`. Timings: the median (and min) of --repeats calls after the
compiling call; the machine is shared, so the load average is printed with every figure.

    python bench/spatial_newton.py [--robots spatial11,panda] [--targets 2000]
        [--e2e 2000,10000] [--repeats 5] [--no-float32] [--train-samples 16]
        [--train-seeds 32] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import types

import numpy as np

BASE = "dd4d383"  # the last commit with the dense spatial Newton step
BAND = (0.32, 0.93)
CHUNK_TARGETS = 2048  # one coin_solve call (spatial.coin.CHUNK) for the stage shares
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def log(*args):
    print(*args, file=sys.stderr, flush=True)


def print_json(result, path=None):
    """The results as JSON on stdout, and in `path` where given."""
    text = json.dumps(result, indent=1)
    print(text)
    if path:
        with open(path, "w") as fh:
            fh.write(text)


def old_solver(rev: str = BASE):
    """The base commit's spatial newton.py (with its problem.py) as a module."""
    import coin_jax.spatial  # noqa: F401  (the package the relative imports resolve in)
    mods = {}
    for name, path in (("_base_problem", "coin_jax/spatial/problem.py"),
                       ("_base_newton", "coin_jax/spatial/newton.py")):
        src = subprocess.check_output(["git", "-C", ROOT, "show", f"{rev}:{path}"], text=True)
        src = src.replace("from .problem import", "from ._base_problem import")
        full = "coin_jax.spatial." + name
        mod = types.ModuleType(full)
        mod.__package__ = "coin_jax.spatial"
        mod.__file__ = f"<{rev}:{path}>"
        sys.modules[full] = mod
        exec(compile(src, mod.__file__, "exec"), mod.__dict__)
        mods[name] = mod
    return mods["_base_newton"]


def chain_named(name):
    from coin_jax import spatial
    if name == "panda":
        return spatial.load_urdf(spatial.example_robot_urdf("panda", "panda.urdf"), tip="panda_hand_tcp")
    return spatial.spatial_presets()[name]


def random_targets(table, count, seed=0):
    rng = np.random.default_rng(seed)
    chain = table.arm
    reach = float(np.sum(np.linalg.norm(np.asarray(chain.origin_xyz)[2:], axis=-1))
                  + np.linalg.norm(np.asarray(chain.tip_xyz)))
    d = rng.normal(size=(count, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    lo, hi = BAND[0] * reach, BAND[1] * reach
    r = (lo ** 3 + rng.uniform(size=(count, 1)) * (hi ** 3 - lo ** 3)) ** (1 / 3)
    return table.centre + d * r


def timed(fn, args, repeats):
    import jax
    start = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    first = time.perf_counter() - start
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - start)
    return out, first, float(np.median(times)), float(np.min(times))


def lane_figures(table, targets, options, repeats, old):
    """Old and new vmapped newton_solve on the COIN lanes of `targets`."""
    import jax
    import jax.numpy as jnp
    from coin_jax import spatial
    chain = table.arm
    dtype = jnp.result_type(float)
    tg = jnp.asarray(targets, dtype)
    starts = jax.jit(jax.vmap(spatial.warm_starts, (None, None, None, 0)))
    q0, lam0 = starts(chain, table.device, jnp.asarray(table.centre, dtype), tg)
    t, c, n = q0.shape
    lanes = (jnp.repeat(tg, c, 0), q0.reshape(t * c, n), lam0.reshape(t * c, 3))
    out, sols = {"lanes": t * c, "candidates": c}, {}
    for name, newton in (("old", old.newton_solve), ("new", spatial.newton_solve)):
        f = jax.jit(jax.vmap(lambda a, b, d, nt=newton: nt(chain, a, b, d, options)))
        sol, first, med, best = timed(f, lanes, repeats)
        it = np.asarray(sol.iterations)
        trips = max(int(it.max()), 1)
        out[name] = {
            "compile_s": first - med, "run_s": med, "run_min_s": best,
            "us_per_lane_iteration": med / (t * c * trips) * 1e6,
            "us_per_lane_iteration_min": best / (t * c * trips) * 1e6,
            "iterations_mean": float(it.mean()), "iterations_max": int(it.max()),
            "useful_share": float(it.sum() / (t * c * trips)),
            "status_counts": np.bincount(np.asarray(sol.status), minlength=6).tolist(),
            "load": os.getloadavg()[0]}
        sols[name] = sol
        log(f"  {name}: {out[name]['us_per_lane_iteration']:.2f} us/lane-iteration "
            f"(min {out[name]['us_per_lane_iteration_min']:.2f}), iterations mean "
            f"{out[name]['iterations_mean']:.2f} max {out[name]['iterations_max']}, useful "
            f"{out[name]['useful_share']:.1%}, compile {out[name]['compile_s']:.1f} s, load "
            f"{out[name]['load']:.2f}")
    from coin_jax.spatial.newton import newton_solve_batch
    f = jax.jit(lambda a, b, d: newton_solve_batch(chain, a, b, d, options))
    sol, first, med, best = timed(f, lanes, repeats)
    useful = int(np.asarray(sol.iterations).sum())
    out["compacted"] = {"compile_s": first - med, "run_s": med, "run_min_s": best,
                        "us_per_useful_lane_iteration": med / useful * 1e6,
                        "vs_new_vmap": med / out["new"]["run_s"],
                        "same_status_as_vmap": float(np.mean(
                            np.asarray(sol.status) == np.asarray(sols["new"].status))),
                        "load": os.getloadavg()[0]}
    log(f"  compacted (newton_solve_batch): {med * 1e3:.0f} ms = "
        f"{out['compacted']['vs_new_vmap']:.2f} x the new vmap, "
        f"{out['compacted']['us_per_useful_lane_iteration']:.2f} us per useful lane-iteration, "
        f"same status {out['compacted']['same_status_as_vmap']:.1%}")
    a, b = sols["old"], sols["new"]
    sa, sb = np.asarray(a.status), np.asarray(b.status)
    both = (sa == 0) & (sb == 0)
    scale = float(spatial.moment_scale(chain)[0])
    out["agreement"] = {
        "same_status": float(np.mean(sa == sb)),
        "same_iterations": float(np.mean(np.asarray(a.iterations) == np.asarray(b.iterations))),
        "max_eta_diff_over_scale": float(np.max(np.abs(np.asarray(a.eta) - np.asarray(b.eta))[both],
                                                initial=0.0) / scale)}
    log(f"  agreement: {out['agreement']}")
    return out


def stage_figures(table, targets, options, repeats):
    """Where one `coin_batch` call of len(targets) targets goes, each stage jitted and timed
    alone, as coin_batch runs it: the warm starts (`coin.warm_starts` in blocks), the Newton
    loop's init, its first pass (`solve_batch` with the iteration cap at FIRST_PASS, less
    init and finish), the tail (the rest of the full solve), the final checks (`finish`) and
    the selection (`best_candidate`); us per target and share of the whole call."""
    import jax
    import jax.numpy as jnp
    from coin_jax import spatial
    from coin_jax.core.batching import map_blocks, solve_batch
    from coin_jax.core.selection import best_candidate
    from coin_jax.spatial import newton
    from coin_jax.spatial.coin import coin_batch
    chain, axis = table.arm, spatial.lateral_axis()
    data, centre = table.device, jnp.asarray(table.centre)
    tg = jnp.asarray(targets)
    kern = newton.kernel(chain, options, axis)
    warm = jax.jit(lambda t: map_blocks(lambda x: spatial.warm_starts(chain, data, centre, x, axis),
                                        (t,), newton.BLOCK))
    q0, lam0 = warm(tg)
    t, c, n = q0.shape
    lanes = (jnp.repeat(tg, c, 0), q0.reshape(t * c, n), lam0.reshape(t * c, 3))

    block = newton.lane_block(t * c)

    def solve(kernel):
        return jax.jit(lambda *a: solve_batch(kernel, *a, newton.FIRST_PASS, block=block,
                                              tail_step=newton.TAIL_STEP))
    init = jax.jit(lambda *a: map_blocks(kern.init, a, block))
    state = init(*lanes)
    finish = jax.jit(lambda *a: map_blocks(kern.finish, a, block))
    flat = solve(kern)(*lanes)
    select = jax.jit(lambda s: best_candidate(jax.tree_util.tree_map(
        lambda x: x.reshape(t, c, *x.shape[1:]), s)))
    cost = {name: timed(fn, args, repeats)[2] for name, fn, args in (
        ("whole", lambda x: coin_batch(chain, data, centre, x, options, axis), (tg,)),
        ("warm_starts", warm, (tg,)), ("init", init, lanes),
        ("first_pass_solve", solve(kern._replace(max_iter=newton.FIRST_PASS)), lanes),
        ("full_solve", solve(kern), lanes), ("finish", finish, (*lanes, state)),
        ("selection", select, (flat,)))}
    stages = {"warm_starts": cost["warm_starts"], "init": cost["init"],
              "first_pass": cost["first_pass_solve"] - cost["init"] - cost["finish"],
              "tail": cost["full_solve"] - cost["first_pass_solve"],
              "finish": cost["finish"], "selection": cost["selection"]}
    out = {name: {"us_per_task": v / t * 1e6, "share": v / cost["whole"]}
           for name, v in stages.items()}
    out["whole_us_per_task"] = cost["whole"] / t * 1e6
    out["load"] = os.getloadavg()[0]
    log(f"  stages of one coin_batch call ({t} targets, {c} lanes each, "
        f"{out['whole_us_per_task']:.0f} us/task, load {out['load']:.2f}): " + ", ".join(
            f"{k} {v['us_per_task']:.0f} us ({v['share']:.0%})" for k, v in out.items()
            if isinstance(v, dict)))
    return out


def e2e_figures(table, counts, options, repeats):
    """`spatial.coin_solve` per task at each batch size and for one task, and the share of its
    warm starts (`warm_starts` of every target, in blocks as coin_batch runs them, timed
    alone); the rest is Newton (compacted, `newton.solve_candidates`) and the selection."""
    import jax
    import jax.numpy as jnp
    from coin_jax import spatial
    from coin_jax.core.batching import map_blocks
    from coin_jax.spatial.coin import CHUNK
    from coin_jax.spatial.newton import BLOCK
    axis = spatial.lateral_axis()
    starts = jax.jit(lambda chain, data, centre, t, axis: map_blocks(
        lambda x: spatial.warm_starts(chain, data, centre, x, axis), (t,), BLOCK))
    rows = {}
    for count in list(counts) + [1]:
        targets = random_targets(table, count, seed=1)
        reps = repeats if count > 1 else 5 * repeats
        sol, first, med, best = timed(
            lambda t: spatial.coin_solve(table, t, options=options), (targets,), reps)
        few = targets[:CHUNK]  # one call of coin_solve's size (docs/design.md, pitfalls)
        _, _, warm, _ = timed(starts, (table.arm, table.device, jnp.asarray(table.centre),
                                       jnp.asarray(few), axis), reps)
        warm *= count / len(few)
        it = np.asarray(sol.iterations)
        row = rows[str(count)] = {
            "us_per_task": med / count * 1e6, "us_per_task_min": best / count * 1e6,
            "warm_start_share": warm / med, "compile_s": first - med,
            "converged": float(np.mean(np.asarray(sol.status) == 0)),
            "iterations_mean": float(it.mean()), "iterations_max": int(it.max()),
            "load": os.getloadavg()[0]}
        log(f"  e2e {count:>6} targets: {row['us_per_task']:.1f} us/task (min "
            f"{row['us_per_task_min']:.1f}), warm starts {row['warm_start_share']:.0%}, winner "
            f"iterations mean {it.mean():.2f} max {it.max()}, converged {row['converged']:.1%}, "
            f"load {row['load']:.2f}")
    return rows


def run_float(args, table_paths):
    """Everything for one precision (this process's jax_enable_x64)."""
    import jax.numpy as jnp
    from coin_jax import spatial
    from coin_jax.core.precision import options_for_dtype
    dtype = jnp.result_type(float)
    options = options_for_dtype(dtype)
    old = old_solver()
    result = {}
    for name in args.robots:
        table = spatial.SpatialTable.load(table_paths[name])
        log(f"{name} ({dtype}), {args.targets} targets:")
        targets = random_targets(table, args.targets)
        result[name] = {"lanes": lane_figures(table, targets, options, args.repeats, old),
                        "stages": stage_figures(table, targets[:CHUNK_TARGETS], options,
                                                args.repeats)}
        if args.e2e:
            result[name]["e2e"] = e2e_figures(table, args.e2e, options, args.repeats)
    return result


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--robots", default="spatial11,panda",
                        type=lambda s: [x for x in s.split(",") if x])
    parser.add_argument("--targets", type=int, default=2000)
    parser.add_argument("--e2e", default="2000,10000",
                        type=lambda s: [int(x) for x in s.split(",") if x])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--no-float32", action="store_true")
    parser.add_argument("--train-samples", type=int, default=16,
                        help="radii per ray of the table (the default table: 40)")
    parser.add_argument("--train-seeds", type=int, default=32,
                        help="multistart seeds per sample (the default table: 64)")
    parser.add_argument("--tables", help="directory of saved tables (child process)")
    parser.add_argument("--json")
    args = parser.parse_args(argv)
    import jax
    child = args.tables is not None
    if not child:
        jax.config.update("jax_enable_x64", True)
    from coin_jax import spatial
    tmp = args.tables or tempfile.mkdtemp(prefix="spatial_newton_")
    paths = {name: os.path.join(tmp, f"{name}.npz") for name in args.robots}
    result = {"uptime_load_at_start": os.getloadavg()}
    if not child:
        for name in args.robots:
            chain = chain_named(name)
            start = time.perf_counter()
            table = spatial.train(chain, n_samples=args.train_samples, n_seeds=args.train_seeds)
            result[f"train_{name}_s"] = time.perf_counter() - start
            log(f"trained {name}: {args.train_samples} radii x {args.train_seeds} seeds x "
                f"{len(table.directions)} rays in {result[f'train_{name}_s']:.1f} s")
            table.save(paths[name])
    result["float64" if not child else "float32"] = run_float(args, paths)
    if not child and not args.no_float32:
        env = dict(os.environ, JAX_ENABLE_X64="0")
        cmd = [sys.executable, os.path.abspath(__file__), "--robots", ",".join(args.robots),
               "--targets", str(args.targets), "--e2e", ",".join(map(str, args.e2e)),
               "--repeats", str(args.repeats), "--tables", tmp]
        child_out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True)
        sys.stderr.write(child_out.stderr)
        result["float32"] = json.loads(child_out.stdout)["float32"]
    print_json(result, args.json)


if __name__ == "__main__":
    main()
