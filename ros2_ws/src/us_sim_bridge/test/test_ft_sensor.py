"""F/T sensor convention: the flange's wrench on the tool, probe frame, about the face centre; +Fz pressing."""
import numpy as np
import pybullet as pb
import pytest
from scipy.spatial.transform import Rotation

from us_sim_bridge.ft_sensor import reaction_to_probe_wrench, shift_wrench, tool_gravity_reading

G = 9.81
# probe pointing straight down: z_probe = -z_world (x_probe = x_world, y_probe = -y_world)
POINTING_DOWN = np.diag([1.0, -1.0, -1.0])
# probe horizontal: z_probe = +x_world, x_probe = +y_world, y_probe = +z_world
HORIZONTAL = np.column_stack([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])


def test_shift_wrench_moves_the_moment_not_the_force():
    force = np.array([1.0, -2.0, 3.0])
    point = np.array([0.1, 0.2, -0.05])
    # a pure force acting at ``point`` has, about the origin, the moment point x force
    f, m = shift_wrench(force, np.zeros(3), point, np.zeros(3))
    np.testing.assert_array_equal(f, force)
    np.testing.assert_allclose(m, np.cross(point, force), atol=1e-15)
    # and shifting back recovers the zero moment about its point of action
    _, back = shift_wrench(f, m, np.zeros(3), point)
    np.testing.assert_allclose(back, np.zeros(3), atol=1e-15)
    # along the force's line of action the moment does not change
    _, same = shift_wrench(force, m, np.zeros(3), 0.7 * force)
    np.testing.assert_allclose(same, m, atol=1e-15)


def test_reaction_in_the_probe_frame_is_unchanged():
    reaction = np.array([1.0, 2.0, 3.0, 0.1, 0.2, 0.3])
    rot = Rotation.from_rotvec([0.3, -1.1, 0.4]).as_matrix()
    origin = np.array([0.4, -0.1, 0.3])
    np.testing.assert_allclose(reaction_to_probe_wrench(reaction, rot, origin, rot, origin), reaction,
                               atol=1e-12)


def test_reaction_is_rotated_into_the_probe_frame():
    # centre-of-mass frame turned +90 deg about z_probe: its x axis is the probe's y axis
    r_com = POINTING_DOWN @ Rotation.from_euler("z", 90, degrees=True).as_matrix()
    origin = np.array([0.5, 0.0, 0.2])
    wrench = reaction_to_probe_wrench(np.array([2.0, 0.0, 0.0, 0.0, 0.3, 0.0]), r_com, origin,
                                      POINTING_DOWN, origin)
    np.testing.assert_allclose(wrench, [0.0, 2.0, 0.0, -0.3, 0.0, 0.0], atol=1e-12)


def test_reaction_moment_is_taken_about_the_face_centre():
    # a force along z_probe at a centre of mass 5 cm along x_probe from the face centre
    face = np.array([0.5, 0.1, 0.2])
    com = face + POINTING_DOWN @ np.array([0.05, 0.0, 0.0])
    wrench = reaction_to_probe_wrench(np.array([0.0, 0.0, 4.0, 0.0, 0.0, 0.0]), POINTING_DOWN, com,
                                      POINTING_DOWN, face)
    np.testing.assert_allclose(wrench, [0.0, 0.0, 4.0, 0.0, -0.2, 0.0], atol=1e-12)  # (0.05 x) x (4 z)


def test_tool_weight_reads_minus_m_g_with_the_probe_pointing_down():
    reading = tool_gravity_reading(0.65, np.array([0.0, 0.0, -0.07]), POINTING_DOWN)
    np.testing.assert_allclose(reading, [0.0, 0.0, -0.65 * G, 0.0, 0.0, 0.0], atol=1e-12)


def test_tool_weight_of_a_horizontal_probe_is_balanced_force_and_moment():
    mass, com = 0.65, np.array([0.0, 0.0, -0.07])  # centre of gravity 7 cm above the face
    reading = tool_gravity_reading(mass, com, HORIZONTAL)
    # weight -m g z_world = -m g y_probe; the robot pushes +m g y_probe
    np.testing.assert_allclose(reading[:3], [0.0, mass * G, 0.0], atol=1e-12)
    # the weight at -0.07 z_probe has the moment (-0.07 z) x (-m g y) = -0.07 m g x about the face;
    # the robot balances it
    np.testing.assert_allclose(reading[3:], [0.07 * mass * G, 0.0, 0.0], atol=1e-12)


def test_tool_weight_is_balanced_in_any_orientation():
    mass, com = 0.8, np.array([0.01, -0.02, -0.06])
    gravity = np.array([0.0, 0.0, -G])
    for rotvec in ([0.0, 0.0, 0.0], [2.5, 0.3, -0.4], [0.1, -1.7, 0.9]):
        rot = Rotation.from_rotvec(rotvec).as_matrix()
        reading = tool_gravity_reading(mass, com, rot, gravity)
        weight_world = mass * gravity
        np.testing.assert_allclose(rot @ reading[:3] + weight_world, 0.0, atol=1e-12)
        np.testing.assert_allclose(rot @ reading[3:] + np.cross(rot @ com, weight_world), 0.0, atol=1e-12)


def test_tool_weight_uses_the_given_gravity():
    reading = tool_gravity_reading(2.0, np.zeros(3), np.eye(3), np.array([0.0, 0.0, -1.62]))
    np.testing.assert_allclose(reading, [0.0, 0.0, 3.24, 0.0, 0.0, 0.0], atol=1e-12)


# --- the convention checked against PyBullet's joint reaction on a minimal rig -------------------

_TOOL_MASS, _FACE_MASS = 0.65, 0.001
_RIG_URDF = f"""<?xml version="1.0"?>
<robot name="ft_rig">
  <link name="flange">
    <inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <joint name="ft_sensor_joint" type="fixed">
    <parent link="flange"/><child link="tool"/><origin rpy="0.3 -0.5 0.7" xyz="0.1 0 0.2"/>
  </joint>
  <link name="tool">
    <inertial>
      <origin rpy="0.2 0.1 0" xyz="0.01 -0.02 0.05"/>
      <mass value="{_TOOL_MASS}"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.003"/>
    </inertial>
  </link>
  <joint name="probe_face_joint" type="fixed">
    <parent link="tool"/><child link="probe"/><origin rpy="0 0 0.4" xyz="0 0 0.15"/>
  </joint>
  <link name="probe">
    <inertial><mass value="{_FACE_MASS}"/><inertia ixx="1e-7" ixy="0" ixz="0" iyy="1e-7" iyz="0" izz="1e-7"/></inertial>
  </link>
</robot>
"""


def _matrix(quaternion) -> np.ndarray:
    return np.array(pb.getMatrixFromQuaternion(quaternion)).reshape(3, 3)


class _Rig:
    """A fixed flange carrying a tool (centre of mass off-axis, frames turned) through the sensor joint."""

    def __init__(self, urdf_path: str) -> None:
        self.client = pb.connect(pb.DIRECT)
        pb.setGravity(0.0, 0.0, -G, physicsClientId=self.client)
        self.body = pb.loadURDF(urdf_path, useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE,
                                physicsClientId=self.client)
        pb.enableJointForceTorqueSensor(self.body, 0, True, physicsClientId=self.client)

    def probe_pose(self) -> tuple[np.ndarray, np.ndarray]:
        state = pb.getLinkState(self.body, 1, computeForwardKinematics=True, physicsClientId=self.client)
        return np.array(state[4]), _matrix(state[5])

    def step(self, force_probe=None, point_probe=(0.0, 0.0, 0.0), steps: int = 5) -> None:
        """Step with an external force on the probe (probe-frame vector and point of action)."""
        for _ in range(steps):
            if force_probe is not None:
                origin, rot = self.probe_pose()
                pb.applyExternalForce(self.body, 1, (rot @ np.asarray(force_probe)).tolist(),
                                      (origin + rot @ np.asarray(point_probe)).tolist(), pb.WORLD_FRAME,
                                      physicsClientId=self.client)
            pb.stepSimulation(physicsClientId=self.client)

    def reading(self) -> np.ndarray:
        com = pb.getLinkState(self.body, 0, computeForwardKinematics=True, physicsClientId=self.client)
        reaction = pb.getJointState(self.body, 0, physicsClientId=self.client)[2]
        origin, rot = self.probe_pose()
        return reaction_to_probe_wrench(np.array(reaction), _matrix(com[1]), np.array(com[0]), rot, origin)

    def gravity_reading(self) -> np.ndarray:
        tool = pb.getLinkState(self.body, 0, computeForwardKinematics=True, physicsClientId=self.client)
        origin, rot = self.probe_pose()
        mass = _TOOL_MASS + _FACE_MASS
        com_world = (_TOOL_MASS * np.array(tool[0]) + _FACE_MASS * origin) / mass
        return tool_gravity_reading(mass, rot.T @ (com_world - origin), rot)


@pytest.fixture()
def rig(tmp_path):
    path = tmp_path / "ft_rig.urdf"
    path.write_text(_RIG_URDF)
    r = _Rig(str(path))
    yield r
    pb.disconnect(r.client)


def test_pybullet_reaction_at_rest_is_the_tool_gravity_reading(rig):
    rig.step()
    reading = rig.reading()
    assert np.linalg.norm(reading[:3]) == pytest.approx((_TOOL_MASS + _FACE_MASS) * G, rel=1e-9)
    np.testing.assert_allclose(reading, rig.gravity_reading(), atol=1e-9)
    assert np.linalg.norm(reading[3:]) > 0.05  # the frames and the offset centre of mass do matter


def test_pressing_into_tissue_reads_plus_fz(rig):
    rig.step()
    rest = rig.reading()
    rig.step(force_probe=[0.0, 0.0, -5.0])  # the tissue pushes the face back along -z_probe
    np.testing.assert_allclose(rig.reading() - rest, [0.0, 0.0, 5.0, 0.0, 0.0, 0.0], atol=1e-9)


def test_a_push_along_plus_x_probe_reads_minus_fx(rig):
    rig.step()
    rest = rig.reading()
    rig.step(force_probe=[2.0, 0.0, 0.0])
    np.testing.assert_allclose(rig.reading() - rest, [-2.0, 0.0, 0.0, 0.0, 0.0, 0.0], atol=1e-9)


def test_moments_are_about_the_face_centre(rig):
    rig.step()
    rest = rig.reading()
    force, point = np.array([0.5, -1.0, -5.0]), np.array([0.01, 0.005, 0.0])  # off-centre on the face
    rig.step(force_probe=force, point_probe=point)
    delta = rig.reading() - rest
    np.testing.assert_allclose(delta[:3], -force, atol=1e-9)
    np.testing.assert_allclose(delta[3:], -np.cross(point, force), atol=1e-9)
