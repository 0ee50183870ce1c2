"""Section III in space: the closed loop of Fig 8 for a mobile manipulator with a support
polygon, a 3-D load at the tip, and base moves in the floor plane, in one `lax.scan`.

At every force-sensor sample k (period T) the loop
  1. reads the base's acceleration a_b (the IMU, in the floor plane) from a bounded-
     acceleration servo towards the commanded base position, and the tip load, ramping up
     while the object leaves the ground, pulling along the scenario's direction;
  2. shifts the target in the robot frame by the base's travel (the object does not move) and
     recomputes the posture by Newton on eq 7 warm-started from the previous posture
     (continuation), minimising the tilting moment about the edge that was critical, every
     joint origin above the floor (`spatial.newton_solve(floor=)`); an update that moves a
     joint by more than `Case.max_joint_step` (inf by default) is cut to it
     (`bounded_update`): where a joint lands on the floor the constrained optimum itself can
     move 0.15 rad in one sample (docs/mobile.md);
  3. estimates the links' linear and angular accelerations by finite differences of the
     sampled postures and adds their d'Alembert forces and moments (eq 22-23, in 3-D, the
     links' inertia tensors from the URDF) and the base's to the moments over every edge;
  4. evaluates eq 20 over every edge with the measured load; where the smallest margin is
     below delta_eta and the commanded position would not restore it either, the command
     becomes the current position plus the smallest displacement that restores every margin
     to delta_eta (eq 21 generalised, `support.repositioning`).
The record includes the whole robot's centre of mass and the zero-moment point (where the
horizontal moment of gravity, the inertial forces and the load vanishes on the floor).
As in the planar loop, the robot is not simulated after it tips: `tipped` marks the first
sample with a negative true margin and the state is propagated as if it were held down.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..adaptive.stability import GRAVITY, second_difference
from ..core.angles import wrap_angle
from ..core.batching import rarely
from ..core.interior import free_joints, halve_until
from ..core.solution import COLD_MU0, SolverOptions, Status
from ..spatial.chain import SpatialChain
from ..spatial.newton import multistart_solve, newton_solve
from ..spatial.problem import (com_positions, forward_kinematics, joint_frames, joint_heights,
                               tilting_moment)
from .support import (UP, SupportPolygon, edge_axes, edge_moments, margin_shift,
                      repositioning)

# a warm start on an active joint limit is moved inside and re-enters the barrier: 14
# iterations for TIAGo's arm at a shoulder limit, so 12 (enough without limits) is not. A
# larger cap (80) lets an update wander to another branch of optima, a jump of the posture
# whose finite-difference inertial loads are spurious: a failed update holds the posture
# the barrier of its measurements (docs/mobile.md); WARM_MU0 is not measured in the loop
LOOP_OPTIONS = SolverOptions(tol=1e-10, max_iter=30, max_step=0.5, mu0=COLD_MU0)
MAX_JOINT_STEP = float("inf")


@dataclasses.dataclass(frozen=True)
class Scenario:
    """What a what-if sweep varies; every field is an array (leading axes = scenarios)."""

    load_mass: jax.Array    # full tip load once the object is off the ground, kg
    ramp_time: jax.Array    # time for the load to ramp from 0 to load_mass, s
    base_mass: jax.Array    # the robot's mass off the arm (base, torso, head: the chain's base), kg
    delta_eta: jax.Array    # eq 20 safety margin, kg m
    force_noise: jax.Array  # std of the force sensor's reading, kg-force
    max_accel: jax.Array    # the base's acceleration bound, m/s^2
    pull_tilt: jax.Array    # angle of the load from the vertical, rad (0: a plain weight)
    pull_azimuth: jax.Array  # its horizontal direction, rad from x towards z
    seed: jax.Array         # sensor-noise stream (int)


jax.tree_util.register_dataclass(
    Scenario, data_fields=[f.name for f in dataclasses.fields(Scenario)], meta_fields=[])


def make_scenario(**fields) -> Scenario:
    """A Scenario from numbers or arrays (all broadcast to one shape)."""
    names = [f.name for f in dataclasses.fields(Scenario)]
    missing, unknown = set(names) - set(fields), set(fields) - set(names)
    if missing or unknown:
        raise ValueError(f"scenario: missing fields {sorted(missing)}, unknown {sorted(unknown)}")
    arrays = jnp.broadcast_arrays(*(jnp.asarray(fields[k], dtype=float) for k in names[:-1]))
    seed = jnp.broadcast_to(jnp.asarray(fields["seed"], dtype=jnp.int32), arrays[0].shape)
    return Scenario(*arrays, seed)


@dataclasses.dataclass(frozen=True)
class Case:
    """The robot and the task: the arm in the robot frame (its base carrying the rest of the
    robot), the support polygon in the same frame, the object; sampling (static)."""

    arm: SpatialChain
    support: SupportPolygon
    target: jax.Array        # (3,) grasp point of the object in the robot frame at t = 0, m
    period: float = 0.02     # T, s
    steps: int = 250         # samples simulated
    max_speed: float = 0.5   # base speed bound, m/s
    servo_time: float = 0.1  # time constant of the base servo near its goal, s
    options: SolverOptions = LOOP_OPTIONS  # Newton's for each posture update
    max_joint_step: float = MAX_JOINT_STEP  # largest change of a joint per sample, rad


jax.tree_util.register_dataclass(
    Case, data_fields=["arm", "support", "target"],
    meta_fields=["period", "steps", "max_speed", "servo_time", "options", "max_joint_step"])


class Trajectory(NamedTuple):
    """Per-sample record of a run; leading axes: scenarios, then samples k."""

    time: jax.Array        # t_k, s
    load: jax.Array        # true tip load, kg
    margins: jax.Array     # (..., K) true eq 20 margin over every edge, kg m
    critical: jax.Array    # the edge of the smallest margin
    violated: jax.Array    # the measured smallest margin broke eq 20
    base: jax.Array        # (..., 2) base travel (x, z) from its start, m
    base_accel: jax.Array  # (..., 2) the IMU's a_b, m/s^2
    com: jax.Array         # (..., 3) the robot's centre of mass (load excluded), robot frame
    zmp: jax.Array         # (..., 2) zero-moment point on the floor (x, z), robot frame
    q: jax.Array           # (..., n) joint angles, rad
    status: jax.Array      # Newton `Status` of the posture update
    limited: jax.Array     # the update moved a joint by more than max_joint_step: cut short


class Summary(NamedTuple):
    """Scalars per run (a vmappable reduction of a Trajectory)."""

    travel: jax.Array           # |base travel|, m
    min_margin: jax.Array       # kg m, over every edge and sample
    final_margin: jax.Array     # kg m
    tipped: jax.Array           # some sample had a negative true margin
    tip_time: jax.Array         # first such t_k, s (NaN when upright)
    tip_edge: jax.Array         # the edge it tips over (-1 when upright)
    first_violation: jax.Array  # first t_k with a violation, s (NaN when none)
    solver_failures: jax.Array  # samples whose Newton update did not converge


class _Carry(NamedTuple):
    x: jax.Array         # (2,) base position, m
    v: jax.Array         # (2,) base velocity, m/s
    command: jax.Array   # (2,) commanded base position, m
    q1: jax.Array        # q_{k-1}
    q2: jax.Array        # q_{k-2}
    lam: jax.Array       # multipliers of q_{k-1}
    critical: jax.Array  # the critical edge at k-1


def load_force(load, scenario: Scenario):
    """The load's force at the tip, kg-force (3,): `load` kg pulling along the scenario's
    direction (a weight when pull_tilt = 0)."""
    t, a = scenario.pull_tilt, scenario.pull_azimuth
    return load * jnp.stack([jnp.sin(t) * jnp.cos(a), -jnp.cos(t), jnp.sin(t) * jnp.sin(a)])


def base_acceleration(error, velocity, max_accel, max_speed, servo_time, period):
    """Bounded-acceleration position servo in the floor plane (the planar loop's, along the
    error): track the speed min(v_max, sqrt(2 a_max |e|), |e| / servo_time) towards the goal
    with |a| <= a_max."""
    e = jnp.linalg.norm(error)
    unit = error / jnp.where(e > 0, e, 1.0)
    v_goal = unit * jnp.minimum(jnp.minimum(max_speed, jnp.sqrt(2 * max_accel * e)),
                                e / servo_time)
    a = (v_goal - velocity) / period
    norm = jnp.linalg.norm(a)
    return a * jnp.minimum(1.0, max_accel / jnp.where(norm > 0, norm, 1.0))


def _floor(v2):
    """(..., 2) floor-plane vector (x, z) -> (..., 3)."""
    return jnp.stack([v2[..., 0], jnp.zeros_like(v2[..., 0]), v2[..., 1]], -1)


def _angular_velocity(rots, rots_prev, period):
    """World angular velocities (n, 3) from two samples of the link rotations (n, 3, 3):
    the skew part of R_k R_{k-1}^T, exact to first order in the step."""
    d = jnp.einsum("nij,nkj->nik", rots, rots_prev)
    return jnp.stack([d[:, 2, 1] - d[:, 1, 2], d[:, 0, 2] - d[:, 2, 0],
                      d[:, 1, 0] - d[:, 0, 1]], -1) / (2 * period)


def inertial_loads(chain: SpatialChain, q, q1, q2, base_accel, period):
    """Eq 22-23 in 3-D: the d'Alembert forces (N + 1, 3) at the points (N + 1, 3) (the links'
    COMs, then the base's COM) and the links' moments (3,), normalised by g (kg-force,
    kg m): -M_i (a_Gi + a_b) / g, -M0 a_b / g and -sum_i I_Gi alpha_i / g, with a_Gi and
    alpha_i from the sampled postures (`second_difference`; the angular acceleration from two
    successive angular velocities of the link frames)."""
    coms = com_positions(chain, q)
    a_g = second_difference(coms, com_positions(chain, q1), com_positions(chain, q2), period)
    a_b = _floor(base_accel)
    forces = jnp.concatenate([-chain.link_masses[:, None] * (a_g + a_b),
                              -chain.base_mass * a_b[None]]) / GRAVITY
    points = jnp.concatenate([coms, chain.base_com[None]])
    rots = [joint_frames(chain, x)[0] for x in (q, q1, q2)]
    alpha = (_angular_velocity(rots[0], rots[1], period)
             - _angular_velocity(rots[1], rots[2], period)) / period
    inertia_world = jnp.einsum("nij,njk,nlk->nil", rots[0], chain.link_inertias, rots[0])
    moment = -jnp.sum(jnp.einsum("nij,nj->ni", inertia_world, alpha), 0) / GRAVITY
    return forces, points, moment


def margins(case: Case, q, force, inertial=None):
    """Eq 20 over every edge (K,), kg m: minus the moment tipping the robot over the edge of
    the weights (arm and base), the tip load `force` (kg-force) and, when given, the
    inertial loads (`inertial_loads`)."""
    axes = edge_axes(case.support)
    loaded = dataclasses.replace(case.arm, tip_force=force)
    out = -jax.vmap(lambda p, d: tilting_moment(loaded, q, type(axes)(p, d)))(*axes)
    if inertial is not None:
        forces, points, moment = inertial
        out = out - edge_moments(case.support, points, forces) - moment @ (-axes.direction.T)
    return out


def centre_of_mass(chain: SpatialChain, q):
    """The robot's centre of mass (3,), load excluded: the base's and every link's."""
    m = jnp.concatenate([chain.base_mass[None], chain.link_masses])
    r = jnp.concatenate([chain.base_com[None], com_positions(chain, q)])
    return jnp.sum(m[:, None] * r, 0) / jnp.sum(m)


def zero_moment_point(chain: SpatialChain, q, force, inertial, floor):
    """The point (x, z) on the floor where the horizontal moment of gravity, the inertial
    loads and the tip load vanishes."""
    forces, points, moment = inertial
    weights = -jnp.concatenate([chain.link_masses, chain.base_mass[None]])[:, None] \
        * jnp.asarray(UP)
    tip = forward_kinematics(chain, q)
    f = jnp.concatenate([forces + weights, force[None]])
    r = jnp.concatenate([points, tip[None]])
    total, m0 = jnp.sum(f, 0), jnp.sum(jnp.cross(r, f), 0) + moment
    return jnp.stack([(m0[2] + floor * total[0]) / total[1],
                      (floor * total[2] - m0[0]) / total[1]])


def bounded_update(chain: SpatialChain, q_prev, q_new, bound, floor):
    """The posture update from q_prev to q_new (n,) with no joint moving by more than
    `bound` rad (unlimited joints the short way round): beyond it the step is scaled down to
    the bound, then halved until every joint origin is above `floor` (the straight line in
    joint space is not above it everywhere). Returns the posture and whether it was cut."""
    free = free_joints(chain.joint_limits)
    d = jnp.where(free, wrap_angle(q_new - q_prev), q_new - q_prev)
    largest = jnp.max(jnp.abs(d))
    s = jnp.minimum(1.0, bound / jnp.maximum(largest, jnp.finfo(d.dtype).tiny))
    cut = s < 1
    # an uncut update is q_new itself (above the floor): no kinematics on the loop's hot path
    s = rarely(cut, lambda s, q_prev, d: halve_until(
        s, lambda a: jnp.all(joint_heights(chain, q_prev + a * d) > floor)), s, s, q_prev, d)
    q = q_prev + s * d
    return jnp.where(cut, jnp.where(free, wrap_angle(q), q), q_new), cut


def _step(case: Case, scenario: Scenario, adapt, carry: _Carry, k):
    T = case.period
    t = k * T
    axes = edge_axes(case.support)
    a_b = base_acceleration(carry.command - carry.x, carry.v, scenario.max_accel,
                            case.max_speed, case.servo_time, T)
    target = case.target - _floor(carry.x)  # the object is fixed; the robot moved
    axis = jax.tree_util.tree_map(lambda a: a[carry.critical], axes)
    floor = case.support.floor  # no joint through the floor
    sol = newton_solve(case.arm, target, carry.q1, carry.lam, case.options, axis, floor)
    # the warm multipliers can lead the interior point astray where limits become active
    # (singular on TIAGo's arm at sample 100 of the default run); cold ones from the same
    # posture then usually converge
    sol = jax.lax.cond(sol.status == Status.CONVERGED, lambda: sol,
                       lambda: newton_solve(case.arm, target, carry.q1, jnp.zeros_like(carry.lam),
                                            case.options, axis, floor))
    ok = sol.status == Status.CONVERGED
    q, cut = bounded_update(case.arm, carry.q1, jnp.where(ok, sol.q, carry.q1),
                            case.max_joint_step, case.support.floor)
    lam = jnp.where(ok, sol.lam, carry.lam)
    load = scenario.load_mass * jnp.clip(t / scenario.ramp_time, 0.0, 1.0)
    noise = scenario.force_noise * jax.random.normal(
        jax.random.fold_in(jax.random.PRNGKey(scenario.seed), k), dtype=q.dtype)
    inertial = inertial_loads(case.arm, q, carry.q1, carry.q2, a_b, T)
    true = margins(case, q, load_force(load, scenario), inertial)
    measured_force = load_force(load + noise, scenario)
    measured = margins(case, q, measured_force, inertial)
    violated = jnp.min(measured) < scenario.delta_eta
    shift = margin_shift(measured_force, case.support)
    move = repositioning(measured, shift, scenario.delta_eta)
    # re-plan only where the base, once at its current command, would still violate eq 20
    short = jnp.min(measured + shift @ (carry.command - carry.x)) < scenario.delta_eta
    replan = violated & short & jnp.all(jnp.isfinite(move)) & adapt
    command = jnp.where(replan, carry.x + move, carry.command)
    v = carry.v + a_b * T  # semi-implicit Euler over [t_k, t_k+1]
    critical = jnp.argmin(measured)
    new = _Carry(carry.x + v * T, v, command, q, carry.q1, lam, critical)
    record = Trajectory(t, load, true, jnp.argmin(true), violated, carry.x, a_b,
                        centre_of_mass(case.arm, q),
                        zero_moment_point(case.arm, q, load_force(load, scenario), inertial,
                                          case.support.floor), q, sol.status, cut)
    return new, record


def _with_base_mass(case: Case, scenario: Scenario) -> Case:
    return dataclasses.replace(case, arm=dataclasses.replace(case.arm,
                                                             base_mass=scenario.base_mass))


@jax.jit
def simulate(case: Case, scenario: Scenario, q0, adapt=True) -> Trajectory:
    """One closed-loop run from the posture q0 (n,) at rest; vmap over scenarios. `adapt`
    (repositioning on or off) is traced: one compilation serves both runs."""
    case = _with_base_mass(case, scenario)
    axes = edge_axes(case.support)
    critical = jnp.argmin(margins(case, q0, jnp.zeros(3, q0.dtype)))
    axis = jax.tree_util.tree_map(lambda a: a[critical], axes)
    lam0 = newton_solve(case.arm, case.target, q0, jnp.zeros(3, q0.dtype), case.options,
                        axis, case.support.floor).lam
    zero = jnp.zeros(2, q0.dtype)
    carry = _Carry(zero, zero, zero, q0, q0, lam0, critical)
    _, traj = jax.lax.scan(lambda c, k: _step(case, scenario, adapt, c, k), carry,
                           jnp.arange(case.steps))
    return traj


def summarize(traj: Trajectory) -> Summary:
    """Reduce one run; vmappable."""
    def first_time(mask):
        return jnp.where(jnp.any(mask), traj.time[jnp.argmax(mask)], jnp.nan)
    smallest = jnp.min(traj.margins, -1)
    tipped = smallest < 0
    first = jnp.argmax(tipped)
    return Summary(jnp.linalg.norm(traj.base[-1] - traj.base[0]), jnp.min(smallest),
                   smallest[-1], jnp.any(tipped), first_time(tipped),
                   jnp.where(jnp.any(tipped), traj.critical[first], -1),
                   first_time(traj.violated), jnp.sum(traj.status != Status.CONVERGED))


@jax.jit
def sweep(case: Case, scenarios: Scenario, q0, adapt=True) -> Summary:
    """Summaries of a batch of scenarios (leading axis) in one vmapped call."""
    return jax.vmap(lambda s: summarize(simulate(case, s, q0, adapt)))(scenarios)


def initial_posture(case: Case, n_seeds: int = 128, seed: int = 0):
    """The global optimum (multistart) for the first target about the edge that is critical
    without a load, every joint above the floor: the posture the robot holds when the load
    starts. ValueError when no posture reaches the target."""
    floor = float(case.support.floor)
    probe = multistart_solve(case.arm, np.asarray(case.target)[None], n_seeds=n_seeds, seed=seed,
                             floor=floor)
    if int(probe.status[0]) != Status.CONVERGED:
        raise ValueError(f"target: no posture reaches {np.asarray(case.target).round(4).tolist()} "
                         f"({Status(int(probe.status[0])).label})")
    critical = int(jnp.argmin(margins(case, jnp.asarray(probe.q[0]), jnp.zeros(3))))
    axes = edge_axes(case.support)
    axis = jax.tree_util.tree_map(lambda a: a[critical], axes)
    sol = multistart_solve(case.arm, np.asarray(case.target)[None], n_seeds=n_seeds, seed=seed,
                           axis=axis, floor=floor)
    return jnp.asarray(sol.q[0] if int(sol.status[0]) == Status.CONVERGED else probe.q[0])


def random_scenarios(base: Scenario, n: int, seed: int = 0, load=(0.5, 1.5),
                     base_mass=(0.8, 1.2), tilt=(0.0, 0.6), delta_eta=None) -> Scenario:
    """n scenarios: load and base mass as factors of `base`'s, the pull's tilt (rad) and a
    uniform azimuth drawn uniformly; the other fields from `base`."""
    rng = np.random.default_rng(seed)
    draw = lambda lo_hi: rng.uniform(*lo_hi, n)  # noqa: E731
    same = lambda name: np.full(n, np.asarray(getattr(base, name)))  # noqa: E731
    return make_scenario(load_mass=draw(load) * float(base.load_mass), ramp_time=same("ramp_time"),
                         base_mass=draw(base_mass) * float(base.base_mass),
                         delta_eta=same("delta_eta") if delta_eta is None else draw(delta_eta),
                         force_noise=same("force_noise"), max_accel=same("max_accel"),
                         pull_tilt=draw(tilt), pull_azimuth=rng.uniform(-np.pi, np.pi, n),
                         seed=np.arange(n))
