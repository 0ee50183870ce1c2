"""coin_jax: the COIN algorithm (Circles of Initialization) in JAX.

Globally optimal, tip-over-aware postures for redundant planar and spatial arms (`coin_jax.spatial`,
URDF robots), solved in batches.
The library never changes JAX's global configuration; enable float64 yourself with
`jax.config.update("jax_enable_x64", True)` (the CLI does).
"""

from .adaptive import (Case, Scenario, Summary, Trajectory, case_study, grid_scenarios,
                       initial_posture, make_scenario, random_scenarios,
                       simulate, summarize, sweep)
from .arm import (Base, PlanarArm, arm_from_dict, load_arm, preset, preset_names, resolve_arm,
                  save_arm)
from .audit import (FRONT_DOMAIN_DEG, Eq17, PointAudit, TaskAudit, WorkspaceAudit, audit_point,
                    audit_report, audit_task, audit_tasks, constraint_jacobian,
                    eq17_decomposition, audit_maps, kkt_matrix,
                    lagrangian_hessian, null_space_basis, reduced_hessian,
                    workspace_audit, workspace_grid)
from .coin import (METHODS, SolvePath, candidate_starts, coin_solve, paper_warm_start,
                   solve_with_fallback, warm_starts)
from .implicit import (coin_solve_differentiable, implicit_solution, solve_differentiable,
                       solve_limited_differentiable)
from .kinematics import (absolute_to_relative, com_positions, forward_kinematics, jacobian,
                         joint_positions, relative_to_absolute, wrap_angle)
from .limits import (LimitOptions, coin_solve_limited, multistart_solve_limited,
                     newton_solve_limited, train_limited)
from .moment import moment_coefficients, tilting_moment, tilting_moment_direct
from .multistart import best_candidate, feasible_seeds, multistart_solve, reaches_reference
from .newton import (STATUS_LABELS, Solution, SolverOptions, Status, newton_solve,
                     newton_solve_batch, target_reachable)
from .precision import FLOAT32_TOL, float32_options, options_for_dtype
from .problem import (constraint, kkt_residual, lagrangian, lagrangian_derivatives,
                      multiplier_estimate, reduced_hessian_is_pd)
from . import spatial, tracking, urdf
from .sharding import coin_solve_sharded, multistart_solve_sharded, resolve_devices
from .spatial import (SpatialChain, SpatialTable, TippingAxis, coin_centre, spatial_coin_solve,
                      spatial_presets, spatial_train)
from .stability import (balancing_displacement, condition_holds, inertial_moment,
                        min_norm_lever_arm, stability_margin)
from .timing import time_call
from .tracking import track
from .training import PolyFit, TrainingTable, evaluate_fit, train
from .urdf import load_urdf

__version__ = "0.1.0"

__all__ = [
    "LimitOptions", "coin_solve_limited", "multistart_solve_limited", "newton_solve_limited",
    "train_limited",
    "coin_solve_differentiable", "implicit_solution", "solve_differentiable",
    "solve_limited_differentiable", "FLOAT32_TOL",
    "float32_options", "options_for_dtype", "coin_solve_sharded", "multistart_solve_sharded",
    "resolve_devices",
    "Base", "Case", "Eq17", "FRONT_DOMAIN_DEG", "METHODS", "SolvePath", "PlanarArm", "PointAudit",
    "PolyFit", "STATUS_LABELS", "Scenario", "Solution", "SolverOptions", "SpatialChain",
    "SpatialTable", "Status", "Summary", "TaskAudit", "TippingAxis", "TrainingTable",
    "Trajectory", "WorkspaceAudit", "absolute_to_relative", "arm_from_dict", "audit_maps",
    "audit_point", "audit_report", "audit_task", "audit_tasks", "balancing_displacement",
    "best_candidate", "candidate_starts", "case_study", "coin_centre", "coin_solve",
    "com_positions", "condition_holds", "constraint", "constraint_jacobian",
    "eq17_decomposition", "evaluate_fit", "feasible_seeds", "forward_kinematics",
    "grid_scenarios", "inertial_moment", "initial_posture", "jacobian", "joint_positions",
    "kkt_matrix", "kkt_residual", "lagrangian", "lagrangian_derivatives", "lagrangian_hessian",
    "load_arm", "load_urdf", "make_scenario", "min_norm_lever_arm", "moment_coefficients",
    "multiplier_estimate", "multistart_solve", "newton_solve", "newton_solve_batch",
    "null_space_basis", "paper_warm_start", "preset", "preset_names", "random_scenarios",
    "reaches_reference", "reduced_hessian", "reduced_hessian_is_pd", "relative_to_absolute",
    "resolve_arm", "save_arm", "simulate", "solve_with_fallback", "spatial",
    "spatial_coin_solve", "spatial_presets", "spatial_train", "stability_margin", "summarize",
    "sweep", "target_reachable", "tilting_moment", "tilting_moment_direct", "time_call",
    "track", "tracking", "train", "urdf", "warm_starts", "workspace_audit", "workspace_grid",
    "wrap_angle",
]
