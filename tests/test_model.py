"""The shipped UR5e + grinder MJCF: kinematics against the reference table, inertials, names."""

import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

from cfpc_mj.resources import assets_dir
from cfpc_mj.scene import model as M

# Reference forward kinematics of the flange site (assets/ur5e/README.md).
REFERENCE_FK = [
    ((0, 0, 0, 0, 0, 0), (-0.8170, -0.2340, 0.0630)),
    ((-1.5708, -1.5708, 1.5708, -1.5708, -1.5708, 0), (-0.1340, 0.4920, 0.4880)),
    ((0, -1.57, 1.57, -1.57, -1.57, 0), (-0.4923, -0.1341, 0.4879)),
    ((-1.7132, -1.1513, 1.8684, 1.1074, -0.6842, -1.0505), (-0.1543, 0.4137, 0.3798)),
    ((0.6177, -1.9683, 1.0855, 2.7759, -1.5818, 2.8204), (0.0597, -0.1206, 0.9842)),
    ((1.0508, -2.5390, -0.3654, 2.4283, 1.2406, -1.0903), (0.4432, 0.4391, 0.4505)),
]


@pytest.fixture(scope="module")
def robot():
    m = mujoco.MjModel.from_xml_string(M.robot_xml())
    return m, mujoco.MjData(m)


@pytest.mark.parametrize("q, p_ref", REFERENCE_FK)
def test_flange_matches_reference_fk(robot, q, p_ref):
    m, d = robot
    d.qpos[:6] = q
    mujoco.mj_kinematics(m, d)
    assert np.abs(d.site("attachment_site").xpos - p_ref).max() < 1.5e-3


def test_joint_names_and_home(robot):
    m, d = robot
    assert tuple(m.joint(i).name for i in range(6)) == M.JOINT_NAMES
    assert m.joint(6).name == M.SPINDLE_JOINT
    assert m.key("home").qpos.tolist() == pytest.approx([*M.HOME_Q, 0.0])
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_kinematics(m, d)
    R = d.site(M.TCP_SITE).xmat.reshape(3, 3)
    assert R[:, 2] == pytest.approx([0, 0, -1], abs=1e-4)  # the tool points down at home


@pytest.mark.parametrize("fname", ["ur5e.xml", "grinder.xml"])
def test_every_massive_body_has_explicit_inertial(fname):
    root = ET.parse(assets_dir() / fname).getroot()
    bodies = root.iter("body")
    for body in bodies:
        if body.get("name") == "ur5e_root":
            continue  # identity wrapper for Pinocchio, massless on purpose
        assert body.find("inertial") is not None, f"{fname}: body {body.get('name')} has no <inertial>"


def test_sensors_and_sites(robot):
    m, _ = robot
    assert m.sensor(M.FORCE_SENSOR).type == mujoco.mjtSensor.mjSENS_FORCE
    assert m.sensor(M.TORQUE_SENSOR).type == mujoco.mjtSensor.mjSENS_TORQUE
    assert m.site(M.FT_SITE).id >= 0 and m.site(M.TCP_SITE).id >= 0


def test_tool_inertia_matches_estimator_defaults(robot):
    from cfpc_mj.robot.estimator import ToolParams

    m, d = robot
    mujoco.mj_forward(m, d)
    b = m.body(M.TOOL_BODY).id
    assert m.body_subtreemass[b] == pytest.approx(ToolParams().mass)
    com_sensor = d.xmat[b].reshape(3, 3).T @ (d.subtree_com[b] - d.xpos[b])  # tool + disc, sensor frame
    assert com_sensor == pytest.approx(np.array(ToolParams().com), abs=1e-7)


@pytest.mark.parametrize("mass, com", [(2.1, (0.006, -0.004, 0.085)), (None, (0.0, 0.01, 0.05))])
def test_tool_com_sets_the_simulated_load(mass, com):
    """grinder.tool_com (identify's `tool:`): the tool side of the sensor (tool body + disc) has that mass
    and centre of mass in MuJoCo, and the gravity compensation's parameters are the same."""
    from cfpc_mj.robot.estimator import ToolParams, tool_params_for

    m = mujoco.MjModel.from_xml_string(M.robot_xml("ur5e", mass, com))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    b = m.body(M.TOOL_BODY).id
    expect = tool_params_for(mass, com)
    assert expect.mass == (mass if mass is not None else ToolParams().mass) and expect.com == com
    assert m.body_subtreemass[b] == pytest.approx(expect.mass)
    com_sensor = d.xmat[b].reshape(3, 3).T @ (d.subtree_com[b] - d.xpos[b])
    assert com_sensor == pytest.approx(np.array(com), abs=1e-9)
    with pytest.raises(ValueError, match="at least"):
        M.robot_xml("ur5e", 0.22, com)  # lighter than the disc and the sensor's tool side


def test_position_servos_hold_home_under_gravity():
    m = mujoco.MjModel.from_xml_string(M.robot_xml())
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    for _ in range(2000):
        mujoco.mj_step(m, d)
    assert np.abs(d.qpos[:6] - M.HOME_Q).max() < 2e-3  # rad; the tool's weight only
    assert all(w.number == 0 for w in d.warning)
