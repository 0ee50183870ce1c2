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

import time

import numpy as np

from ..core.solution import Solution, Status
from ..planar import PlanarArm, moment_coefficients

FEASIBILITY_TOL = 1e-8  # m, largest |P_d - FK(q)| of an answer that counts as reaching P_d
PEERS = ("slsqp", "ipopt")


def _arrays(arm: PlanarArm):
    return np.asarray(arm.link_lengths, float), np.asarray(moment_coefficients(arm), float)


def _limit_rows(arm: PlanarArm):
    """G, b of the finite limits as G q - b >= 0 (theta - lo and hi - theta, theta = D q)."""
    lim, n = np.asarray(arm.joint_limits, float), arm.n
    diff = np.eye(n) - np.eye(n, k=-1)
    keep = np.isfinite(np.concatenate([lim[:, 0], lim[:, 1]]))
    return np.concatenate([diff, -diff])[keep], np.concatenate([lim[:, 0], -lim[:, 1]])[keep]


def _slsqp(arm: PlanarArm):
    """One SLSQP run from q0 to target, within the joint limits: (q, converged, iterations)."""
    from scipy.optimize import minimize

    l, a = _arrays(arm)
    g_mat, b = _limit_rows(arm)
    limits = [{"type": "ineq", "fun": lambda q: g_mat @ q - b, "jac": lambda q: g_mat}] \
        if len(b) else []

    def run(target, q0):
        cons = {"type": "eq",
                "fun": lambda q: np.array([l @ np.cos(q) - target[0], l @ np.sin(q) - target[1]]),
                "jac": lambda q: np.stack([-l * np.sin(q), l * np.cos(q)])}
        r = minimize(lambda q: a @ np.cos(q), q0, jac=lambda q: -a * np.sin(q), method="SLSQP",
                     constraints=[cons, *limits], options={"maxiter": 300, "ftol": 1e-14})
        return r.x, bool(r.success), int(r.nit)
    return run


def _ipopt(arm: PlanarArm):
    """IPOPT (MUMPS, exact Hessian by casadi's AD), built once per arm with the target as a
    parameter, so per-task calls pay no symbolic set-up."""
    import casadi as ca

    l, a = _arrays(arm)
    q, p = ca.SX.sym("q", arm.n), ca.SX.sym("p", 2)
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


def peer_solve(peer: str, arm: PlanarArm, targets, starts, progress: bool = False):
    """Run `peer` from every start of every task and keep, per task, the lowest-eta feasible
    converged answer (as coin_jax keeps its best candidate).

    targets (T, 2); starts (T, S, n). Returns (Solution of NumPy arrays, seconds (T,) of wall
    time per task over all its starts). lam is NaN (the peers' multipliers are
    not compared) and residual is the constraint gap max |h|, m.
    """
    if peer not in PEERS:
        raise ValueError(f"peer: expected one of {PEERS}, got {peer!r}")
    if peer == "ipopt" and arm.has_limits:
        raise ValueError("peer 'ipopt': joint limits are not passed to IPOPT here; use 'slsqp'")
    run = {"slsqp": _slsqp, "ipopt": _ipopt}[peer](arm)
    l, a = _arrays(arm)
    g_mat, b = _limit_rows(arm)
    targets, starts = np.asarray(targets, float), np.asarray(starts, float)
    n_tasks = len(targets)
    q = np.zeros((n_tasks, arm.n))
    eta, res = np.full(n_tasks, np.inf), np.full(n_tasks, np.inf)
    status = np.full(n_tasks, int(Status.MAX_ITER))
    iterations, seconds = np.zeros(n_tasks, int), np.zeros(n_tasks)
    tasks = range(n_tasks)
    if progress:
        from tqdm import tqdm
        tasks = tqdm(tasks, desc=f"{peer} x{starts.shape[1]} starts", unit="task", leave=False)
    for t in tasks:
        start = time.perf_counter()
        answers = [run(targets[t], q0) for q0 in starts[t]]
        seconds[t] = time.perf_counter() - start
        for x, ok, nit in answers:
            gap = np.max(np.abs(targets[t] - [l @ np.cos(x), l @ np.sin(x)]))
            ok = ok and gap <= FEASIBILITY_TOL and np.all(g_mat @ x - b >= -FEASIBILITY_TOL)
            value = float(a @ np.cos(x))
            if (ok and (status[t] != Status.CONVERGED or value < eta[t])) or \
                    (status[t] != Status.CONVERGED and gap < res[t]):
                q[t], eta[t], res[t], iterations[t] = x, value, gap, nit
                status[t] = Status.CONVERGED if ok else Status.MAX_ITER
    # peers return angles off by 2 pi (fact 11); within limits they are kept as solved
    wrapped = q if arm.has_limits else (q + np.pi) % (2 * np.pi) - np.pi
    return Solution(wrapped, np.full((n_tasks, 2), np.nan), eta, status, iterations, res), seconds
