"""`coin-jax train`: train a table for any arm and save it."""

from __future__ import annotations

import numpy as np

from .arms import (add_arm_options, add_training_options, arm_and_floor, check_floor,
                   devices_for, train_table, training_options)
from .options import check_output_file


def add_parser(subparsers) -> None:
    t = subparsers.add_parser("train", help="train along rays (planar or spatial) and save a table")
    add_arm_options(t, "preset name, ARM.json or ROBOT.urdf (with --tip)", required=True,
                    robot=True)
    t.add_argument("--out", required=True, help="TABLE.npz to write")
    add_training_options(t)
    t.set_defaults(func=run)


def run(args) -> None:
    from ..planar import PlanarArm
    arm, floor = arm_and_floor(args)
    check_floor(arm, floor)
    samples, seeds = training_options(arm, args.samples, args.seeds, floor)
    devices = devices_for(arm, args.devices)
    check_output_file(args.out)
    table = train_table(arm, samples, seeds, args.degree, devices, floor)
    table.save(args.out)
    if isinstance(arm, PlanarArm):
        residual = float(np.max(np.asarray(table.fits.residual)[..., :arm.n]))
        where = (f"{len(table.radii)} samples x {seeds} seeds on {len(table.directions)} rays "
                 f"from the base, family jumps on the x-axis at R = "
                 f"{[round(r, 4) for r in table.jump_radii(0)]}; max fit residual q "
                 f"{residual:.2e} rad")
    else:
        where = table.describe()
    limited = bool(np.isfinite(np.asarray(arm.joint_limits)).any())
    print(f"trained {arm.name} ({arm.KIND}, {arm.n} joints"
          f"{', within its joint limits' * limited}): {where} -> {args.out}")
