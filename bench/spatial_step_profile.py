"""Where one spatial Newton iteration goes: `lagrangian_derivatives`, `_init`, `_step` and
`_finish` of coin_jax/spatial/newton.py, per lane, at a base revision and in this tree,
interleaved in one process (the machine is shared: compare only figures of one run; the load
average is printed before and after).

Lanes: the COIN candidates of --targets random targets (bench/spatial_newton.py's
`random_targets` and `warm_starts` of a --train-samples x --train-seeds table, or --table, a
saved one); the step is timed at the iterates after two steps (where about half the lanes
still need the inertia shift), in blocks of 64 lanes as `newton_solve_batch` runs it and in
one vmap over all lanes. `no shift` is the step of this tree with the shift (`_min_eig` and
a second Cholesky, `_inertia`) never taken: the difference is its cost where some lane of a
block needs it (on spatial11's COIN lanes 77 % of the blocks' iterations). Timings: min and median of --repeats calls after a compiling one.

    python bench/spatial_step_profile.py [--base main] [--robot spatial11] [--floor Y]
        [--targets 2000] [--repeats 7] [--table T.npz]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from spatial_newton import chain_named, old_solver, random_targets


def stages(newton, chain, lanes, floor, options):
    """name -> (jitted fn, args) of one module's stages, its state after two steps as args."""
    import jax
    from coin_jax.core.batching import map_blocks
    from coin_jax.spatial.problem import lateral_axis
    axis, (tg, q0, lam0) = lateral_axis(), lanes
    bounds = newton._bounds(chain, floor)
    init = lambda t, q, l: newton._init(chain, t, q, l, axis, bounds, True, options)  # noqa
    step = lambda t, s: newton._step(chain, t, axis, options, bounds, s)  # noqa: E731
    state = jax.jit(jax.vmap(init))(tg, q0, lam0)
    for _ in range(2):
        state = jax.jit(jax.vmap(step))(tg, state)
    derivs = lambda t, s: newton.lagrangian_derivatives(chain, s.q, s.lam, t, axis)  # noqa: E731
    finish = lambda t, q, l, s: newton._finish(chain, t, q, l, s, options, axis, bounds)  # noqa
    blocks = lambda f: jax.jit(lambda *a: map_blocks(f, a, 64))  # noqa: E731
    return {"derivatives": (blocks(derivs), (tg, state)), "init": (blocks(init), lanes),
            "step": (blocks(step), (tg, state)), "step, one vmap": (jax.jit(jax.vmap(step)),
                                                                   (tg, state)),
            "finish": (blocks(finish), (*lanes, state))}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--base", default="main")
    parser.add_argument("--robot", default="spatial11")
    parser.add_argument("--floor", type=float)
    parser.add_argument("--targets", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--table")
    parser.add_argument("--train-samples", type=int, default=16)
    parser.add_argument("--train-seeds", type=int, default=32)
    args = parser.parse_args(argv)
    import jax
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    from coin_jax import spatial
    from coin_jax.core.precision import options_for_dtype
    from coin_jax.spatial import newton
    table = spatial.SpatialTable.load(args.table) if args.table else spatial.train(
        chain_named(args.robot), n_samples=args.train_samples, n_seeds=args.train_seeds)
    chain, options = table.arm, options_for_dtype(jnp.float64)
    tg = jnp.asarray(random_targets(table, args.targets))
    q0, lam0 = jax.jit(jax.vmap(spatial.warm_starts, (None, None, None, 0)))(
        chain, table.device, jnp.asarray(table.centre), tg)
    t, c, n = q0.shape
    lanes = (jnp.repeat(tg, c, 0), q0.reshape(t * c, n), lam0.reshape(t * c, 3))
    floor = None if args.floor is None else jnp.asarray(args.floor)
    runs = {"base": stages(old_solver(args.base), chain, lanes, floor, options),
            "this tree": stages(newton, chain, lanes, floor, options)}
    inertia = newton._inertia  # the step traced with the correction never taken
    newton._inertia = lambda m_zz, l0, pd, base: (jnp.zeros((), m_zz.dtype), l0)
    fn, state = stages(newton, chain, lanes, floor, options)["step"]
    state = runs["this tree"]["step"][1]  # the same iterates
    runs["no shift"] = {"step": (fn.lower(*state).compile(), state)}
    newton._inertia = inertia
    for fns in runs.values():
        for fn, a in fns.values():
            jax.block_until_ready(fn(*a))
    print(f"{args.robot}, floor {args.floor}, {t * c} lanes, this tree: "
          f"{os.path.dirname(os.path.dirname(newton.__file__))}; load {os.getloadavg()}")
    times = {}
    for _ in range(args.repeats):
        for who, fns in runs.items():
            for name, (fn, a) in fns.items():
                start = time.perf_counter()
                jax.block_until_ready(fn(*a))
                times.setdefault((name, who), []).append((time.perf_counter() - start) / (t * c))
    for (name, who), v in sorted(times.items()):
        print(f"  {name:16s} {who:10s} {np.min(v) * 1e6:7.2f} us/lane (median "
              f"{np.median(v) * 1e6:.2f})")
    print(f"load {os.getloadavg()}")


if __name__ == "__main__":
    main()
