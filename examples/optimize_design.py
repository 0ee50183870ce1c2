"""Design optimisation through the solver: choose the first link's length of the planar4 arm
to lower the worst-case optimal tilting moment over a set of targets.

Every step re-solves the targets globally (multistart), attaches the implicit-function
derivatives (`coin_jax.planar.implicit.implicit_solution`) and takes an Adam step (optax, with a
cosine-decayed rate) on a smooth maximum (logsumexp) of the optimal eta*. Progress goes to
stderr, the before/after numbers to stdout.
Run: python examples/optimize_design.py  (about 11 s on a 2-core CPU)
"""

import argparse
import dataclasses
import sys

import jax
import jax.numpy as jnp
import numpy as np
import optax

from coin_jax import PlanarArm, Status, multistart_solve
from coin_jax.planar.implicit import implicit_solution

jax.config.update("jax_enable_x64", True)

ARM = PlanarArm.create([0.5, 0.5, 0.4, 0.3], [4.0, 3.0, 2.0, 1.0])  # planar4
BOUNDS = (0.3, 0.8)             # m, kept by a sigmoid parameterisation
TEMPERATURE = 0.02              # kg m: width of the smooth maximum


def targets():
    """Front-domain targets on three circles, beta in [-30, 90] deg."""
    beta = np.deg2rad(np.linspace(-30, 90, 7))
    radius = np.array([0.8, 1.2, 1.45])
    return (radius[:, None, None] * np.stack([np.cos(beta), np.sin(beta)], -1)).reshape(-1, 2)


def arm_for(p):
    lo, hi = BOUNDS
    lengths = ARM.link_lengths.at[0].set(lo + (hi - lo) * jax.nn.sigmoid(p))  # design variable
    return dataclasses.replace(ARM, link_lengths=lengths, com_offsets=lengths / 2)  # mid-link


def smooth_max(eta):
    return TEMPERATURE * jax.nn.logsumexp(eta / TEMPERATURE)


@jax.jit
def loss_and_grad(p, tasks, solution):
    def loss(p):
        sol = jax.vmap(implicit_solution, (None, 0, 0))(arm_for(p), tasks, solution)
        return smooth_max(sol.eta)
    return jax.value_and_grad(loss)(p)


def global_optima(p, tasks, n_seeds):
    sol = multistart_solve(arm_for(p), tasks, n_seeds=n_seeds)
    if np.any(sol.status != Status.CONVERGED):
        sys.exit(f"multistart found no minimum for {np.sum(sol.status != Status.CONVERGED)} tasks")
    return sol


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--lr", type=float, default=0.2)
    parser.add_argument("--seeds", type=int, default=256, help="multistart seeds per target")
    args = parser.parse_args()
    tasks = jnp.asarray(targets())
    p = jnp.asarray(np.log((0.5 - BOUNDS[0]) / (BOUNDS[1] - 0.5)))  # start at l1 = 0.5 m
    optimizer = optax.adam(optax.cosine_decay_schedule(args.lr, args.steps))
    state = optimizer.init(p)
    history = []
    for step in range(args.steps + 1):
        sol = global_optima(p, tasks, args.seeds)
        value, grad = loss_and_grad(p, tasks, sol)
        history.append((float(arm_for(p).link_lengths[0]), float(np.max(sol.eta)), float(value)))
        if step % 5 == 0 or step == args.steps:
            print(f"step {step:3d}  l1 = {history[-1][0]:.4f} m  worst eta* = {history[-1][1]:.4f}"
                  f"  smooth max = {history[-1][2]:.4f} kg m", file=sys.stderr)
        if step < args.steps:
            updates, state = optimizer.update(grad, state)
            p = optax.apply_updates(p, updates)
    (l_before, worst_before, _), (l_after, worst_after, _) = history[0], history[-1]
    print(f"link 1 length: {l_before:.4f} m -> {l_after:.4f} m")
    print(f"worst-case optimal tilting moment over {len(tasks)} targets: "
          f"{worst_before:.4f} -> {worst_after:.4f} kg m "
          f"({100 * (worst_after - worst_before) / abs(worst_before):+.2f} %)")


if __name__ == "__main__":
    main()
