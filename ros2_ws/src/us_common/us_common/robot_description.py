"""The robot description: Panda + F/T sensor + linear probe, shared by the simulator and the controller.

The arm is ``franka_panda/panda.urdf`` from ``pybullet_data`` up to the flange (``panda_link8``);
the gripper is replaced by a 6-axis force/torque sensor and a linear-array probe:

    panda_link8 --ft_sensor_joint (fixed, F/T measured here)--> ft_sensor
      ft_sensor --probe_mount_joint (fixed)--> probe_body
      probe_body --probe_face_joint (fixed)--> probe      (the ``probe`` frame)

``probe`` frame: origin at the centre of the probe face, z along the beam (into tissue),
x along the array (lateral), y = z x x (elevation). The flange z axis and the probe z axis
coincide; the probe is turned -45 deg about z, as the Franka hand is.

Only kinematics are trustworthy: the arm inertias in ``pybullet_data`` are placeholders.
The probe and sensor inertias below are those of the parts we model (SI units).

PyBullet (the simulator) and Pinocchio (the controller's IK) load the same file
(`panda_probe_urdf_path`), so the two agree on every frame.
"""
from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import pybullet_data

ARM_JOINT_NAMES: tuple[str, ...] = tuple(f"panda_joint{i}" for i in range(1, 8))
FLANGE_LINK = "panda_link8"
FT_SENSOR_JOINT = "ft_sensor_joint"
FT_SENSOR_LINK = "ft_sensor"
PROBE_LINK = "probe"
BASE_LINK = "panda_link0"
# The rest posture (rad, panda_joint1..7): elbow up, probe pointing down in front of the robot. The
# simulator's IK seeds and null space and the controller's null-space posture both start from it.
REST_POSTURE: tuple[float, ...] = (0.0, -0.2, 0.0, -2.2, 0.0, 2.0, math.pi / 4)


@dataclass(frozen=True)
class ProbeGeometry:
    """Sizes (m) and masses (kg) of the F/T sensor and the probe."""

    sensor_radius: float = 0.040
    sensor_length: float = 0.030
    sensor_mass: float = 0.30
    body_width: float = 0.050  # along the array (x)
    body_thickness: float = 0.022  # elevation (y)
    body_length: float = 0.120  # along the beam (z), sensor face to probe face
    body_mass: float = 0.35
    face_mass: float = 0.001  # the massless-in-spirit ``probe`` link (PyBullet needs a mass)
    flange_yaw_rad: float = -math.pi / 4

    @property
    def flange_to_face_m(self) -> float:
        """Distance from the flange to the probe face along the flange z axis (m)."""
        return self.sensor_length + self.body_length

    @property
    def tool_mass_kg(self) -> float:
        """Mass the F/T sensor carries (kg): every link below ``ft_sensor_joint``.

        The simulated sensor measures at ``ft_sensor_joint`` (the flange), so this is the sensor
        body, the probe body and the face link.
        """
        return self.sensor_mass + self.body_mass + self.face_mass

    @property
    def tool_com_in_sensor_m(self) -> tuple[float, float, float]:
        """Centre of gravity of that mass in the ``ft_sensor`` frame (origin at the flange, m)."""
        moment = (self.sensor_mass * self.sensor_length / 2.0
                  + self.body_mass * (self.sensor_length + self.body_length / 2.0)
                  + self.face_mass * self.flange_to_face_m)
        return (0.0, 0.0, moment / self.tool_mass_kg)

    @property
    def tool_com_in_probe_m(self) -> tuple[float, float, float]:
        """The same centre of gravity in the ``probe`` frame (m); z < 0: above the face."""
        return (0.0, 0.0, self.tool_com_in_sensor_m[2] - self.flange_to_face_m)


DEFAULT_PROBE = ProbeGeometry()


def _box_inertia(m: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    return (m * (y * y + z * z) / 12.0, m * (x * x + z * z) / 12.0, m * (x * x + y * y) / 12.0)


def _cylinder_inertia(m: float, r: float, h: float) -> tuple[float, float, float]:
    side = m * (3 * r * r + h * h) / 12.0
    return (side, side, m * r * r / 2.0)


def _arm_urdf_up_to_flange(mesh_dir: str) -> str:
    """The body of panda.urdf from <robot> to the flange link, meshes pointing at ``mesh_dir``."""
    source = Path(pybullet_data.getDataPath(), "franka_panda", "panda.urdf").read_text()
    start = source.index("<robot")
    stop = source.index('<joint name="panda_hand_joint"')
    arm = source[start:stop]
    arm = arm.replace("package://meshes/", mesh_dir.rstrip("/") + "/")
    return re.sub(r'<robot name="panda"[^>]*>', '<robot name="panda_us_probe">', arm, count=1)


def panda_probe_urdf_text(probe: ProbeGeometry = DEFAULT_PROBE) -> str:
    """URDF text of the arm + sensor + probe, with absolute mesh paths of this machine."""
    mesh_dir = str(Path(pybullet_data.getDataPath(), "franka_panda", "meshes"))
    s_ixx, s_iyy, s_izz = _cylinder_inertia(probe.sensor_mass, probe.sensor_radius, probe.sensor_length)
    b_ixx, b_iyy, b_izz = _box_inertia(
        probe.body_mass, probe.body_width, probe.body_thickness, probe.body_length
    )
    tool = f"""
  <joint name="{FT_SENSOR_JOINT}" type="fixed">
    <parent link="{FLANGE_LINK}"/>
    <child link="{FT_SENSOR_LINK}"/>
    <origin rpy="0 0 {probe.flange_yaw_rad!r}" xyz="0 0 0"/>
  </joint>
  <link name="{FT_SENSOR_LINK}">
    <inertial>
      <origin rpy="0 0 0" xyz="0 0 {probe.sensor_length / 2!r}"/>
      <mass value="{probe.sensor_mass!r}"/>
      <inertia ixx="{s_ixx!r}" ixy="0" ixz="0" iyy="{s_iyy!r}" iyz="0" izz="{s_izz!r}"/>
    </inertial>
    <visual>
      <origin rpy="0 0 0" xyz="0 0 {probe.sensor_length / 2!r}"/>
      <geometry><cylinder radius="{probe.sensor_radius!r}" length="{probe.sensor_length!r}"/></geometry>
      <material name="sensor_grey"><color rgba="0.6 0.6 0.6 1"/></material>
    </visual>
  </link>
  <joint name="probe_mount_joint" type="fixed">
    <parent link="{FT_SENSOR_LINK}"/>
    <child link="probe_body"/>
    <origin rpy="0 0 0" xyz="0 0 {probe.sensor_length!r}"/>
  </joint>
  <link name="probe_body">
    <inertial>
      <origin rpy="0 0 0" xyz="0 0 {probe.body_length / 2!r}"/>
      <mass value="{probe.body_mass!r}"/>
      <inertia ixx="{b_ixx!r}" ixy="0" ixz="0" iyy="{b_iyy!r}" iyz="0" izz="{b_izz!r}"/>
    </inertial>
    <visual>
      <origin rpy="0 0 0" xyz="0 0 {probe.body_length / 2!r}"/>
      <geometry><box size="{probe.body_width!r} {probe.body_thickness!r} {probe.body_length!r}"/></geometry>
      <material name="probe_white"><color rgba="0.9 0.9 0.9 1"/></material>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 {probe.body_length / 2!r}"/>
      <geometry><box size="{probe.body_width!r} {probe.body_thickness!r} {probe.body_length!r}"/></geometry>
    </collision>
  </link>
  <joint name="probe_face_joint" type="fixed">
    <parent link="probe_body"/>
    <child link="{PROBE_LINK}"/>
    <origin rpy="0 0 0" xyz="0 0 {probe.body_length!r}"/>
  </joint>
  <link name="{PROBE_LINK}">
    <inertial>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <mass value="{probe.face_mass!r}"/>
      <inertia ixx="1e-7" ixy="0" ixz="0" iyy="1e-7" iyz="0" izz="1e-7"/>
    </inertial>
  </link>
</robot>
"""
    header = '<?xml version="1.0" ?>\n<!-- Generated by us_common.robot_description; do not edit. -->\n'
    return header + _arm_urdf_up_to_flange(mesh_dir) + tool


def panda_probe_urdf_path(probe: ProbeGeometry = DEFAULT_PROBE, cache_dir: str | os.PathLike | None = None) -> Path:
    """Write (once) and return the path of the arm + probe URDF.

    The file's name carries a hash of its content, so different probe geometries never collide and a
    stale file is never reused.

    Args:
        probe: the probe geometry.
        cache_dir: where the file goes (default ``$XDG_CACHE_HOME/us_scan`` or ``~/.cache/us_scan``).

    Returns:
        The URDF's path.
    """
    import hashlib

    text = panda_probe_urdf_text(probe)
    digest = hashlib.sha256(text.encode()).hexdigest()[:12]
    base = Path(cache_dir) if cache_dir is not None else Path(
        os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"), "us_scan"
    )
    base.mkdir(parents=True, exist_ok=True)
    path = base / f"panda_us_probe_{digest}.urdf"
    if not path.exists():
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(text)
        tmp.replace(path)
    return path
