"""coin_jax: the COIN algorithm (Circles of Initialization) in JAX.

Globally optimal, tip-over-aware postures for redundant planar and spatial arms (URDF robots
included), solved in batches. Layout: `core` (status codes, options, fits, interior point,
batching, table files), `planar` and `spatial` (one vocabulary: `train`, `coin_solve`,
`solve_with_fallback`, `multistart_solve`), `adaptive` (Section III, one tipping axis),
`mobile` (Section III over a support polygon, in 3-D), `cli`; `plotting` is
imported only by the command line and the notebooks. The solvers at this top level take a
planar or a spatial arm alike (`api`); the planar model functions are here too, the spatial
ones in `coin_jax.spatial`.

The library never changes JAX's global configuration; enable float64 yourself with
`jax.config.update("jax_enable_x64", True)` (the CLI does).
"""

from . import adaptive, mobile, planar, spatial
from .adaptive import (Case, Scenario, Summary, Trajectory, balancing_displacement, case_study,
                       condition_holds, grid_scenarios, inertial_moment, initial_posture,
                       make_scenario, min_norm_lever_arm, random_scenarios, simulate,
                       stability_margin, summarize, sweep)
from .api import (active_limits, coin_solve, load_table, multistart_solve, solve_with_fallback,
                  train, without_limits)
from .core.angles import wrap_angle
from .core.fallback import SolvePath
from .core.fits import PolyFit, evaluate_fit
from .core.precision import FLOAT32_TOL, float32_options, options_for_dtype
from .core.selection import best_candidate, best_of, reaches_reference
from .core.solution import COLD_MU0, STATUS_LABELS, WARM_MU0, Solution, SolverOptions, Status
from .core.timing import time_call
from .planar import (Base, PlanarArm, TrainingTable, absolute_to_relative, arm_from_dict,
                     candidate_starts, com_positions, constraint, feasible_seeds,
                     forward_kinematics, jacobian, joint_positions, kkt_residual, lagrangian,
                     lagrangian_derivatives, load_arm, moment_coefficients, multiplier_estimate,
                     newton_solve, newton_solve_batch, paper_warm_start, preset, preset_names,
                     reduced_hessian_is_pd, relative_to_absolute, save_arm, target_reachable,
                     tilting_moment, tilting_moment_direct, warm_starts)
from .planar.audit import (FRONT_DOMAIN_DEG, Eq17, PointAudit, TaskAudit, WorkspaceAudit,
                           audit_maps, audit_point, audit_report, audit_task, audit_tasks,
                           constraint_jacobian, eq17_decomposition, kkt_matrix,
                           lagrangian_hessian, null_space_basis, reduced_hessian,
                           workspace_audit, workspace_grid)
from .planar.implicit import coin_solve_differentiable, implicit_solution, solve_differentiable
from .core.sharding import resolve_devices
from .planar.sharding import coin_solve_sharded, multistart_solve_sharded
from .spatial import SpatialChain, SpatialTable, TippingAxis, load_urdf, track

__version__ = "0.2.0"

__all__ = [
    "Base", "COLD_MU0", "Case", "Eq17", "FLOAT32_TOL", "FRONT_DOMAIN_DEG", "PlanarArm",
    "PointAudit", "PolyFit", "STATUS_LABELS", "Scenario", "Solution", "SolvePath",
    "SolverOptions", "SpatialChain", "SpatialTable", "Status", "Summary", "TaskAudit",
    "TippingAxis", "TrainingTable", "Trajectory", "WARM_MU0", "WorkspaceAudit",
    "absolute_to_relative", "active_limits",
    "adaptive", "arm_from_dict", "audit_maps", "audit_point", "audit_report", "audit_task",
    "audit_tasks", "balancing_displacement", "best_candidate", "best_of", "candidate_starts",
    "case_study", "coin_solve", "coin_solve_differentiable", "coin_solve_sharded",
    "com_positions", "condition_holds", "constraint", "constraint_jacobian",
    "eq17_decomposition", "evaluate_fit", "feasible_seeds", "float32_options",
    "forward_kinematics", "grid_scenarios", "implicit_solution", "inertial_moment",
    "initial_posture", "jacobian", "joint_positions", "kkt_matrix", "kkt_residual",
    "lagrangian", "lagrangian_derivatives", "lagrangian_hessian", "load_arm", "load_table",
    "load_urdf", "make_scenario", "min_norm_lever_arm", "moment_coefficients",
    "mobile", "multiplier_estimate", "multistart_solve", "multistart_solve_sharded", "newton_solve",
    "newton_solve_batch", "null_space_basis", "options_for_dtype", "paper_warm_start",
    "planar", "preset", "preset_names", "random_scenarios", "reaches_reference",
    "reduced_hessian", "reduced_hessian_is_pd", "relative_to_absolute", "resolve_devices",
    "save_arm", "simulate", "solve_differentiable", "solve_with_fallback", "spatial",
    "stability_margin", "summarize", "sweep", "target_reachable", "tilting_moment",
    "tilting_moment_direct", "time_call", "track", "train", "warm_starts", "without_limits",
    "workspace_audit", "workspace_grid", "wrap_angle",
]
