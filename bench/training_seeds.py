"""How many of a ray table's training seeds reach each sample's optimum: are they enough?

    python bench/training_seeds.py [--arm spatial11|turntable4|ROBOT.urdf --tip LINK
        [--ignore-limits]] [--seeds 128] [--samples 40] [--rays ELEVATIONS AZIMUTHS] [--json OUT]

Every lane of the multistart that `spatial.train` runs on a ray table's samples (the rays of
`sphere_directions`, the radii of `default_radii`, the same seed stream), solved once, with
--seeds seeds per sample. Per sample kept by training (a strict minimum on a ray with at
least two), the seeds whose minimum is within `REFERENCE_TOL` (1e-6 kg m) of the best of all.
Printed: the fewest and the median over the kept samples; at how many kept samples the first
k seeds alone reach that best; and for the training default's seed count, the chance that
that many independent seeds all miss at the sample with the fewest, (1 - fewest / seeds)^n.
A sample whose best no seed finds is not seen here: more seeds are the only check of that.
Progress on stderr, the results on stdout (and per sample in --json OUT).
"""

from __future__ import annotations

import argparse
import json
import sys

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from coin_jax import Status, spatial  # noqa: E402
from coin_jax.cli.arms import resolve_arm  # noqa: E402
from coin_jax.core.batching import chunked  # noqa: E402
from coin_jax.core.selection import REFERENCE_TOL  # noqa: E402
from coin_jax.core.solution import MULTISTART_OPTIONS  # noqa: E402
from coin_jax.spatial.newton import multistart_lanes  # noqa: E402
from coin_jax.spatial.problem import lateral_axis  # noqa: E402
from coin_jax.spatial.training import default_radii, training_defaults  # noqa: E402

CHUNK = 8  # samples per compiled call, as `multistart_solve`'s


def seed_lanes(chain, targets, n_seeds: int, seed: int = 0):
    """Every seed's answer at every target (T, 3), as `multistart_solve` draws and solves them:
    a Solution of (T, n_seeds) NumPy arrays."""
    key, axis = jax.random.PRNGKey(seed), lateral_axis()
    lanes = jax.jit(lambda t: multistart_lanes(chain, t, key, n_seeds, MULTISTART_OPTIONS, axis))
    return chunked(lanes, targets, CHUNK, progress=True, desc="seeds", fill=np.nan)


def reaching(sol, n_rays: int):
    """(best eta (K, S), which seeds reach it (K, S, seeds), kept (K, S)) from the lanes
    (K * S, seeds) of K rays x S radii."""
    converged = np.asarray(sol.status) == Status.CONVERGED
    eta = np.where(converged, np.asarray(sol.eta), np.inf)
    best = eta.min(1)
    reach = eta <= best[:, None] + REFERENCE_TOL
    found = np.isfinite(best).reshape(n_rays, -1)
    kept = found & (found.sum(1) >= 2)[:, None]
    return best.reshape(found.shape), reach.reshape(*found.shape, -1), kept


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--arm", default="spatial11", help="a spatial preset or ROBOT.urdf")
    p.add_argument("--tip", help="the URDF's tip link")
    p.add_argument("--ignore-limits", action="store_true", help="drop the URDF's joint limits")
    p.add_argument("--seeds", type=int, default=128)
    p.add_argument("--samples", type=int, help="radii per ray (default: training's)")
    p.add_argument("--rays", type=int, nargs=2, metavar=("ELEVATIONS", "AZIMUTHS"),
                   help="sphere_directions(ELEVATIONS, AZIMUTHS) (default: training's rays)")
    p.add_argument("--json", metavar="OUT")
    args = p.parse_args(argv)
    try:
        chain = resolve_arm(args.arm, args.tip, ignore_limits=args.ignore_limits)
        if not isinstance(chain, spatial.SpatialChain):
            raise ValueError(f"--arm: {args.arm!r} is planar; this grades spatial ray tables")
        if args.seeds < 2:
            raise ValueError(f"--seeds: expected at least 2, got {args.seeds}")
        centre = spatial.coin_centre(chain)
        samples, trained_seeds = training_defaults(chain, "rays")
        radii = default_radii(chain, args.samples or samples)
        directions = spatial.sphere_directions(*(args.rays or ()))
    except ValueError as exc:
        p.exit(2, f"training_seeds: {exc}\n")
    targets = (centre + radii[None, :, None] * directions[:, None, :]).reshape(-1, 3)
    print(f"{chain.name}: {len(directions)} rays x {len(radii)} radii, {args.seeds} seeds each",
          file=sys.stderr)
    best, reach, kept = reaching(seed_lanes(chain, targets, args.seeds), len(directions))
    if not kept.any():
        p.exit(2, "training_seeds: no ray has two strict minima; nothing to grade\n")
    counts = reach.sum(-1)
    fewest = int(counts[kept].min())
    ray, radius = (int(i[0]) for i in np.nonzero(kept & (counts == fewest)))
    n_kept = int(kept.sum())
    print(f"{chain.name}: {n_kept} kept samples on {int(kept.any(1).sum())} of {len(directions)} "
          f"rays; of {args.seeds} seeds, those reaching a sample's best (within "
          f"{REFERENCE_TOL:g} kg m): fewest {fewest} (ray {ray}, R = {radii[radius]:.3f} m), "
          f"median {float(np.median(counts[kept])):g}")
    firsts = [k for k in (args.seeds // 2, args.seeds // 4, args.seeds // 8) if k >= 1]
    print("the first k seeds alone reach it at: " + ", ".join(
        f"k = {k}: {int(reach[..., :k].any(-1)[kept].sum())} / {n_kept}" for k in firsts))
    miss = (1 - fewest / args.seeds) ** trained_seeds
    print(f"training's {trained_seeds} seeds miss it at the sample with the fewest with a chance "
          f"of about {miss:.1e}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"arm": chain.name, "seeds": args.seeds, "radii": radii.tolist(),
                       "directions": np.asarray(directions).tolist(),
                       "best_eta": np.where(kept, best, np.nan).tolist(),
                       "seeds_reaching": counts.tolist(), "kept": kept.tolist(),
                       "fewest": fewest, "training_seeds": trained_seeds,
                       "miss_chance": miss}, f, indent=1)


if __name__ == "__main__":
    main()
