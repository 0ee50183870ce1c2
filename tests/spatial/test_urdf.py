"""URDF import: a small hand-written URDF, its errors, and the Franka Panda."""

import numpy as np
import pytest

from coin_jax import spatial as sp
from coin_jax.spatial import urdf

SMALL = """<robot name="small">
  <link name="base"><inertial><origin xyz="0 0 0.05"/><mass value="3"/>
    <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
  <link name="l1"><inertial><origin xyz="0 0 0.1"/><mass value="2"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <link name="l2"><inertial><origin xyz="0.2 0 0"/><mass value="1.5"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial></link>
  <link name="l2b"><inertial><mass value="0.5"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial></link>
  <link name="l3"><inertial><origin xyz="0.15 0 0"/><mass value="1"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <link name="l4"><inertial><origin xyz="0.1 0 0"/><mass value="0.5"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <link name="tool"/>
  <link name="sensor"><inertial><mass value="0.25"/>
    <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>
  <joint name="yaw" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.2"/><axis xyz="0 0 1"/><limit lower="-3" upper="3"/></joint>
  <joint name="pitch" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 1 0"/><limit lower="-2" upper="2"/></joint>
  <joint name="rigid" type="fixed"><parent link="l2"/><child link="l2b"/>
    <origin xyz="0.2 0 0"/></joint>
  <joint name="elbow" type="continuous"><parent link="l2b"/><child link="l3"/>
    <origin xyz="0.2 0 0"/><axis xyz="0 1 0"/></joint>
  <joint name="wrist" type="revolute"><parent link="l3"/><child link="l4"/>
    <origin xyz="0.3 0 0" rpy="0 0 0.3"/><axis xyz="0 1 0"/><limit lower="-2" upper="2"/></joint>
  <joint name="tool_joint" type="fixed"><parent link="l4"/><child link="tool"/>
    <origin xyz="0.2 0 0"/></joint>
  <joint name="sensor_joint" type="prismatic"><parent link="l3"/><child link="sensor"/>
    <origin xyz="0 0 0.05"/><axis xyz="0 0 1"/><limit lower="0" upper="0.1"/></joint>
</robot>"""


def _write(tmp_path, text, name="robot.urdf"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_small_urdf_folds_fixed_joints_and_converts_frames(tmp_path):
    chain = urdf.load_urdf(_write(tmp_path, SMALL), tip="tool")
    assert chain.joint_names == ("yaw", "pitch", "elbow", "wrist")
    assert chain.total_mass == pytest.approx(3 + 2 + 1.5 + 0.5 + 1 + 0.5 + 0.25)
    limits = np.asarray(chain.joint_limits)
    assert np.all(np.isinf(limits[2])) and limits[0].tolist() == [-3, 3]  # continuous: unbounded
    # z-up -> y-up: the yaw axis is vertical, the COIN centre 0.3 m up
    np.testing.assert_allclose(sp.coin_centre(chain), [0, 0.3, 0], atol=1e-12)
    # at q = 0 the arm points along x: 0.2 + 0.2 + 0.3 + 0.2 m ahead of the pitch joint, turned
    # by the wrist's 0.3 rad yaw in the URDF (about z_urdf = y_coin) before the last 0.2 m
    tip = np.asarray(sp.forward_kinematics(chain, np.zeros(4)))
    np.testing.assert_allclose(tip, [0.7 + 0.2 * np.cos(0.3), 0.3, -0.2 * np.sin(0.3)], atol=1e-12)
    np.testing.assert_allclose(chain.base_com, [0, 0.05, 0], atol=1e-12)


@pytest.mark.parametrize("old, new, message", [
    ('name="elbow" type="continuous"', 'name="elbow" type="prismatic"', "joint 'elbow'.*prismatic"),
    ('name="wrist" type="revolute"', 'name="wrist" type="floating"', "joint 'wrist'.*floating"),
    ('<axis xyz="0 1 0"/><limit lower="-2" upper="2"/></joint>\n  <joint name="rigid"',
     '<axis xyz="0 1 0"/><limit lower="-2" upper="2"/><mimic joint="yaw"/></joint>\n'
     '  <joint name="rigid"', "joint 'pitch'.*mimic"),
    ('<mass value="2"/>', '<mass value="-2"/>', "link 'l1'.*mass"),
])
def test_urdf_errors_name_the_joint_or_link(tmp_path, old, new, message):
    assert old in SMALL
    with pytest.raises(ValueError, match=message):
        urdf.load_urdf(_write(tmp_path, SMALL.replace(old, new)), tip="tool")


def test_urdf_missing_links_and_files(tmp_path):
    path = _write(tmp_path, SMALL)
    with pytest.raises(ValueError, match="tip link 'nope'"):
        urdf.load_urdf(path, tip="nope")
    with pytest.raises(ValueError, match="does not descend"):
        urdf.load_urdf(path, tip="l1", base="l3")
    with pytest.raises(ValueError, match="no such file"):
        urdf.load_urdf(tmp_path / "missing.urdf", tip="tool")
    with pytest.raises(ValueError, match="not valid XML"):
        urdf.load_urdf(_write(tmp_path, "<robot>", "bad.urdf"), tip="tool")


def test_panda_fk_and_mass(panda):
    assert panda.n == 7
    q = np.array([0, -0.785, 0, -2.356, 0, 1.571, 0.785])
    tip_urdf = urdf.URDF_TO_COIN.T @ np.asarray(sp.forward_kinematics(panda, q))
    np.testing.assert_allclose(tip_urdf, [0.307, 0.0, 0.4869], atol=5e-4)  # external reference
    assert panda.total_mass == pytest.approx(17.45, abs=0.01)
    np.testing.assert_allclose(sp.coin_centre(panda), [0, 0.333, 0], atol=1e-12)
