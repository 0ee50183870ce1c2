"""Spatial COIN (paper II.F, last paragraph, Fig 7): serial chains of revolute joints in 3-D.

The problem is eq 3 with m = 3: min eta(q) s.t. h(q) = P_d - FK(q) = 0, q the relative joint
angles. Modules, in the order data flows: `chain` (model), `problem` (FK, eta, Lagrangian and
its closed-form derivatives), `newton` (KKT Newton, multistart), `coin` (training and the
yaw + pitch warm start), `presets`.
"""

from .chain import MIN_JOINTS, SpatialChain
from .coin import (SpatialTable, coin_centre, rotate_posture, spatial_coin_solve, spatial_train,
                   warm_starts)
from .newton import MULTISTART_OPTIONS, multistart_solve, newton_solve, random_postures
from .presets import (chain_from_planar, spatial11, spatial_preset_descriptions, spatial_presets,
                      turntable_chain)
from .problem import (TippingAxis, axis_rotation, com_positions, constraint, forward_kinematics,
                      joint_axes_world, joint_frames, lagrangian, lagrangian_derivatives,
                      lateral_axis, moment_scale, moment_vector, multiplier_estimate,
                      reduced_hessian_min_eig, target_reachable, tilting_moment, tip_transform)

__all__ = [
    "MIN_JOINTS", "MULTISTART_OPTIONS", "SpatialChain", "SpatialTable", "TippingAxis",
    "axis_rotation", "chain_from_planar", "coin_centre", "com_positions", "constraint",
    "forward_kinematics", "joint_axes_world", "joint_frames", "lagrangian",
    "lagrangian_derivatives", "lateral_axis", "moment_scale", "moment_vector",
    "multiplier_estimate", "multistart_solve", "newton_solve", "random_postures",
    "reduced_hessian_min_eig", "rotate_posture", "spatial11", "spatial_coin_solve",
    "spatial_preset_descriptions", "spatial_presets", "spatial_train", "target_reachable",
    "tilting_moment", "tip_transform", "turntable_chain", "warm_starts",
]
