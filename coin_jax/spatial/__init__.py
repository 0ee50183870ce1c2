"""Spatial COIN (paper II.F, last paragraph, Fig 7): serial chains of revolute joints in 3-D.

The problem is eq 3 with m = 3: min eta(q) s.t. h(q) = P_d - FK(q) = 0, q the relative joint
angles. Modules, in the order data flows: `chain` (model), `urdf` (chains from URDF files),
`problem` (FK, eta, Lagrangian and its closed-form derivatives), `newton` (KKT Newton within
the joint limits, multistart), `geometry` (COIN centre, ray directions, the yaw + pitch turn),
`atlas` (solved samples over the workspace, for chains without a COIN centre or with joint
limits), `training` (rays or an atlas, and the `SpatialTable`), `top_map` (where a ray
table's over-the-top turn is needed, learned at training), `coin` (the online solve and
its fallback), `sharding` (the same over several devices), `tracking` (trajectories),
`presets`. The names match `coin_jax.planar`'s:
`train`, `coin_solve`, `solve_with_fallback`, `multistart_solve`, `SpatialTable.save` / `load`.
"""

from .chain import MIN_JOINTS, SpatialChain, without_limits
from .coin import METHODS, coin_solve, solve_with_fallback, warm_starts
from .geometry import (X_AXIS, coin_centre, direction, has_coin_centre, pitch_reach,
                       random_targets, rotate_posture, sphere_directions)
from .newton import active_limits, multistart_solve, newton_solve, random_postures
from .presets import (chain_from_planar, spatial11, spatial_preset_descriptions, spatial_presets,
                      turntable_chain)
from .problem import (TippingAxis, axis_rotation, com_positions, constraint, forward_kinematics,
                      joint_axes_world, joint_frames, joint_heights, lagrangian,
                      lagrangian_derivatives,
                      lateral_axis, moment_scale, moment_vector, multiplier_estimate,
                      reduced_hessian_min_eig, target_reachable, tilting_moment, tip_transform)
from .sharding import coin_solve_sharded
from .tracking import Track, circle, line, track, trefoil
from .training import SpatialTable, WarmStartData, default_kind, train
from .urdf import example_robot_urdf, load_urdf

__all__ = [
    "METHODS", "MIN_JOINTS", "X_AXIS", "active_limits", "axis_rotation", "chain_from_planar",
    "circle", "coin_centre", "coin_solve", "coin_solve_sharded", "com_positions", "constraint", "direction",
    "example_robot_urdf", "forward_kinematics", "joint_axes_world", "joint_frames", "joint_heights",
    "lagrangian",
    "lagrangian_derivatives", "lateral_axis", "line", "load_urdf", "moment_scale",
    "moment_vector", "multiplier_estimate", "multistart_solve", "newton_solve", "pitch_reach",
    "random_targets",
    "random_postures", "reduced_hessian_min_eig", "rotate_posture",
    "solve_with_fallback", "spatial11", "spatial_preset_descriptions", "spatial_presets",
    "SpatialChain", "SpatialTable", "sphere_directions", "target_reachable", "tilting_moment",
    "tip_transform", "TippingAxis", "Track", "track", "train", "trefoil", "turntable_chain",
    "warm_starts", "WarmStartData", "without_limits", "default_kind", "has_coin_centre",
]
