"""Closed-loop adaptive manipulation (paper III.B, Fig 8-9) in one `lax.scan` over samples k.

At every force-sensor sample k (period T) the loop
  1. reads the base's acceleration (the IMU, gravity removed) from the bounded-acceleration
     base controller, and the tip load, which ramps up while the object leaves the ground;
  2. shifts the target in the base frame by the base's travel (the object does not move) and
     recomputes the posture with Newton on eq 7 warm-started from the previous sample's
     posture (a warm start by continuation: the target moves a few mm per sample, so 2-3
     iterations suffice; the first posture is the multistart global optimum, `initial_posture`);
  3. estimates link and angle accelerations by finite differences of the sampled postures and
     adds the inertial moments (eq 22-23) to the arm's moment and the base's (eta_b);
  4. evaluates eq 20 with the measured wrench; on a violation (margin < delta_eta) the base's
     commanded position advances by Delta(k-1) - Delta(k) (eq 21, `stability` module), where
     Delta(k) is the load's lever arm about the pivot that would give the margin delta_eta.

Eq 22-23 and the tip wrench do not depend on q once the tip is pinned to the target, so they
shift eta by a constant and leave the argmin of eq 3 unchanged: COIN's posture is the static
optimum and the disturbances enter the condition and Delta. The robot is not simulated after
it tips: `tipped` marks the first sample whose true margin is negative, and the state is
propagated as if the base were held down (so the baseline still reports a whole series).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core.angles import wrap_angle
from ..core.solution import COLD_MU0, SolverOptions, Status
from ..planar.arm import PlanarArm
from ..planar.kinematics import com_positions, forward_kinematics
from ..planar.multistart import multistart_solve
from ..planar.newton import newton_solve
from .stability import (arm_moment, balancing_displacement, base_inertial_moment, base_moment,
                        condition_holds, inertial_moment, planar_to_3d, rod_inertia,
                        second_difference, stability_margin, wrench_moment)

# Newton inside the loop: continuation needs few iterations; the cap bounds a vmapped lane.
# the barrier of its measurements (docs/adaptive.md); WARM_MU0 is not measured in the loop
LOOP_OPTIONS = SolverOptions(tol=1e-10, max_iter=12, max_step=0.5, mu0=COLD_MU0)


@dataclasses.dataclass(frozen=True)
class Scenario:
    """What a what-if sweep varies; every field is an array (leading axes = scenarios)."""

    load_mass: jax.Array    # full tip load once the object is off the ground, kg
    ramp_time: jax.Array    # time for the load to ramp from 0 to load_mass, s
    base_mass: jax.Array    # M0, kg
    delta_eta: jax.Array    # eq 20 safety margin, kg m
    force_noise: jax.Array  # std of the force sensor's vertical reading, kg-force
    max_accel: jax.Array    # the base's acceleration bound, m/s^2
    seed: jax.Array         # sensor-noise stream (int)


jax.tree_util.register_dataclass(
    Scenario, data_fields=[f.name for f in dataclasses.fields(Scenario)], meta_fields=[])


@dataclasses.dataclass(frozen=True)
class Case:
    """The robot and the task: arm, base geometry, object; sampling (static)."""

    arm: PlanarArm
    base_com: jax.Array     # (2,) base centre of mass in the arm frame, m
    pivot: jax.Array        # (2,) front contact (tipping axis) in the arm frame, m
    target: jax.Array       # (2,) grasp point of the object in the arm frame at t = 0, m
    period: float = 0.02    # T, s
    steps: int = 250        # samples simulated
    max_speed: float = 0.5  # base speed bound, m/s
    servo_time: float = 0.1  # time constant of the base servo near its goal, s


jax.tree_util.register_dataclass(
    Case, data_fields=["arm", "base_com", "pivot", "target"],
    meta_fields=["period", "steps", "max_speed", "servo_time"])


def case_study() -> tuple[Case, Scenario]:
    """Fig 9's case study: a 3-link arm on a mobile base lifts a 35 kg tip load in 3 s.

    The paper gives no parameters; these are ours. Arm: l = [0.6, 0.5, 0.4] m,
    M = [5, 3, 2] kg, COMs mid-link, rods (the `planar3` preset), its base joint 0.65 m above
    the ground. Base: M0 = 60 kg, COM 0.3 m behind and 0.45 m below the arm's joint; front
    wheel contact (tipping axis) 0.1 m ahead of the joint, on the ground. The "inadequate
    posture": the base stopped with the object's handle 1.3 m ahead of the joint and 0.1 m
    above the ground (88 % of the reach). Safety margin delta_eta = 5 kg m; base acceleration
    <= 1.5 m/s^2, speed <= 0.5 m/s; 50 Hz sensing; 5 s simulated (3 s ramp + 2 s of hold).
    """
    arm = PlanarArm.create([0.6, 0.5, 0.4], [5.0, 3.0, 2.0], name="planar3")
    case = Case(arm, jnp.array([-0.3, -0.45]), jnp.array([0.1, -0.65]), jnp.array([1.3, -0.55]))
    scenario = make_scenario(load_mass=35.0, ramp_time=3.0, base_mass=60.0, delta_eta=5.0,
                             force_noise=0.0, max_accel=1.5, seed=0)
    return case, scenario


def make_scenario(**fields) -> Scenario:
    """A Scenario from numbers or arrays (all broadcast to one shape)."""
    names = [f.name for f in dataclasses.fields(Scenario)]
    missing = set(names) - set(fields)
    if missing:
        raise ValueError(f"scenario: missing fields {sorted(missing)}")
    arrays = jnp.broadcast_arrays(*(jnp.asarray(fields[k], dtype=float) for k in names[:-1]))
    seed = jnp.broadcast_to(jnp.asarray(fields["seed"], dtype=jnp.int32), arrays[0].shape)
    return Scenario(*arrays, seed)


class Trajectory(NamedTuple):
    """Per-sample record of a closed-loop run; leading axes: scenarios, then samples k."""

    time: jax.Array          # t_k = k T, s
    load: jax.Array          # true tip load, kg
    margin: jax.Array        # true eq 20 margin (stabilising - tilting), kg m
    violated: jax.Array      # the measured margin broke eq 20 (margin < delta_eta)
    base_x: jax.Array        # base travel from its start, m
    base_accel: jax.Array    # the IMU's a_b, m/s^2
    lever_target: jax.Array  # Delta(k): the balancing lever arm of the load about the pivot, m
    q: jax.Array             # (..., n) absolute link angles (continuous), rad
    status: jax.Array        # Newton `Status` of the posture update


class Summary(NamedTuple):
    """Scalars per run (vmappable reduction of a Trajectory)."""

    travel: jax.Array        # total base displacement, m
    min_margin: jax.Array    # kg m
    final_margin: jax.Array  # kg m
    tipped: jax.Array        # some sample had a negative true margin
    tip_time: jax.Array      # first such t_k, s (NaN when upright)
    first_violation: jax.Array  # first t_k with a violation, s (NaN when none)
    solver_failures: jax.Array  # samples whose Newton update did not converge


class _Carry(NamedTuple):
    x: jax.Array         # base position, m
    v: jax.Array         # base velocity, m/s
    command: jax.Array   # commanded base position, m
    q1: jax.Array        # q_{k-1}
    q2: jax.Array        # q_{k-2}
    lam: jax.Array       # multipliers of q_{k-1}
    lever: jax.Array     # Delta(k-1), m


def load_profile(t, scenario: Scenario):
    """Tip load (kg) while the object leaves the ground: a linear ramp to load_mass."""
    return scenario.load_mass * jnp.clip(t / scenario.ramp_time, 0.0, 1.0)


def base_acceleration(error, velocity, max_accel, max_speed, servo_time, period):
    """Bounded-acceleration position servo: track the speed sign(e) min(v_max,
    sqrt(2 a_max |e|), |e| / servo_time) with |a| <= a_max. The braking curve sqrt(2 a |e|)
    alone chatters at +-a_max around the goal once sampled; the linear zone settles it."""
    e = jnp.abs(error)
    v_goal = jnp.sign(error) * jnp.minimum(jnp.minimum(max_speed, jnp.sqrt(2 * max_accel * e)),
                                           e / servo_time)
    return jnp.clip((v_goal - velocity) / period, -max_accel, max_accel)


def _margin(case: Case, scenario: Scenario, q, q1, q2, a_b, weight):
    """Eq 20 margin at posture q with inertial terms (eq 22-23) and a vertical tip weight."""
    arm, T = case.arm, case.period
    coms = com_positions(arm, q)
    a_g = second_difference(coms, com_positions(arm, q1), com_positions(arm, q2), T)
    a_base = jnp.stack([a_b, jnp.zeros_like(a_b)])
    eta_ext = inertial_moment(arm.link_masses, rod_inertia(arm.link_masses, arm.link_lengths),
                              coms, case.pivot, a_g, a_base, second_difference(q, q1, q2, T))
    eta_b = base_inertial_moment(scenario.base_mass, case.base_com, case.pivot, a_base)
    tip = forward_kinematics(arm, q)
    force_0 = jnp.stack([0.0, -weight, 0.0])
    force_n = planar_to_3d(jnp.stack([-weight * jnp.sin(q[-1]), -weight * jnp.cos(q[-1])]))
    margin = stability_margin(base_moment(scenario.base_mass, case.base_com, case.pivot, eta_b),
                              arm_moment(arm.link_masses, coms, case.pivot, eta_ext),
                              wrench_moment(tip, case.pivot, q[-1], force_n))
    return margin, tip, force_0


def _step(case: Case, scenario: Scenario, adapt: bool, carry: _Carry, k):
    T = case.period
    t = k * T
    a_b = base_acceleration(carry.command - carry.x, carry.v, scenario.max_accel,
                            case.max_speed, case.servo_time, T)
    # COIN: the object is fixed, so in the base frame the target moves back by the travel
    target = case.target - jnp.stack([carry.x, 0.0])
    sol = newton_solve(case.arm, target, carry.q1, carry.lam, LOOP_OPTIONS)
    ok = sol.status == Status.CONVERGED
    q = jnp.where(ok, carry.q1 + wrap_angle(sol.q - carry.q1), carry.q1)  # keep continuity
    lam = jnp.where(ok, sol.lam, carry.lam)
    load = load_profile(t, scenario)
    noise = scenario.force_noise * jax.random.normal(
        jax.random.fold_in(jax.random.PRNGKey(scenario.seed), k), dtype=q.dtype)
    measured = load + noise
    margin, _, _ = _margin(case, scenario, q, carry.q1, carry.q2, a_b, load)
    margin_m, tip, force_m = _margin(case, scenario, q, carry.q1, carry.q2, a_b, measured)
    # eq 21 by the scalar balance about the tipping axis: Delta(k) = lever arm x giving
    # margin = delta_eta with the arm's moment held fixed
    lever = tip[0] - case.pivot[0] - balancing_displacement(margin_m, scenario.delta_eta,
                                                            force_m)
    violated = ~condition_holds(margin_m, scenario.delta_eta)
    step = jnp.maximum(carry.lever - lever, 0.0)  # move forward only: Delta(k-1) - Delta(k)
    step = jnp.where(jnp.isfinite(step), step, 0.0)  # Delta(-1) = inf: no history yet
    command = carry.command + (step if adapt else 0.0) * violated
    v = carry.v + a_b * T  # semi-implicit Euler over [t_k, t_k+1]
    new = _Carry(carry.x + v * T, v, command, q, carry.q1, lam, lever)
    return new, Trajectory(t, load, margin, violated, carry.x, a_b, lever, q, sol.status)


@jax.jit(static_argnames=("adapt",))
def simulate(case: Case, scenario: Scenario, q0, adapt: bool = True) -> Trajectory:
    """One closed-loop run from the posture q0 (n,) at rest; vmap over scenarios."""
    lam0 = newton_solve(case.arm, case.target, q0, jnp.zeros(2), LOOP_OPTIONS).lam
    zero = jnp.zeros((), q0.dtype)
    carry = _Carry(zero, zero, zero, q0, q0, lam0, jnp.asarray(jnp.inf, q0.dtype))
    _, traj = jax.lax.scan(lambda c, k: _step(case, scenario, adapt, c, k), carry,
                           jnp.arange(case.steps))
    return traj


def summarize(traj: Trajectory) -> Summary:
    """Reduce one run (samples on the last axis of every field but q); vmappable."""
    def first_time(mask):
        return jnp.where(jnp.any(mask), traj.time[jnp.argmax(mask)], jnp.nan)
    tipped = traj.margin < 0
    return Summary(traj.base_x[-1] - traj.base_x[0], jnp.min(traj.margin), traj.margin[-1],
                   jnp.any(tipped), first_time(tipped), first_time(traj.violated),
                   jnp.sum(traj.status != Status.CONVERGED))


@jax.jit(static_argnames=("adapt",))
def sweep(case: Case, scenarios: Scenario, q0, adapt: bool = True) -> Summary:
    """Summaries of a batch of scenarios (leading axis) in one vmapped call."""
    return jax.vmap(lambda s: summarize(simulate(case, s, q0, adapt)))(scenarios)


def initial_posture(case: Case, n_seeds: int = 256):
    """The global optimum (multistart) for the first target: the posture the robot holds
    when the load starts. Raises ValueError when the target is not reachable."""
    sol = multistart_solve(case.arm, np.asarray(case.target)[None], n_seeds=n_seeds)
    if int(sol.status[0]) != Status.CONVERGED:
        raise ValueError(f"target: no posture reaches {np.asarray(case.target).tolist()} "
                         f"({Status(int(sol.status[0])).label})")
    return jnp.asarray(sol.q[0])


def random_scenarios(base: Scenario, n: int, seed: int = 0, load=(20.0, 50.0),
                     ramp=(1.5, 5.0), base_mass=(45.0, 80.0), delta_eta=(1.0, 5.0),
                     force_noise=(0.0, 2.0)) -> Scenario:
    """n scenarios with load, ramp time, base mass, margin and sensor noise drawn uniformly
    from the given ranges (the other fields from `base`)."""
    rng = np.random.default_rng(seed)
    draw = lambda lo_hi: rng.uniform(*lo_hi, n)  # noqa: E731
    return make_scenario(load_mass=draw(load), ramp_time=draw(ramp),
                         base_mass=draw(base_mass), delta_eta=draw(delta_eta),
                         force_noise=draw(force_noise),
                         max_accel=np.full(n, float(base.max_accel)), seed=np.arange(n))


def grid_scenarios(base, loads, base_masses):
    """The grid load x base mass (flattened, loads varying slowest), the other fields from
    base: a planar `Scenario` or a `mobile.Scenario` (any scenario dataclass pytree with
    load_mass and base_mass)."""
    load, mass = (a.ravel() for a in np.meshgrid(loads, base_masses, indexing="ij"))
    wide = jax.tree_util.tree_map(lambda a: jnp.full(load.size, a, jnp.result_type(a)), base)
    return dataclasses.replace(wide, load_mass=jnp.asarray(load, wide.load_mass.dtype),
                               base_mass=jnp.asarray(mass, wide.base_mass.dtype))
