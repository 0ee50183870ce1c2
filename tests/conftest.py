"""Shared fixtures: trained tables and robots, built once per session.

Compilation dominates the suite (each distinct spatial solver shape compiles for 5-15 s).
The suite runs on every core (pytest-xdist, `-n auto` in pyproject.toml, one file per
worker so module fixtures are built once). The fast suite (the default marker selection)
compiles with XLA's backend optimisation level 0 and XLA:CPU's older emitters
(`--xla_cpu_use_fusion_emitters=false`, where this jaxlib knows that flag: XLA aborts on an
unknown one): the spatial Newton loop compiles in 1.8 s against 5.4 s at level 0 alone,
for slower code, which the tests' small batches do not notice (on a 2-core AMD EPYC VM the
fast suite took 4:40 against 7:55). Results agree with the users' build to round-off, not
bit for bit, so the tests of bit-for-bit properties (a task's answer whatever its batch or
device count) are in `-m slow`. The fast suite's workers share JAX's persistent compilation
cache in pytest's cache directory (`.pytest_cache/d/jax-compilation`): a program one worker
compiled is loaded by the other and by reruns. `pytest --cache-clear` (or `-p
no:cacheprovider`) starts from an empty cache. `-m slow` and `-m robots` (CI runs both)
build as users do, so every solver is also tested as users run it, and compile everything
themselves.

Every compiled XLA:CPU program holds a few memory maps for as long as JAX caches it, and a
process that reaches Linux's limit (`vm.max_map_count`, 65,530 by default) dies inside XLA
(`LLVM compilation error: Cannot allocate memory`, then a segfault or abort). A slow-suite
worker gathered 25,000 maps in 6 minutes and crashed at 65,451 after about 16, so after any test
that leaves the worker above half the limit, JAX's caches are cleared (docs/design.md,
pitfalls).

Hypothesis draws its examples from a fixed seed (`derandomize`): the same examples in every
run, so that a CI run cannot fail on an example no earlier run drew. In the fast suite's
build one such example (tests/planar/test_newton.py, n = 3, seed 196044565) returned a
converged planar task with |h| = 1.27e-9 m against the documented 1e-9: one Cayley update
of that build left a link's (cos, sin) 4.3e-9 off the unit circle, where the users' build
stays within 1e-15 (docs/design.md, pitfalls). `HYPOTHESIS_PROFILE=explore` draws new
examples.

Markers (pyproject.toml): `slow` (long checks, run with -m slow) and `robots` (needs the
`robots` extra; every test that uses a robot fixture gets it). A robot test skips where the
extra is not installed, and fails instead when COIN_JAX_REQUIRE_ROBOTS=1 (CI sets it, so an
installed but broken extra cannot pass unnoticed).
"""

import gc
import os
import subprocess
import sys

import jax
import numpy as np
import pytest
from hypothesis import settings

jax.config.update("jax_enable_x64", True)
settings.register_profile("fixed", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "fixed"))

ROBOT_FIXTURES = {"panda", "example_robot"}
CACHE_MIN_COMPILE_S = 0.5  # smaller programs compile faster than they load
FAST_SUITE = "not slow and not robots"  # the marker selection of pyproject.toml's addopts
FAST_SUITE_XLA_FLAGS = ("--xla_backend_optimization_level=0",
                        "--xla_cpu_use_fusion_emitters=false")  # the second from jaxlib 2025


def pytest_configure(config):
    # the CLI keeps compiled programs in the user's cache (cli/compile_cache.py); tests that
    # run it must not write there, and a test of that cache passes its own directory
    os.environ["COIN_JAX_CACHE_DIR"] = "off"
    if config.getoption("markexpr") != FAST_SUITE:
        return
    flags = os.environ.get("XLA_FLAGS", "")
    if FAST_SUITE_XLA_FLAGS[0] not in flags:  # xdist workers inherit the controller's
        known = FAST_SUITE_XLA_FLAGS if xla_accepts(" ".join(FAST_SUITE_XLA_FLAGS)) \
            else FAST_SUITE_XLA_FLAGS[:1]  # the level is older than every supported jaxlib
        os.environ["XLA_FLAGS"] = " ".join(filter(None, [flags, *known]))  # before the backend
    cache = getattr(config, "cache", None)
    if cache is None:  # -p no:cacheprovider: no shared compilation cache
        return
    folder = str(cache.mkdir("jax-compilation"))
    jax.config.update("jax_compilation_cache_dir", folder)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", CACHE_MIN_COMPILE_S)


def xla_accepts(flags: str) -> bool:
    """Whether this jaxlib's XLA knows `flags` (XLA aborts a process on an unknown flag, so
    a fresh one tries them)."""
    probe = subprocess.run([sys.executable, "-c", "import jax; jax.devices()"],
                           env={**os.environ, "XLA_FLAGS": flags}, capture_output=True)
    return probe.returncode == 0


def memory_maps() -> int:
    """How many memory maps this process holds (0 where /proc is absent)."""
    try:
        with open("/proc/self/maps") as maps:
            return sum(1 for _ in maps)
    except OSError:
        return 0


def memory_map_limit() -> int:
    try:
        with open("/proc/sys/vm/max_map_count") as limit:
            return int(limit.read())
    except (OSError, ValueError):
        return 65_530  # Linux's default


MAP_LIMIT = memory_map_limit()  # a kernel setting: read once per process


def pytest_runtest_teardown(item):
    """Free compiled programs before the worker runs out of memory maps (see above): the
    tables and solvers stay, and recompile where a later test uses them."""
    if memory_maps() > MAP_LIMIT // 2:
        jax.clear_caches()
        gc.collect()


def pytest_collection_modifyitems(items):
    for item in items:
        if ROBOT_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.robots)


def missing_robot_data(reason: str):
    """Skip, or fail where CI requires the robots extra."""
    if os.environ.get("COIN_JAX_REQUIRE_ROBOTS") == "1":
        pytest.fail(f"robot data required (COIN_JAX_REQUIRE_ROBOTS=1) but {reason}")
    pytest.skip(f"{reason} (optional extra `robots`)")


def pin_configuration(model, values: dict):
    """Pinocchio's configuration vector: the named joints at `values`, every other joint
    neutral (an unbounded revolute joint is (cos, sin))."""
    import pinocchio as pin
    config = pin.neutral(model)
    for name, value in values.items():
        joint = model.joints[model.getJointId(name)]
        if joint.nq == 2:
            config[joint.idx_q:joint.idx_q + 2] = np.cos(value), np.sin(value)
        else:
            config[joint.idx_q] = value
    return config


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
