"""PyBullet (the simulator) and Pinocchio (the IK) agree on the one Panda + probe model."""
import numpy as np
import pinocchio as pin
import pybullet as pb
import pytest

from us_common.robot_description import ARM_JOINT_NAMES, PROBE_LINK, panda_probe_urdf_path


@pytest.fixture(scope="module")
def models():
    path = str(panda_probe_urdf_path())
    client = pb.connect(pb.DIRECT)
    robot = pb.loadURDF(path, useFixedBase=True, physicsClientId=client)
    model = pin.buildModelFromUrdf(path)
    yield client, robot, model
    pb.disconnect(client)


def _pybullet_indices(client, robot):
    joints, links = {}, {}
    for i in range(pb.getNumJoints(robot, physicsClientId=client)):
        info = pb.getJointInfo(robot, i, physicsClientId=client)
        joints[info[1].decode()] = i
        links[info[12].decode()] = i
    return joints, links


def test_probe_frame_agrees_over_random_configurations(models):
    client, robot, model = models
    data = model.createData()
    joints, links = _pybullet_indices(client, robot)
    frame = model.getFrameId(PROBE_LINK)
    rng = np.random.default_rng(0)
    lower, upper = model.lowerPositionLimit, model.upperPositionLimit
    assert model.nq == len(ARM_JOINT_NAMES)
    for _ in range(20):
        q = rng.uniform(lower, upper)
        for name, value in zip(ARM_JOINT_NAMES, q):
            pb.resetJointState(robot, joints[name], float(value), physicsClientId=client)
        state = pb.getLinkState(robot, links[PROBE_LINK], computeForwardKinematics=True, physicsClientId=client)
        position_pb = np.array(state[4])
        rotation_pb = np.array(pb.getMatrixFromQuaternion(state[5])).reshape(3, 3)
        pin.framesForwardKinematics(model, data, q)
        placement = data.oMf[frame]
        np.testing.assert_allclose(position_pb, placement.translation, atol=1e-6)
        angle = np.linalg.norm(pin.log3(rotation_pb.T @ placement.rotation))
        assert angle < 1e-5


def test_joint_limits_agree(models):
    client, robot, model = models
    joints, _ = _pybullet_indices(client, robot)
    for k, name in enumerate(ARM_JOINT_NAMES):
        info = pb.getJointInfo(robot, joints[name], physicsClientId=client)
        assert info[8] == pytest.approx(model.lowerPositionLimit[k])
        assert info[9] == pytest.approx(model.upperPositionLimit[k])
        assert info[11] == pytest.approx(model.velocityLimit[k])
