"""Spatial COIN (paper II.F, last paragraph, Fig 7): serial chains of revolute joints in 3-D.

The problem is eq 3 with m = 3: min eta(q) s.t. h(q) = P_d - FK(q) = 0, q the relative joint
angles. Modules, in the order data flows: `chain` (model), `problem` (FK, eta, Lagrangian and
its closed-form derivatives), `newton` (KKT Newton, multistart), `coin` (training along
rays, the yaw + pitch warm start, the fallback), `presets`, `table_file`.
"""

from .chain import MIN_JOINTS, SpatialChain, without_limits
from .coin import (METHODS, X_AXIS, RayFit, SpatialTable, coin_centre, direction,
                   rotate_posture, sphere_directions, spatial_coin_solve,
                   spatial_solve_with_fallback, spatial_train, warm_starts)
from .newton import (MULTISTART_OPTIONS, active_limits, multistart_solve, newton_solve,
                     random_postures)
from .presets import (chain_from_planar, spatial11, spatial_preset_descriptions, spatial_presets,
                      turntable_chain)
from .problem import (TippingAxis, axis_rotation, com_positions, constraint, forward_kinematics,
                      joint_axes_world, joint_frames, lagrangian, lagrangian_derivatives,
                      lateral_axis, moment_scale, moment_vector, multiplier_estimate,
                      reduced_hessian_min_eig, target_reachable, tilting_moment, tip_transform)
from .table_file import load_spatial_table, save_spatial_table

__all__ = [
    "METHODS", "MIN_JOINTS", "MULTISTART_OPTIONS", "X_AXIS", "active_limits", "axis_rotation",
    "chain_from_planar", "coin_centre", "com_positions", "constraint", "direction",
    "forward_kinematics", "joint_axes_world", "joint_frames", "lagrangian",
    "lagrangian_derivatives", "lateral_axis", "load_spatial_table", "moment_scale",
    "moment_vector", "multiplier_estimate", "multistart_solve", "newton_solve",
    "random_postures", "RayFit", "reduced_hessian_min_eig", "rotate_posture",
    "save_spatial_table", "spatial11", "spatial_coin_solve", "spatial_preset_descriptions",
    "spatial_presets", "spatial_solve_with_fallback", "spatial_train", "SpatialChain",
    "SpatialTable", "sphere_directions", "target_reachable", "tilting_moment", "tip_transform",
    "TippingAxis", "turntable_chain", "warm_starts", "without_limits",
]
