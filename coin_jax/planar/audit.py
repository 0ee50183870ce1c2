"""Convexity and global-optimality audits of the COIN claim (paper II.D, eq 17-18).

Every derivative is exact autodiff of `problem.lagrangian` (jax.hessian / jax.jacfwd), never
the closed forms the solver uses, so the audit checks the solver rather than repeating it.

Which multipliers are used where:
  * warm start: q0 = q*(R) + beta with lam held at the training multipliers lam*(R), exactly
    as the paper does before eq 16 ("we chose to set lam := lam*"); eq 17's H(beta + q*) is
    the Hessian of L at this (q0, lam*).
  * optimum: the converged posture and its own KKT multipliers (unique: J has full rank).
  * H0* and H_S: at the training optimum (q*, lam*) on the axis.
q*(R), lam*(R) come from the training table's x-axis fit (default: its piecewise fit, the
most accurate x-axis optimum; "paper": the single degree-10 fit that paper mode rotates).

Eq 17-18 made concrete. With lam = lam* fixed, H(q) = diag(d_i(q_i)) in absolute angles and
d_i(q*_i + beta) = d_i(q*_i) cos(beta) - g_i(q*_i) sin(beta) by the angle-sum identities,
with g = grad_q L. Hence
    H(beta + q*) = H0* cos(beta) - H_S sin(beta),  H_S = -dH(q* + beta)/dbeta|_0 = diag(g*),
an identity for any (q*, lam*), so its residual is round-off. At the training optimum g* = 0:
H_S vanishes (up to the fit error) and eq 17 reduces to H0* cos(beta) > 0. It holds only where
the full Hessian H0* is positive definite, and only for |beta| < 90 deg.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core.fallback import as_numpy
from ..core.fits import evaluate_fit
from ..core.selection import best_candidate, reaches_reference
from ..core.solution import Solution, Status
from .arm import PlanarArm
from .coin import coin_solve
from .multistart import multistart_solve
from .problem import constraint, lagrangian
from .training import TrainingTable

EIG_RTOL = 1e-10                  # |eigenvalue| <= EIG_RTOL * max|eigenvalue| counts as zero
FRONT_DOMAIN_DEG = (-20.0, 70.0)  # paper II.D: -delta <= beta <= 90 - delta, here delta = 20
FRACTION_KEYS = ("full_hessian_pd_at_warm_start", "full_hessian_pd_at_optimum",
                 "reduced_hessian_pd_at_optimum", "paper_mode_global", "default_mode_global")


# ----------------------------------------------------------------------------- one point
class PointAudit(NamedTuple):
    """Second-order facts at one (q, lam); eigenvalues ascending."""

    hessian_eigs: jax.Array   # (n,) of H = d2L/dq2
    reduced_eigs: jax.Array   # (n - 2,) of Z^T H Z
    full_pd: jax.Array        # () H > 0 (the paper's eq 17 condition)
    reduced_pd: jax.Array     # () Z^T H Z > 0 (second-order sufficient condition)
    kkt_inertia: jax.Array    # (3,) (#positive, #negative, #zero) eigenvalues of [H C^T; C 0]


def lagrangian_hessian(arm: PlanarArm, q, lam):
    """d2L/dq2 at (q, lam), (n, n), by autodiff of eq 7 (the target does not enter it)."""
    return jax.hessian(lagrangian, argnums=1)(arm, q, lam, jnp.zeros(2, q.dtype))


def constraint_jacobian(arm: PlanarArm, q):
    """C = dh/dq, (2, n), by autodiff of eq 3."""
    return jax.jacfwd(constraint, argnums=1)(arm, q, jnp.zeros(2, q.dtype))


def null_space_basis(c):
    """Orthonormal Z (n, n - m) with C Z = 0, from a full QR of C^T (C of full rank m)."""
    q, _ = jnp.linalg.qr(c.T, mode="complete")
    return q[:, c.shape[0]:]


def reduced_hessian(arm: PlanarArm, q, lam):
    """Z^T H Z, (n - 2, n - 2): the Hessian of L on the constraint's tangent space."""
    z = null_space_basis(constraint_jacobian(arm, q))
    return z.T @ lagrangian_hessian(arm, q, lam) @ z


def kkt_matrix(arm: PlanarArm, q, lam):
    """[H C^T; C 0], (n + 2, n + 2)."""
    h, c = lagrangian_hessian(arm, q, lam), constraint_jacobian(arm, q)
    return jnp.block([[h, c.T], [c, jnp.zeros((c.shape[0],) * 2, h.dtype)]])


def inertia(eigs):
    """(#positive, #negative, #zero) of a spectrum, zero meaning within EIG_RTOL of its scale."""
    tol = EIG_RTOL * jnp.max(jnp.abs(eigs))
    return jnp.stack([jnp.sum(eigs > tol), jnp.sum(eigs < -tol), jnp.sum(jnp.abs(eigs) <= tol)])


def is_pd(eigs):
    """Strictly positive definite: every eigenvalue above EIG_RTOL times the largest |one|."""
    return jnp.min(eigs) > EIG_RTOL * jnp.max(jnp.abs(eigs))


def audit_point(arm: PlanarArm, q, lam) -> PointAudit:
    """Full and reduced Hessian spectra, PD flags and KKT inertia at one (q, lam).

    At a strict local minimum the KKT inertia is (n, 2, 0) (equivalent to Z^T H Z > 0).
    """
    full = jnp.linalg.eigvalsh(lagrangian_hessian(arm, q, lam))
    reduced = jnp.linalg.eigvalsh(reduced_hessian(arm, q, lam))
    kkt = jnp.linalg.eigvalsh(kkt_matrix(arm, q, lam))
    return PointAudit(full, reduced, is_pd(full), is_pd(reduced), inertia(kkt))


# ----------------------------------------------------------------------------- eq 17-18
class Eq17(NamedTuple):
    """The decomposition H(beta + q*) = H0* cos(beta) - H_S sin(beta), lam = lam* throughout."""

    h0: jax.Array        # (n, n) H0* = H(q*; lam*), the Hessian at the training optimum
    hs: jax.Array        # (n, n) H_S = -dH(q* + beta; lam*)/dbeta at beta = 0 (eq 18)
    rotated: jax.Array   # (n, n) H(q* + beta; lam*)
    residual: jax.Array  # () max |H(beta + q*) - (H0* cos(beta) - H_S sin(beta))|
    h0_pd: jax.Array     # () H0* > 0, the premise of eq 17 ("because of globality")


def eq17_decomposition(arm: PlanarArm, q_star, lam_star, beta) -> Eq17:
    """Eq 17 by autodiff: H_S is the beta-derivative of the rotated Hessian (eq 18 up to sign:
    -H_S = H_beta = grad(grad L_beta / sin(beta)), the Hessian of eq 16's bracket)."""
    rotated_hessian = lambda b: lagrangian_hessian(arm, q_star + b, lam_star)  # noqa: E731
    h0 = rotated_hessian(jnp.zeros_like(beta))
    hs = -jax.jacfwd(rotated_hessian)(jnp.zeros_like(beta))
    rotated = rotated_hessian(beta)
    residual = jnp.max(jnp.abs(rotated - (h0 * jnp.cos(beta) - hs * jnp.sin(beta))))
    return Eq17(h0, hs, rotated, residual, is_pd(jnp.linalg.eigvalsh(h0)))


# ----------------------------------------------------------------------------- one task
class TaskAudit(NamedTuple):
    warm_start: PointAudit  # at (q* + beta, lam*): eq 17's H(beta + q*)
    optimum: PointAudit     # at the converged solution and its multipliers
    eq17: Eq17


def audit_task(arm: PlanarArm, q_star, lam_star, beta, q_opt, lam_opt) -> TaskAudit:
    """Audit one target at angle beta on the circle of radius R: (q*, lam*) is the training
    optimum at R, (q_opt, lam_opt) the converged solution. vmap over tasks (see audit_tasks)."""
    return TaskAudit(audit_point(arm, q_star + beta, lam_star), audit_point(arm, q_opt, lam_opt),
                     eq17_decomposition(arm, q_star, lam_star, beta))


@jax.jit
def audit_tasks(arm: PlanarArm, q_star, lam_star, beta, q_opt, lam_opt) -> TaskAudit:
    """`audit_task` over a leading task axis of every argument but the arm."""
    return jax.vmap(audit_task, (None, 0, 0, 0, 0, 0))(arm, q_star, lam_star, beta, q_opt, lam_opt)


# ----------------------------------------------------------------------------- workspace map
class WorkspaceAudit(NamedTuple):
    """Audit over an (R, beta) grid; every array has leading shape (NR, NB) except the axes."""

    table: TrainingTable
    radii: np.ndarray       # (NR,) m
    betas_deg: np.ndarray   # (NB,) deg, in (-180, 180]
    targets: np.ndarray     # (NR, NB, 2) m
    audit: TaskAudit        # the warm start and the optimum of every cell
    optimum: Solution       # best converged minimum of multistart, paper and default COIN
    reference: Solution     # multistart alone
    paper: Solution         # COIN, method "paper"
    coin: Solution          # COIN, method "coin" (the default)
    n_seeds: int


def workspace_grid(table: TrainingTable, n_radii: int, n_betas: int):
    """Cell centres over the trained radii (the annulus less its singular rims) and
    betas -180 + 360 k / NB, k = 1..NB (so (-180, 180], containing 0 when NB is even)."""
    if n_radii < 1 or n_betas < 1:
        raise ValueError(f"--grid: expected two positive counts, got {n_radii} {n_betas}")
    lo, hi = float(table.radii[0]), float(table.radii[-1])
    radii = lo + (np.arange(n_radii) + 0.5) * (hi - lo) / n_radii
    betas = -180.0 + 360.0 * np.arange(1, n_betas + 1) / n_betas
    return radii, betas


def workspace_audit(table: TrainingTable, radii, betas_deg, n_seeds: int = 1024, seed: int = 1,
                    fit_mode: str = "piecewise", progress: bool = False) -> WorkspaceAudit:
    """Solve every grid cell by multistart and both COIN modes, and audit each cell."""
    arm = table.arm
    radii, betas_deg = np.asarray(radii, float), np.asarray(betas_deg, float)
    rr, bb = np.meshgrid(radii, np.deg2rad(betas_deg), indexing="ij")
    targets = np.stack([rr * np.cos(bb), rr * np.sin(bb)], -1)
    flat = targets.reshape(-1, 2)
    reference = multistart_solve(arm, flat, n_seeds=n_seeds, seed=seed, progress=progress)
    paper, coin = (as_numpy(coin_solve(table, flat, method=m)) for m in ("paper", "coin"))
    stacked = jax.tree_util.tree_map(lambda *xs: np.stack(xs, 1), reference, paper, coin)
    optimum = as_numpy(best_candidate(stacked))
    sigma = np.asarray(jax.vmap(evaluate_fit, (None, 0))(table.axis_fit(fit_mode), rr.ravel()))
    audit = audit_tasks(arm, jnp.asarray(sigma[:, :arm.n]), jnp.asarray(sigma[:, arm.n:]),
                        jnp.asarray(bb.ravel()), jnp.asarray(optimum.q), jnp.asarray(optimum.lam))
    shape = targets.shape[:2]
    grid = lambda tree: jax.tree_util.tree_map(  # noqa: E731
        lambda x: np.asarray(x).reshape(shape + np.shape(x)[1:]), tree)
    return WorkspaceAudit(table, radii, betas_deg, targets, grid(audit), grid(optimum),
                          grid(reference), grid(paper), grid(coin), n_seeds)


def audit_maps(wa: WorkspaceAudit) -> dict:
    """(NR, NB) boolean maps named by FRACTION_KEYS, plus 'valid' (an optimum was found)."""
    valid = wa.optimum.status == Status.CONVERGED
    return {"full_hessian_pd_at_warm_start": wa.audit.warm_start.full_pd,
            "full_hessian_pd_at_optimum": wa.audit.optimum.full_pd,
            "reduced_hessian_pd_at_optimum": wa.audit.optimum.reduced_pd,
            "paper_mode_global": reaches_reference(wa.paper, wa.optimum, where=valid),
            "default_mode_global": reaches_reference(wa.coin, wa.optimum, where=valid),
            "valid": valid}


def front_domain_mask(betas_deg, front=FRONT_DOMAIN_DEG):
    """(NB,) True where front[0] <= beta <= front[1] (deg)."""
    betas_deg = np.asarray(betas_deg)
    return (betas_deg >= front[0]) & (betas_deg <= front[1])


def region_summary(wa: WorkspaceAudit, cells) -> dict:
    """Fractions (over the cells where an optimum was found) and iteration counts."""
    maps = audit_maps(wa)
    use = cells & maps["valid"]
    count = int(use.sum())
    fractions = {k: float(maps[k][use].mean()) if count else None for k in FRACTION_KEYS}
    residual = wa.audit.eq17.residual[cells]
    fractions["eq17_max_residual"] = float(residual.max()) if residual.size else None
    iterations = {name: _iteration_stats(sol.iterations[use & maps[key]])
                  for name, sol, key in (("paper_mode", wa.paper, "paper_mode_global"),
                                         ("default_mode", wa.coin, "default_mode_global"))}
    return {"cells": int(cells.sum()), "cells_with_optimum": count, "fractions": fractions,
            "iterations": iterations}


def _iteration_stats(its) -> dict:
    """Newton iterations over the cells a mode solved globally."""
    if its.size == 0:
        return {"min": None, "median": None, "max": None}
    return {"min": int(its.min()), "median": float(np.median(its)), "max": int(its.max())}


def audit_report(wa: WorkspaceAudit, front=FRONT_DOMAIN_DEG) -> dict:
    """The JSON report: arm, grid, whole-grid fractions, regions (front domain vs the rest),
    iteration counts, eq 17 magnitudes, the worst cells and the definitions used."""
    every = np.ones(wa.targets.shape[:2], bool)
    in_front = np.broadcast_to(front_domain_mask(wa.betas_deg, front), every.shape)
    whole = region_summary(wa, every)
    maps = audit_maps(wa)
    eq17 = wa.audit.eq17
    return {
        "arm": wa.table.arm.to_dict(),
        "grid": {"radii": wa.radii.tolist(), "betas_deg": wa.betas_deg.tolist()},
        "fractions": whole["fractions"],
        "iterations": whole["iterations"],
        "regions": {"front": {"definition": f"{front[0]:g} <= beta <= {front[1]:g} deg",
                              **region_summary(wa, in_front)},
                    "rest": {"definition": "every other beta in (-180, 180] deg",
                             **region_summary(wa, ~in_front)}},
        "eq17": {"max_residual": float(eq17.residual.max()),
                 "h0_pd_fraction_of_radii": float(eq17.h0_pd[:, 0].mean()),
                 "max_abs_h0": float(np.abs(eq17.h0).max()),
                 "max_abs_hs": float(np.abs(eq17.hs).max())},
        "reference": {"n_seeds": wa.n_seeds, "cells": int(every.sum()),
                      "cells_without_optimum": int((~maps["valid"]).sum()),
                      "cells_where_coin_beat_multistart": int(np.sum(
                          ~reaches_reference(wa.reference, wa.optimum, where=maps["valid"]) & maps["valid"]))},
        "worst": _worst_cells(wa),
        "definitions": DEFINITIONS,
    }


DEFINITIONS = {
    "full_hessian_pd_at_warm_start": "eq 17: d2L/dq2 > 0 at q = q*(R) + beta, lam = lam*(R)",
    "full_hessian_pd_at_optimum": "d2L/dq2 > 0 at the global optimum and its multipliers",
    "reduced_hessian_pd_at_optimum": "Z^T (d2L/dq2) Z > 0 there, Z spanning null(dh/dq)",
    "paper_mode_global": "COIN method 'paper' converges with eta <= optimum + 1e-6 kg m",
    "default_mode_global": "COIN method 'coin' converges with eta <= optimum + 1e-6 kg m",
    "optimum": "lowest-eta converged strict minimum of multistart, paper and coin",
    "eq17_max_residual": "max |H(beta + q*) - (H0* cos beta - H_S sin beta)|, kg m",
    "iterations": "Newton iterations over the cells the mode solved globally",
}


def _worst_cells(wa: WorkspaceAudit) -> list:
    """Per criterion, the cell that comes closest to failing it, or fails it most."""
    warm, opt = wa.audit.warm_start, wa.audit.optimum
    criteria = [("min eigenvalue of the full Hessian at the warm start",
                 warm.hessian_eigs[..., 0], np.argmin),
                ("min eigenvalue of the full Hessian at the optimum",
                 opt.hessian_eigs[..., 0], np.argmin),
                ("min eigenvalue of the reduced Hessian at the optimum",
                 opt.reduced_eigs[..., 0], np.argmin),
                ("eq 17 residual", wa.audit.eq17.residual, np.argmax)]
    for name, sol in (("paper", wa.paper), ("default", wa.coin)):
        criteria.append((f"{name} mode: eta above the optimum, kg m (null: not converged)",
                         np.where(sol.status == Status.CONVERGED, sol.eta - wa.optimum.eta,
                                  np.inf), np.argmax))
    worst = []
    for what, values, pick in criteria:
        i, j = np.unravel_index(pick(values), values.shape)
        px, py = wa.targets[i, j]
        worst.append({"px": float(px), "py": float(py), "R": float(wa.radii[i]),
                      "beta_deg": float(wa.betas_deg[j]), "what": what,
                      "value": float(values[i, j]) if np.isfinite(values[i, j]) else None})
    return worst
