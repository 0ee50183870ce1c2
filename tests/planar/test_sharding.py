"""Sharded solves on 8 CPU devices equal the single-device solves.

XLA_FLAGS must be set before JAX initialises, so the 8-device run is a subprocess.
"""

import os
import subprocess
import sys

import jax
import numpy as np
import pytest

from coin_jax.planar.sharding import resolve_devices

DEVICES = 8
ATOL = 1e-12  # sharded vs single device, converged tasks (q rad, lam, eta kg m)

CHILD = """
import sys
import jax
import numpy as np
from coin_jax import TrainingTable, coin_solve, multistart_solve
from coin_jax.planar.sharding import coin_solve_sharded, multistart_solve_sharded, resolve_devices

assert len(jax.devices()) == {devices}, jax.devices()
table = TrainingTable.load(sys.argv[1])
targets = np.load(sys.argv[2])
out = {{}}
for name, single, sharded in [
        ("coin", lambda: coin_solve(table, targets),
         lambda: coin_solve_sharded(table, targets, devices=resolve_devices("all"))),
        ("paper", lambda: coin_solve(table, targets, method="paper"),
         lambda: coin_solve_sharded(table, targets, method="paper", devices=resolve_devices("3"))),
        ("multistart", lambda: multistart_solve(table.arm, targets[:21], n_seeds=32, chunk=2),
         lambda: multistart_solve_sharded(table.arm, targets[:21], n_seeds=32, chunk=2))]:
    for kind, solve in (("single", single), ("sharded", sharded)):
        for field, value in solve()._asdict().items():
            out[f"{{name}}.{{kind}}.{{field}}"] = np.asarray(value)
np.savez(sys.argv[3], **out)
"""


@pytest.fixture(scope="module")
def eight_devices(planar4_table, tmp_path_factory):
    folder = tmp_path_factory.mktemp("sharding")
    rng = np.random.default_rng(0)
    count = 61  # not a multiple of the device count: exercises the padding
    radius = planar4_table.arm.reach * np.sqrt(rng.uniform(0.02, 0.98, count))
    beta = rng.uniform(-np.pi, np.pi, count)
    np.save(folder / "targets.npy", np.stack([radius * np.cos(beta), radius * np.sin(beta)], 1))
    planar4_table.save(folder / "table.npz")
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={DEVICES}",
               JAX_ENABLE_X64="1", JAX_PLATFORMS="cpu")
    subprocess.run([sys.executable, "-c", CHILD.format(devices=DEVICES), str(folder / "table.npz"),
                    str(folder / "targets.npy"), str(folder / "out.npz")],
                   env=env, check=True, timeout=300)
    with np.load(folder / "out.npz") as data:
        return dict(data)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["coin", "paper", "multistart"])
def test_sharded_equals_single_device(eight_devices, name):
    get = lambda kind, field: eight_devices[f"{name}.{kind}.{field}"]  # noqa: E731
    status = get("single", "status")
    np.testing.assert_array_equal(get("sharded", "status"), status)
    np.testing.assert_array_equal(get("sharded", "iterations"), get("single", "iterations"))
    converged = status == 0
    assert converged.any()
    for field in ("q", "lam", "eta", "residual"):
        np.testing.assert_allclose(get("sharded", field)[converged],
                                   get("single", field)[converged], rtol=0, atol=ATOL)


def test_resolve_devices():
    devices = jax.devices()
    assert resolve_devices("all") == devices == resolve_devices(None)
    assert resolve_devices("1") == devices[:1] == resolve_devices(1)
    assert resolve_devices(f"{devices[0].id},") == devices[:1]
    for bad in ("0", str(len(devices) + 1), "gpu", "99,"):
        with pytest.raises(ValueError, match="--devices"):
            resolve_devices(bad)
