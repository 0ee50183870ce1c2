"""Real robots from URDF (example-robot-data): training, global rate and cost per arm.

Per arm: the table `coin-jax train --arm ROBOT.urdf --tip LINK` trains with default options
(timed), then `--targets` random reachable targets (tips of uniform random postures within the
joint limits) are solved by `solve_with_fallback` with default options (what `coin-jax solve`
runs) and graded against an independent `--seeds` multistart (another seed than training's,
`reaches_reference`, 1e-6 kg m). That reference is itself checked on `--check-targets` of them
against scipy SLSQP with the limits as bounds from `--check-starts` random starts each.
`--neighbours 2,4,8` also grades `coin_solve` with each count of nearest-sample starts (an
atlas table's lanes per target; a ray table adds them to its rays' starts) on the same
targets and reference, with its cost. Figures only, no assertions; progress on stderr,
results as JSON on stdout (and --json OUT).

    python bench/urdf_arms.py [--arms panda,tiago,xarm7] [--targets 1000] [--seeds 512]
        [--neighbours 2,4,8]
"""

import argparse
import contextlib
import io
import json
import os
import shutil
import sys
import tempfile
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from scipy.optimize import minimize  # noqa: E402

from coin_jax import SolvePath, Status, reaches_reference, spatial, time_call  # noqa: E402
from coin_jax.cli import main as cli  # noqa: E402
from coin_jax.cli.peers import SLSQP_FTOL  # noqa: E402
from coin_jax.spatial.atlas import sample_targets  # noqa: E402
from coin_jax.spatial.urdf import EXAMPLE_ROBOTS  # noqa: E402

ETA_TOL = 1e-6        # kg m, as reaches_reference
TARGET_SEED = 2024    # the targets' postures: neither training's (0) nor the reference's
REFERENCE_SEED = 1    # the multistart's random postures depend on the seed only
FEASIBILITY_TOL = 1e-9  # m, rad: an SLSQP answer must meet h = 0 and the bounds


def log(*args):
    print(*args, file=sys.stderr, flush=True)


def slsqp_best(chain, targets, starts_per_target, seed):
    """The lowest feasible eta per target by SLSQP (limits as bounds, h = 0) from random
    starts within the limits; inf where no run succeeded."""
    eta, grad = jax.jit(spatial.tilting_moment), jax.jit(jax.grad(spatial.tilting_moment, 1))
    fk = jax.jit(spatial.forward_kinematics)
    jac = jax.jit(jax.jacfwd(spatial.forward_kinematics, 1))
    limits = np.asarray(chain.joint_limits)
    bounds = [tuple(None if np.isinf(b) else float(b) for b in pair) for pair in limits]
    starts = np.asarray(spatial.random_postures(chain, jax.random.PRNGKey(seed),
                                                len(targets) * starts_per_target))
    best = np.full(len(targets), np.inf)
    for t, target in enumerate(targets):
        cons = {"type": "eq", "fun": lambda q: np.asarray(fk(chain, q)) - target,
                "jac": lambda q: np.asarray(jac(chain, q))}
        for q0 in starts[t * starts_per_target:(t + 1) * starts_per_target]:
            r = minimize(lambda q: float(eta(chain, q)), q0, method="SLSQP", bounds=bounds,
                         jac=lambda q: np.asarray(grad(chain, q)), constraints=cons,
                         options={"maxiter": 300, "ftol": SLSQP_FTOL})
            inside = np.all(r.x >= limits[:, 0] - FEASIBILITY_TOL) and \
                np.all(r.x <= limits[:, 1] + FEASIBILITY_TOL)
            if r.success and inside and np.max(np.abs(np.asarray(fk(chain, r.x)) - target)) \
                    <= FEASIBILITY_TOL:
                best[t] = min(best[t], float(r.fun))
    return best


def train_with_cli(name, entry, out):
    """`coin-jax train` with default options; (seconds, its summary line)."""
    argv = ["train", "--arm", str(entry.path()), "--tip", entry.tip, "--out", out]
    if entry.base:
        argv += ["--base", entry.base]
    log(f"{name}: coin-jax {' '.join(argv)}")
    stdout = io.StringIO()
    start = time.perf_counter()
    with contextlib.redirect_stdout(stdout):
        code = cli(argv)
    if code:
        raise SystemExit(f"{name}: coin-jax train exited {code}")
    return time.perf_counter() - start, stdout.getvalue().strip()


def measure(name, args, workdir):
    entry = EXAMPLE_ROBOTS[name]
    chain = entry.load()
    table_file = os.path.join(workdir, f"{name}.npz")
    train_s, summary = train_with_cli(name, entry, table_file)
    table = spatial.SpatialTable.load(table_file, chain)
    targets = sample_targets(chain, args.targets, TARGET_SEED)
    log(f"{name}: reference, {args.targets} targets x {args.seeds} seeds ...")
    start = time.perf_counter()
    ref = spatial.multistart_solve(chain, targets, n_seeds=args.seeds, seed=REFERENCE_SEED,
                                   chunk=4, progress=True)
    ref_s = time.perf_counter() - start
    graded = np.asarray(ref.status) == Status.CONVERGED
    log(f"{name}: reference check, SLSQP on {args.check_targets} targets ...")
    check = np.flatnonzero(graded)[:args.check_targets]
    slsqp = slsqp_best(chain, targets[check], args.check_starts, REFERENCE_SEED + 1)
    ref_eta = np.asarray(ref.eta)[check]
    log(f"{name}: COIN ...")
    compile_s, coin_s = time_call(lambda: spatial.coin_solve(table, targets), repeats=3)
    first = spatial.coin_solve(table, targets)
    _, full_s = time_call(lambda: spatial.solve_with_fallback(table, targets), repeats=1)
    merged, path = spatial.solve_with_fallback(table, targets)
    first_eta = np.asarray(first.eta)
    ok_first = reaches_reference(first, ref, ETA_TOL, where=graded)
    ok_merged = reaches_reference(merged, ref, ETA_TOL, where=graded)
    converged = np.asarray(first.status) == Status.CONVERGED
    it = np.asarray(first.iterations)[converged]
    sweep = []
    for k in args.neighbours:
        log(f"{name}: COIN with {k} nearest samples ...")
        _, k_s = time_call(lambda k=k: spatial.coin_solve(table, targets, n_neighbours=k),
                           repeats=3)
        sol = spatial.coin_solve(table, targets, n_neighbours=k)
        sweep.append({"n_neighbours": k, "coin_ms_per_task": k_s / args.targets * 1e3,
                      "rate_coin": float(reaches_reference(sol, ref, ETA_TOL,
                                                           where=graded)[graded].mean())})
    if args.save:  # the table and every task, to study the misses without a rerun
        os.makedirs(args.save, exist_ok=True)
        shutil.copy(table_file, os.path.join(args.save, f"{name}_table.npz"))
        np.savez(os.path.join(args.save, f"{name}_tasks.npz"), targets=targets, path=path,
                 **{f"{label}_{field}": np.asarray(getattr(sol, field))
                    for label, sol in (("reference", ref), ("coin", first), ("default", merged))
                    for field in ("q", "eta", "status")})
    return {
        "arm": name, "urdf": str(entry.path().name), "tip": entry.tip, "base": entry.base,
        "joints": chain.n, "joint_names": list(chain.joint_names), "kind": table.kind,
        "train_s": train_s, "train_summary": summary,
        "targets": args.targets, "graded": int(graded.sum()),
        "reference_seeds": args.seeds, "reference_s_per_task": ref_s / args.targets,
        "reference_check": {
            "targets": int(len(check)), "slsqp_starts": args.check_starts,
            "slsqp_found": int(np.isfinite(slsqp).sum()),
            "slsqp_beats_reference": int(np.sum(slsqp < ref_eta - ETA_TOL)),
            "reference_beats_slsqp": int(np.sum(ref_eta < slsqp - ETA_TOL))},
        "rate_coin": float(ok_first[graded].mean()),
        "rate_default": float(ok_merged[graded].mean()),
        "better_than_reference": int(np.sum(graded & (np.asarray(merged.eta)
                                                      < np.asarray(ref.eta) - ETA_TOL))),
        "fallback_share": float(np.mean(path == SolvePath.FALLBACK)),
        # answers a seam hop improved (`atlas.improve_by_hops`), the fallback's apart
        "hop_share": float(np.mean((path == SolvePath.WARM_START) & (np.asarray(merged.eta)
                                                                     < first_eta - ETA_TOL))),
        "iterations_median": float(np.median(it)), "iterations_max": int(it.max()),
        "compile_s": compile_s, "coin_ms_per_task": coin_s / args.targets * 1e3,
        "default_ms_per_task": full_s / args.targets * 1e3,
        "neighbours_sweep": sweep,
    }


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--arms", default="panda,tiago,xarm7",
                   help=f"comma-separated, of {', '.join(EXAMPLE_ROBOTS)}")
    p.add_argument("--targets", type=int, default=1000)
    p.add_argument("--seeds", type=int, default=512, help="reference multistart seeds")
    p.add_argument("--check-targets", type=int, default=30)
    p.add_argument("--check-starts", type=int, default=16)
    p.add_argument("--neighbours", type=lambda text: [int(k) for k in text.split(",")],
                   default=[], metavar="K,K,...",
                   help="also grade coin_solve with these counts of nearest-sample starts")
    p.add_argument("--json", metavar="OUT")
    p.add_argument("--save", metavar="DIR", help="keep each table and every task's answers")
    args = p.parse_args()
    results = []
    with tempfile.TemporaryDirectory() as workdir:
        for name in args.arms.split(","):
            results.append(measure(name, args, workdir))
            log(json.dumps(results[-1], indent=1))
    print(json.dumps(results, indent=1))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=1)


if __name__ == "__main__":
    main()
