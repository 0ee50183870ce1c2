"""Adaptive manipulation (paper Section III): the stability condition and its disturbances
(`stability`, eq 20-23) and the closed loop of Fig 8 (`closed_loop`), for planar arms."""

from .closed_loop import (Case, Scenario, Summary, Trajectory, case_study, grid_scenarios,
                          initial_posture, make_scenario, random_scenarios, simulate, summarize,
                          sweep)
from .stability import (balancing_displacement, condition_holds, inertial_moment,
                        min_norm_lever_arm, stability_margin)

__all__ = ["Case", "Scenario", "Summary", "Trajectory", "balancing_displacement", "case_study",
           "condition_holds", "grid_scenarios", "inertial_moment", "initial_posture",
           "make_scenario", "min_norm_lever_arm", "random_scenarios", "simulate",
           "stability_margin", "summarize", "sweep"]
