"""The URDF import against Pinocchio, an independent parser and kinematics library: the tip,
every link's centre of mass and the total mass moment, for random postures within the limits,
on every supported arm (`urdf.EXAMPLE_ROBOTS`).

Pinocchio models the whole robot: joints off our path (fingers, head, wheels) stay at their
neutral value, as our import freezes them at 0, and so do the flat joints it freezes. A
Pinocchio body belongs to the chain link of its nearest ancestor joint on our chain; its root
body (and what hangs from it) is not a moving body, so moments compare over the moving ones.
Frames: coin = URDF_TO_COIN @ urdf, relative to the base link."""

import jax
import numpy as np
import pytest
from conftest import missing_robot_data

from coin_jax import spatial as sp
from coin_jax.spatial import urdf

pytestmark = pytest.mark.robots
try:  # part of the robots extra, as the URDF files
    import pinocchio as pin
except ImportError as exc:
    pin, PIN_MISSING = None, f"pinocchio is not installed: {exc}"

TOL = 1e-9       # m and kg m: two float64 implementations of the same transforms
N_POSTURES = 8


def _pin_configuration(model, chain, q):
    """Pinocchio's configuration vector: our joints at q, every other joint neutral."""
    config = pin.neutral(model)
    for name, angle in zip(chain.joint_names, q):
        joint = model.joints[model.getJointId(name)]
        if joint.nq == 2:  # unbounded revolute: (cos, sin)
            config[joint.idx_q:joint.idx_q + 2] = np.cos(angle), np.sin(angle)
        else:
            config[joint.idx_q] = angle
    return config


def _chain_link_of(model, chain):
    """For every Pinocchio joint, the index of our chain link it moves with (-1: not moving)."""
    ours = {name: i for i, name in enumerate(chain.joint_names)}
    owner = []
    for j in range(model.njoints):
        k = j
        while k > 0 and model.names[k] not in ours:
            k = model.parents[k]
        owner.append(ours.get(model.names[k], -1))
    return np.array(owner)


@pytest.fixture(scope="module", params=sorted(urdf.EXAMPLE_ROBOTS))
def robot(request, example_robot):
    if pin is None:
        missing_robot_data(PIN_MISSING)
    entry = example_robot(request.param)
    model = pin.buildModelFromUrdf(str(entry.path()))
    return entry, entry.load(), model


def test_tip_coms_and_moment_match_pinocchio(robot):
    entry, chain, model = robot
    data = model.createData()
    owner = _chain_link_of(model, chain)
    assert set(owner[owner >= 0]) == set(range(chain.n))  # every link has a Pinocchio body
    postures = np.asarray(sp.random_postures(chain, jax.random.PRNGKey(3), N_POSTURES))
    fk = jax.jit(jax.vmap(sp.forward_kinematics, (None, 0)))(chain, postures)
    coms = jax.jit(jax.vmap(sp.com_positions, (None, 0)))(chain, postures)
    masses = np.asarray(chain.link_masses)
    base = model.getFrameId(entry.base) if entry.base else None
    for q, tip, com in zip(postures, np.asarray(fk), np.asarray(coms)):
        pin.forwardKinematics(model, data, _pin_configuration(model, chain, q))
        pin.updateFramePlacements(model, data)
        to_base = data.oMf[base].inverse() if base is not None else pin.SE3.Identity()
        to_coin = lambda p: urdf.URDF_TO_COIN @ to_base.act(p)  # noqa: E731
        np.testing.assert_allclose(tip, to_coin(data.oMf[model.getFrameId(entry.tip)].translation),
                                   atol=TOL)
        moment = np.zeros((chain.n, 3))
        mass = np.zeros(chain.n)
        for j in map(int, np.flatnonzero(owner >= 0)):
            inertia = model.inertias[j]
            moment[owner[j]] += inertia.mass * to_coin(data.oMi[j].act(inertia.lever))
            mass[owner[j]] += inertia.mass
        np.testing.assert_allclose(masses, mass, atol=TOL)
        np.testing.assert_allclose(masses[:, None] * com, moment, atol=TOL)
        if base is None:  # Pinocchio's own centre of mass: every body but the root one
            total = pin.centerOfMass(model, data, _pin_configuration(model, chain, q))
            np.testing.assert_allclose(masses @ com, mass.sum() * urdf.URDF_TO_COIN @ total,
                                       atol=TOL)
