import jax
import pytest

jax.config.update("jax_enable_x64", True)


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
    """The Franka Panda from the optional `robots` extra (CI's urdf step: pytest -k panda)."""
    from coin_jax.spatial import urdf
    try:
        path = urdf.example_robot_urdf("panda", "panda.urdf")
    except ValueError as exc:
        pytest.skip(f"Franka Panda URDF unavailable: {exc} (optional extra `robots`)")
    return urdf.load_urdf(path, tip="panda_hand_tcp")
