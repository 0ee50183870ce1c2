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
