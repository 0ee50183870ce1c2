"""Tip-over of a mobile manipulator in 3-D (paper Section III beyond one tipping axis).

`support`: the support polygon in the floor plane, the stability margin over each of its
edges (eq 20 generalised), and the smallest base move that restores every margin (eq 21
generalised). `closed_loop`: the Fig 8 loop with a 3-D tip load, base repositioning in the
floor plane and the inertial terms of eq 22-23 in 3-D, in one `lax.scan`, vmapped over
what-if scenarios. `maxmin`: the posture that maximises the smallest margin over every edge
(the epigraph by the interior point), optionally above the floor. The arm is any
`spatial.SpatialChain` whose base carries the rest of the robot (`base_mass`, `base_com`);
`robot` builds one, with its support polygon, from a URDF and a robot file (JSON);
docs/mobile.md.
"""

from .closed_loop import (Case, Scenario, Summary, Trajectory, centre_of_mass, initial_posture,
                          inertial_loads, load_force, make_scenario, margins, random_scenarios,
                          simulate, summarize, sweep, zero_moment_point)
from .maxmin import (MAXMIN_OPTIONS, MaxMinSolution, best_maxmin, edge_margins,
                     maxmin_multistart, maxmin_solve)
from .robot import Robot, load_robot, robot_from_dict
from .support import (Stability, SupportPolygon, convex_hull, edge_axes, edge_moments,
                      margin_shift, repositioning, stability, support_polygon, weight_margins)

__all__ = [
    "MAXMIN_OPTIONS", "MaxMinSolution", "best_maxmin", "edge_margins", "maxmin_multistart",
    "maxmin_solve",
    "Case", "Robot", "Scenario", "Stability", "Summary", "SupportPolygon", "Trajectory",
    "centre_of_mass", "convex_hull", "edge_axes", "edge_moments", "inertial_loads",
    "initial_posture", "load_force", "load_robot", "make_scenario", "margin_shift", "margins",
    "random_scenarios", "repositioning", "robot_from_dict", "simulate", "stability",
    "summarize", "support_polygon", "sweep", "weight_margins", "zero_moment_point",
]
