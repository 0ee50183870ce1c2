"""Issue 5 evidence for the spatial 11-joint preset: spatial COIN against a multistart.

Random targets in the front hemisphere (x > 0) of the COIN centre, 0.8-2.2 m from it.

    python bench/spatial_global.py [--targets 400] [--seeds 32]
"""

import argparse
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import coin_jax as cj  # noqa: E402
from coin_jax import spatial  # noqa: E402


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--targets", type=int, default=400)
    p.add_argument("--seeds", type=int, default=32, help="training and reference seeds")
    args = p.parse_args()
    chain = spatial.spatial_presets()["spatial11"]
    print("training ...", file=sys.stderr)
    table = spatial.spatial_train(chain, n_samples=32, n_seeds=args.seeds)
    rng = np.random.default_rng(0)
    d = rng.normal(size=(args.targets, 3))
    d[:, 0] = np.abs(d[:, 0])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    targets = table.centre + rng.uniform(0.8, 2.2, args.targets)[:, None] * d
    start = time.perf_counter()
    sol = jax.block_until_ready(spatial.spatial_coin_solve(table, targets))
    coin_s = time.perf_counter() - start
    print("reference ...", file=sys.stderr)
    ref = spatial.multistart_solve(chain, targets, n_seeds=args.seeds)
    ok = cj.reaches_reference(sol, ref)
    status = np.asarray(sol.status)
    print(f"spatial11: {args.targets} targets, COIN reached the {args.seeds}-seed multistart optimum "
          f"on {ok.mean():.2%}; converged {np.mean(status == cj.Status.CONVERGED):.2%}; "
          f"reference converged {np.mean(np.asarray(ref.status) == cj.Status.CONVERGED):.2%}; "
          f"first call (compile included) {coin_s:.1f} s")


if __name__ == "__main__":
    main()
