"""coin_jax: the COIN algorithm (Circles of Initialization) in JAX.

Globally optimal, tip-over-aware postures for redundant planar arms, solved in batches.
The library never changes JAX's global configuration; enable float64 yourself with
`jax.config.update("jax_enable_x64", True)` (the CLI does).
"""

from .arm import (Base, PlanarArm, arm_from_dict, load_arm, preset, preset_names, resolve_arm,
                  save_arm)
from .coin import METHODS, coin_solve, paper_warm_start, warm_starts
from .kinematics import (absolute_to_relative, com_positions, forward_kinematics, jacobian,
                         joint_positions, relative_to_absolute, wrap_angle)
from .moment import moment_coefficients, tilting_moment, tilting_moment_direct
from .multistart import (best_candidate, feasible_seeds, multistart_solve,
                         reaches_reference)
from .newton import STATUS_LABELS, Solution, SolverOptions, Status, newton_solve, target_reachable
from .problem import (constraint, kkt_residual, lagrangian, lagrangian_derivatives,
                      multiplier_estimate, reduced_hessian_is_pd)
from .training import PolyFit, TrainingTable, evaluate_fit, train

__version__ = "0.1.0"

__all__ = [
    "Base", "PlanarArm", "arm_from_dict", "load_arm", "preset", "preset_names", "resolve_arm",
    "save_arm", "METHODS", "coin_solve", "paper_warm_start", "warm_starts", "absolute_to_relative", "com_positions",
    "forward_kinematics", "jacobian", "joint_positions", "relative_to_absolute", "wrap_angle",
    "moment_coefficients", "tilting_moment", "tilting_moment_direct", "best_candidate",
    "feasible_seeds", "multistart_solve", "reaches_reference", "STATUS_LABELS", "Solution",
    "SolverOptions", "Status", "newton_solve", "target_reachable", "constraint", "kkt_residual",
    "lagrangian", "lagrangian_derivatives", "multiplier_estimate", "reduced_hessian_is_pd",
    "PolyFit", "TrainingTable", "evaluate_fit", "train",
]
