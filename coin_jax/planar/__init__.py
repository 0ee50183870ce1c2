"""Planar COIN (paper II.A-F): n-link arms in the vertical x-y plane, absolute link angles.

Modules, in the order data flows: `arm` (model, ARM.json, presets), `kinematics` (eq 2),
`moment` (eq 1, 4-6), `problem` (eq 3, 7, the second-order test), `newton` (KKT Newton by a
2x2 Schur complement), `limits` (the same within joint limits, by interior point),
`multistart` (II.E), `training` (eq 19 along rays, the `TrainingTable`), `coin` (the online
solve and its fallback), `implicit` (derivatives of the optimum), `sharding` (several
devices), `audit` (eq 17-18). The names match `coin_jax.spatial`'s: `train`, `coin_solve`,
`solve_with_fallback`, `multistart_solve`, `TrainingTable.save` / `load`.
"""

from ..core.solution import Solution, SolverOptions, Status
from .arm import (Base, PlanarArm, arm_from_dict, load_arm, preset, preset_description,
                  preset_names, save_arm, without_limits)
from .coin import (METHODS, candidate_starts, coin_solve, paper_warm_start, solve_with_fallback,
                   warm_starts)
from .kinematics import (absolute_to_relative, com_positions, forward_kinematics, jacobian,
                         joint_positions, relative_to_absolute)
from .limits import active_limits, project_into_limits
from .moment import moment_coefficients, tilting_moment, tilting_moment_direct
from .multistart import feasible_seeds, multistart_solve
from .newton import newton_solve, newton_solve_batch
from .problem import (constraint, kkt_residual, lagrangian, lagrangian_derivatives,
                      moment_scale, multiplier_estimate, random_targets, reduced_hessian_is_pd,
                      target_reachable)
from .training import TrainingTable, train

__all__ = [
    "Base", "METHODS", "PlanarArm", "Solution", "SolverOptions", "Status", "TrainingTable", "absolute_to_relative", "active_limits",
    "arm_from_dict", "candidate_starts", "coin_solve", "com_positions", "constraint",
    "feasible_seeds", "forward_kinematics", "jacobian", "joint_positions", "kkt_residual",
    "lagrangian", "lagrangian_derivatives", "load_arm", "moment_coefficients", "moment_scale",
    "multiplier_estimate", "multistart_solve", "newton_solve", "newton_solve_batch",
    "paper_warm_start", "preset", "preset_description", "preset_names", "project_into_limits",
    "random_targets",
    "reduced_hessian_is_pd", "relative_to_absolute", "save_arm",
    "solve_with_fallback", "target_reachable", "tilting_moment", "tilting_moment_direct", "train",
    "warm_starts", "without_limits",
]
