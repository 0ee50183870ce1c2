"""Reference peers for the benchmark: what one would use instead of coin_jax.

scipy SLSQP and IPOPT (through casadi, docs/design.md, fact 11) solve the same problem, eq 3:
min eta(q) = sum A_i cos q_i s.t. FK(q) = P_d, with exact derivatives, one task at a time on
the host; SLSQP also within the arm's joint limits (linear inequalities on theta = D q), the
independent reference of the limited solvers' tests. They are optional (`pip install coin_jax[peers]`) and imported only when called.
Results come back as a NumPy `Solution` so `multistart.reaches_reference` grades them like
coin_jax: a task counts as CONVERGED when the solver reports success, |h| <= FEASIBILITY_TOL and
no joint is beyond a limit by more than FEASIBILITY_TOL.
"""

from __future__ import annotations

import multiprocessing
import time
from typing import NamedTuple

import numpy as np

from ..core.solution import Solution, Status
from ..planar import PlanarArm, moment_coefficients

FEASIBILITY_TOL = 1e-8  # m, largest |P_d - FK(q)| of an answer that counts as reaching P_d
# SLSQP's stopping tolerance on eta (kg m). Its iterates stall about 1.5e-11 above the optimum
# (planar4 at R = 1.4 m, beta = 10 deg: 4.72349587411 against coin_jax's 4.72349587410), so a
# tighter ftol can make it cycle to its iteration limit and report a failure from a start that
# differs in the last bits (1e-14: 300 iterations; 1e-13: 46; 1e-12: 6).
SLSQP_FTOL = 1e-12
PEERS = ("slsqp", "ipopt")


class PeerProblem(NamedTuple):
    """The arm as the peers see it: plain NumPy (picklable for worker processes)."""

    lengths: np.ndarray   # (n,) m
    moments: np.ndarray   # (n,) A_i of eq 5, kg m
    g_mat: np.ndarray     # (k, n) finite limits as G q - b >= 0
    b: np.ndarray         # (k,)
    has_limits: bool


def peer_problem(arm: PlanarArm) -> PeerProblem:
    """The arm's numbers for the peers: lengths, A_i, and the finite limits as G q - b >= 0
    (theta - lo and hi - theta, theta = D q)."""
    lim, n = np.asarray(arm.joint_limits, float), arm.n
    diff = np.eye(n) - np.eye(n, k=-1)
    keep = np.isfinite(np.concatenate([lim[:, 0], lim[:, 1]]))
    return PeerProblem(np.asarray(arm.link_lengths, float),
                       np.asarray(moment_coefficients(arm), float),
                       np.concatenate([diff, -diff])[keep],
                       np.concatenate([lim[:, 0], -lim[:, 1]])[keep], bool(arm.has_limits))


def _slsqp(problem: PeerProblem):
    """One SLSQP run from q0 to target, within the joint limits: (q, converged, iterations)."""
    from scipy.optimize import minimize

    l, a, g_mat, b = problem.lengths, problem.moments, problem.g_mat, problem.b
    limits = [{"type": "ineq", "fun": lambda q: g_mat @ q - b, "jac": lambda q: g_mat}] \
        if len(b) else []

    def run(target, q0):
        cons = {"type": "eq",
                "fun": lambda q: np.array([l @ np.cos(q) - target[0], l @ np.sin(q) - target[1]]),
                "jac": lambda q: np.stack([-l * np.sin(q), l * np.cos(q)])}
        r = minimize(lambda q: a @ np.cos(q), q0, jac=lambda q: -a * np.sin(q), method="SLSQP",
                     constraints=[cons, *limits], options={"maxiter": 300, "ftol": SLSQP_FTOL})
        return r.x, bool(r.success), int(r.nit)
    return run


def _ipopt(problem: PeerProblem):
    """IPOPT (MUMPS, exact Hessian by casadi's AD), built once per arm with the target as a
    parameter, so per-task calls pay no symbolic set-up."""
    import casadi as ca

    l, a = problem.lengths, problem.moments
    q, p = ca.SX.sym("q", len(l)), ca.SX.sym("p", 2)
    nlp = {"x": q, "p": p, "f": ca.dot(ca.DM(a), ca.cos(q)),
           "g": ca.vertcat(ca.dot(ca.DM(l), ca.cos(q)) - p[0], ca.dot(ca.DM(l), ca.sin(q)) - p[1])}
    solver = ca.nlpsol("coin_peer", "ipopt", nlp, {
        "print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-10,
        "ipopt.max_iter": 200})

    def run(target, q0):
        r = solver(x0=q0, p=target, lbg=0, ubg=0)
        stats = solver.stats()
        return np.asarray(r["x"]).ravel(), bool(stats["success"]), int(stats["iter_count"])
    return run


def _check_peer(peer: str, problem: PeerProblem):
    if peer not in PEERS:
        raise ValueError(f"peer: expected one of {PEERS}, got {peer!r}")
    if peer == "ipopt" and problem.has_limits:
        raise ValueError("peer 'ipopt': joint limits are not passed to IPOPT here; use 'slsqp'")
    return {"slsqp": _slsqp, "ipopt": _ipopt}[peer](problem)


def _best_answer(problem: PeerProblem, target, answers):
    """The lowest-eta feasible converged answer of one task (else the least infeasible):
    (q, eta, status, iterations, gap)."""
    l, a, g_mat, b = problem.lengths, problem.moments, problem.g_mat, problem.b
    best = (np.zeros(len(l)), np.inf, int(Status.MAX_ITER), 0, np.inf)
    for x, ok, nit in answers:
        if not np.all(np.isfinite(x)):
            continue
        gap = float(np.max(np.abs(target - [l @ np.cos(x), l @ np.sin(x)])))
        ok = ok and gap <= FEASIBILITY_TOL and np.all(g_mat @ x - b >= -FEASIBILITY_TOL)
        value = float(a @ np.cos(x))
        if (ok and (best[2] != Status.CONVERGED or value < best[1])) or \
                (best[2] != Status.CONVERGED and gap < best[4]):
            best = (x, value, int(Status.CONVERGED if ok else Status.MAX_ITER), nit, gap)
    return best


def _solve_tasks(peer, problem, targets, starts, progress=False):
    """Every task in this process: per task its best answer and its wall seconds over all its
    starts (a NaN start is skipped: the lookup's unused slots)."""
    run = _check_peer(peer, problem)
    tasks = range(len(targets))
    if progress:
        from tqdm import tqdm
        tasks = tqdm(tasks, desc=f"{peer} x{starts.shape[1]} starts", unit="task", leave=False)
    out = []
    for t in tasks:
        start = time.perf_counter()
        answers = [run(targets[t], q0) for q0 in starts[t] if np.all(np.isfinite(q0))]
        seconds = time.perf_counter() - start
        out.append((*_best_answer(problem, targets[t], answers), seconds))
    return out


def _as_solution(problem: PeerProblem, rows):
    q, eta, status, iterations, gap, seconds = (np.asarray(x) for x in zip(*rows))
    # peers return angles off by 2 pi (fact 11); within limits they are kept as solved
    wrapped = q if problem.has_limits else (q + np.pi) % (2 * np.pi) - np.pi
    return Solution(wrapped, np.full((len(rows), 2), np.nan), eta, status.astype(int),
                    iterations.astype(int), gap), seconds


def peer_solve(peer: str, arm: PlanarArm, targets, starts, progress: bool = False):
    """Run `peer` from every start of every task and keep, per task, the lowest-eta feasible
    converged answer (as coin_jax keeps its best candidate).

    targets (T, 2); starts (T, S, n) (NaN rows are skipped). Returns (Solution of NumPy
    arrays, seconds (T,) of wall time per task over all its starts). lam is NaN (the peers'
    multipliers are not compared) and residual is the constraint gap max |h|, m.
    """
    problem = peer_problem(arm)
    _check_peer(peer, problem)
    rows = _solve_tasks(peer, problem, np.asarray(targets, float), np.asarray(starts, float),
                        progress)
    return _as_solution(problem, rows)


_WORKER = {}


def _worker_init(peer, problem):
    _WORKER["run"] = (peer, problem)


def _worker_chunk(chunk):
    peer, problem = _WORKER["run"]
    targets, starts = chunk
    return _solve_tasks(peer, problem, targets, starts)


class PeerPool:
    """`processes` worker processes (spawned: the parent's JAX threads are not forked) that
    solve tasks with one peer, for throughput on several cores. Use as a context manager;
    `solve` has `peer_solve`'s results plus the wall seconds of the whole batch."""

    def __init__(self, peer: str, arm: PlanarArm, processes: int = 2):
        self.problem = peer_problem(arm)
        _check_peer(peer, self.problem)
        self.peer, self.processes = peer, processes
        self.pool = multiprocessing.get_context("spawn").Pool(
            processes, initializer=_worker_init, initargs=(peer, self.problem))
        one = np.zeros((1, 1, len(self.problem.lengths)))  # start every worker (imports)
        self.pool.map(_worker_chunk, [(np.array([[self.problem.lengths.sum() * 0.5, 0.0]]), one)]
                      * processes, chunksize=1)

    def solve(self, targets, starts):
        targets, starts = np.asarray(targets, float), np.asarray(starts, float)
        parts = np.array_split(np.arange(len(targets)), 4 * self.processes)
        start = time.perf_counter()
        rows = self.pool.map(_worker_chunk, [(targets[i], starts[i]) for i in parts if len(i)],
                             chunksize=1)
        wall = time.perf_counter() - start
        sol, seconds = _as_solution(self.problem, [r for part in rows for r in part])
        return sol, seconds, wall

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.pool.terminate()
        self.pool.join()
