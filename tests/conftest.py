"""Shared fixtures: trained tables and robots, built once per session.

Markers (pyproject.toml): `slow` (long checks, run with -m slow) and `robots` (needs the
`robots` extra; every test that uses a robot fixture gets it). A robot test skips where the
extra is not installed, and fails instead when COIN_JAX_REQUIRE_ROBOTS=1 (CI sets it, so an
installed but broken extra cannot pass unnoticed).
"""

import os

import jax
import pytest

jax.config.update("jax_enable_x64", True)

ROBOT_FIXTURES = {"panda", "example_robot"}


def pytest_collection_modifyitems(items):
    for item in items:
        if ROBOT_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.robots)


def missing_robot_data(reason: str):
    """Skip, or fail where CI requires the robots extra."""
    if os.environ.get("COIN_JAX_REQUIRE_ROBOTS") == "1":
        pytest.fail(f"robot data required (COIN_JAX_REQUIRE_ROBOTS=1) but {reason}")
    pytest.skip(f"{reason} (optional extra `robots`)")


@pytest.fixture(scope="session")
def planar4():
    from coin_jax import preset
    return preset("planar4")


@pytest.fixture(scope="session")
def planar4_table(planar4):
    """A small but real training table, shared by the tests (trained once per session)."""
    from coin_jax import train
    return train(planar4, n_samples=80, n_seeds=256)


@pytest.fixture(scope="session")
def panda():
    """The Franka Panda of example-robot-data, within its URDF limits."""
    from coin_jax import spatial
    try:
        path = spatial.example_robot_urdf("panda", "panda.urdf")
    except ValueError as exc:
        missing_robot_data(f"the Franka Panda URDF is unavailable: {exc}")
    return spatial.load_urdf(path, tip="panda_hand_tcp")


@pytest.fixture(scope="session")
def example_robot():
    """name -> the supported arm's registry entry (`spatial.urdf.EXAMPLE_ROBOTS`), its URDF
    file present."""
    from coin_jax.spatial import urdf

    def entry(name):
        try:
            urdf.EXAMPLE_ROBOTS[name].path()
        except ValueError as exc:
            missing_robot_data(f"{name}: {exc}")
        return urdf.EXAMPLE_ROBOTS[name]
    return entry
