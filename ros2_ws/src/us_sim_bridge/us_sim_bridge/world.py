"""The simulated rig: PyBullet Panda + F/T sensor + linear probe on a compliant breast phantom.

ROS-free API (the sim node and in-process tests use it the same way)::

    world = SimWorld(SimConfig())
    scenario = world.reset(scenario)      # or world.reset(seed=7); ValueError if unreachable
    world.step(qdot)                      # one physics step (world.dt s) at joint velocities (7, rad/s)
    world.time_s                          # sim time since the reset (s)
    world.joint_positions()               # (7,) rad; joint_velocities(), joint_efforts() likewise
    world.probe_pose_world()              # Pose of the ``probe`` frame in ``world``
    world.wrench_probe()                  # F/T reading (6,): see us_sim_bridge.ft_sensor
    world.apply_hand_wrench(f, tau)       # hand on the probe: world frame, about the probe origin
    world.solve_ik(pose), world.teleport(q)  # kinematics helpers (tests, tools)
    world.contact()                       # ContactState: indentation, normal force, point
    world.render(rng)                     # RenderResult: image, mask, seroma centre in the probe frame
    world.close()

Physics: PyBullet DIRECT, fixed step ``1 / physics_rate_hz``, no real-time simulation; every
reset is a fresh ``resetSimulation`` + load, so the same scenario and the same command sequence give
bit-identical states. Each arm joint is a stiff servo (PyBullet motor, POSITION_CONTROL towards
the integrated velocity command with the command as feed-forward, URDF effort limits), which
tracks commanded velocities without creeping under load, like the Panda's joint velocity
interface. Commands are clipped to the URDF velocity limits, rate-limited to the Franka joint
acceleration limits and braked so that no joint passes its position limits. The tissue is a
penalty contact (`contact_model`) applied to the probe face as an external force each step, and
the hand wrench is applied to the probe the same way: both therefore load the F/T sensor at
``ft_sensor_joint`` (``enableJointForceTorqueSensor``), exactly as on the real rig.

At reset the robot is placed by damped least-squares IK (on a separate kinematic PyBullet client,
so a scenario that cannot be reached leaves the running world untouched) with the probe at the
scenario's start pose, pressed in by the indentation that gives ``start_force_n``, then the world
settles for ``settle_s`` at zero velocity and the clock restarts at 0.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import pybullet as pb

from us_common.geometry import Pose
from us_common.robot_description import (ARM_JOINT_NAMES, DEFAULT_PROBE, FT_SENSOR_JOINT, FT_SENSOR_LINK, PROBE_LINK,
                                         REST_POSTURE, ProbeGeometry, panda_probe_urdf_path)

from .contact_model import ContactParams, contact_force, face_sphere_contact, indentation_for_force
from .ft_sensor import reaction_to_probe_wrench
from .ik import IkResult, link_pose, solve_link_pose
from .image_plane import ImagePlane
from .phantom import Phantom
from .scenario import OperationArea, Scenario, generate_scenarios, scenario_from_json, scenario_seed
from .ultrasound_renderer import RenderParams, RenderResult, UltrasoundRenderer
from .vec3 import cross3

# Franka Emika Panda joint acceleration limits (rad/s^2), from the robot's datasheet
FRANKA_JOINT_ACCELERATION_LIMITS: tuple[float, ...] = (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)
# joint servo: PyBullet motor gains on the position and velocity errors (per step)
_POSITION_GAIN = 0.3
_VELOCITY_GAIN = 1.0
_REFERENCE_BAND_RAD = 0.05
_RANDOM_IK_SEEDS = 40


@dataclass(frozen=True)
class SimConfig:
    """Everything that fixes a simulated rig (SI units)."""

    physics_rate_hz: float = 500.0
    gravity_m_s2: float = 9.81
    area: OperationArea = OperationArea()
    plane: ImagePlane = ImagePlane()
    probe: ProbeGeometry = DEFAULT_PROBE
    contact: ContactParams = ContactParams()
    render: RenderParams = RenderParams()
    start_force_n: float = 2.0  # the probe starts pressed in with this static force
    payload_kg: float = 0.0  # extra mass at the probe face centre (a heavier probe, a test weight)
    settle_s: float = 0.02  # zero-velocity steps after placing the robot (not counted in time_s)
    joint_acceleration_limits: tuple[float, ...] = FRANKA_JOINT_ACCELERATION_LIMITS
    ik_position_tol_m: float = 2e-5
    ik_rotation_tol_rad: float = 2e-4

    def __post_init__(self) -> None:
        if not (math.isfinite(self.physics_rate_hz) and 60.0 <= self.physics_rate_hz <= 5000.0):
            raise ValueError(f"physics_rate_hz must be in [60, 5000], got {self.physics_rate_hz!r}")
        if not (math.isfinite(self.start_force_n) and 0.0 <= self.start_force_n <= 20.0):
            raise ValueError(f"start_force_n must be in [0, 20] N, got {self.start_force_n!r}")
        if not (math.isfinite(self.payload_kg) and 0.0 <= self.payload_kg <= 5.0):
            raise ValueError(f"payload_kg must be in [0, 5] kg, got {self.payload_kg!r}")
        if not (math.isfinite(self.settle_s) and self.settle_s >= 0.0):
            raise ValueError(f"settle_s must be >= 0 s, got {self.settle_s!r}")
        if len(self.joint_acceleration_limits) != 7 or min(self.joint_acceleration_limits) <= 0:
            raise ValueError("joint_acceleration_limits must be 7 positive numbers (rad/s^2)")


@dataclass(frozen=True)
class ContactState:
    """The probe face on the tissue after the last step (world frame, SI units)."""

    indentation_m: float  # < 0: the gap
    normal_force_n: float  # force along the tissue normal
    force_world: np.ndarray  # total force of the tissue on the probe (3,)
    point_world: np.ndarray  # where it acts (3,)

    @property
    def in_contact(self) -> bool:
        """True when the face is pressed into the tissue (indentation > 0)."""
        return self.indentation_m > 0.0


@dataclass
class _Robot:
    """PyBullet indices and limits of the loaded robot."""

    body: int
    arm: list[int]
    ft_joint: int
    ft_link: int
    probe_link: int
    lower: np.ndarray
    upper: np.ndarray
    velocity_limit: np.ndarray
    effort_limit: np.ndarray


def _load_robot(client: int, probe: ProbeGeometry) -> _Robot:
    body = pb.loadURDF(str(panda_probe_urdf_path(probe)), useFixedBase=True,
                       flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=client)
    joints: dict[str, int] = {}
    links: dict[str, int] = {}
    infos = {}
    for i in range(pb.getNumJoints(body, physicsClientId=client)):
        info = pb.getJointInfo(body, i, physicsClientId=client)
        joints[info[1].decode()] = i
        links[info[12].decode()] = i
        infos[i] = info
    arm = [joints[name] for name in ARM_JOINT_NAMES]
    return _Robot(
        body=body, arm=arm, ft_joint=joints[FT_SENSOR_JOINT], ft_link=links[FT_SENSOR_LINK],
        probe_link=links[PROBE_LINK],
        lower=np.array([infos[j][8] for j in arm]), upper=np.array([infos[j][9] for j in arm]),
        velocity_limit=np.array([infos[j][11] for j in arm]), effort_limit=np.array([infos[j][10] for j in arm]),
    )


def _rotation(quaternion) -> np.ndarray:
    return np.array(pb.getMatrixFromQuaternion(quaternion)).reshape(3, 3)


@dataclass
class _Hand:
    force_world: np.ndarray = field(default_factory=lambda: np.zeros(3))
    torque_world: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def active(self) -> bool:
        return bool(self.force_world.any() or self.torque_world.any())


class SimWorld:
    """One simulated rig; call `reset` before anything else."""

    def __init__(self, config: SimConfig = SimConfig()) -> None:
        self.config = config
        self.dt = 1.0 / config.physics_rate_hz
        self._client = pb.connect(pb.DIRECT)
        self._ik_client = pb.connect(pb.DIRECT)
        self._ik_robot = _load_robot(self._ik_client, config.probe)
        self._robot: _Robot | None = None
        self._scenario: Scenario | None = None
        self._phantom: Phantom | None = None
        self._phantom_rotation = np.eye(3)
        self._placed_phantom: Phantom | None = None  # the scenario's placement, before any patient motion
        self._patient_offset = np.zeros(3)  # where the patient has moved to: [dx, dy (m, world), turn (rad)]
        self._patient_goal = np.zeros(3)
        self._patient_rate = np.array([0.01, 0.01, np.radians(10.0)])  # m/s, m/s, rad/s
        self._renderer: UltrasoundRenderer | None = None
        self._render_rng: np.random.Generator | None = None
        self._hand = _Hand()
        self._target = np.zeros(7)
        self._q_ref = np.zeros(7)
        self._efforts: list[float] = []
        self._position_gains = [_POSITION_GAIN] * 7
        self._velocity_gains = [_VELOCITY_GAIN] * 7
        self._contact = ContactState(-1.0, 0.0, np.zeros(3), np.zeros(3))
        self._steps = 0
        accel = np.asarray(config.joint_acceleration_limits, dtype=float)
        self._two_accel = 2.0 * accel
        self._dv = accel * self.dt
        self._half_width = config.probe.body_width / 2.0
        self._half_thickness = config.probe.body_thickness / 2.0

    # --- lifecycle ----------------------------------------------------------------------------
    def close(self) -> None:
        """Disconnect both PyBullet clients."""
        for client in (self._client, self._ik_client):
            if client is not None and pb.isConnected(client):
                pb.disconnect(client)
        self._client = self._ik_client = None  # type: ignore[assignment]

    def __enter__(self) -> "SimWorld":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def reset(self, scenario: Scenario | None = None, seed: int | None = None) -> Scenario:
        """Fresh world for ``scenario`` (or the scenario drawn with ``seed``).

        Args:
            scenario: the scenario to load (checked again against the world's operation area).
            seed: the seed to draw a scenario with, instead of ``scenario``.

        Returns:
            The scenario loaded.

        Raises:
            ValueError: not exactly one of ``scenario`` and ``seed``, an invalid scenario, or a start
                pose that cannot be reached; the current world is left as it was.
        """
        if (scenario is None) == (seed is None):
            raise ValueError("reset needs exactly one of scenario or seed")
        if scenario is None:
            scenario = generate_scenarios(1, int(seed), self.config.area, prefix=f"seed{int(seed)}_")[0]
        scenario = scenario_from_json(scenario.to_json(), f"scenario '{scenario.name}'", self.config.area)
        phantom = scenario.phantom(self.config.area)
        q_start = self.start_joint_positions(scenario)

        c = self._client
        pb.resetSimulation(physicsClientId=c)
        pb.setPhysicsEngineParameter(fixedTimeStep=self.dt, deterministicOverlappingPairs=1, physicsClientId=c)
        pb.setGravity(0.0, 0.0, -self.config.gravity_m_s2, physicsClientId=c)
        pb.setRealTimeSimulation(0, physicsClientId=c)
        robot = _load_robot(c, self.config.probe)
        for i in range(pb.getNumJoints(robot.body, physicsClientId=c)):
            pb.changeDynamics(robot.body, i, linearDamping=0.0, angularDamping=0.0, physicsClientId=c)
        pb.enableJointForceTorqueSensor(robot.body, robot.ft_joint, True, physicsClientId=c)
        if self.config.payload_kg > 0.0:
            pb.changeDynamics(robot.body, robot.probe_link, mass=self.config.probe.face_mass + self.config.payload_kg,
                              physicsClientId=c)
        for j, q in zip(robot.arm, q_start):
            pb.resetJointState(robot.body, j, float(q), 0.0, physicsClientId=c)
        self._robot = robot
        self._scenario = scenario
        self._placed_phantom = phantom
        self._patient_offset = self._patient_goal.copy()  # the patient lies where they last moved to
        self._place_phantom()
        seed_value = scenario_seed(scenario)
        self._renderer = UltrasoundRenderer(self.config.render, self.config.plane, seed_value)
        self._render_rng = np.random.default_rng([seed_value, 1])
        self._hand = _Hand()
        self._target = np.zeros(7)
        self._q_ref = np.asarray(q_start, dtype=float).copy()
        self._efforts = robot.effort_limit.tolist()
        for _ in range(int(round(self.config.settle_s / self.dt))):
            self._step_physics(np.zeros(7))
        self._steps = 0
        return scenario

    def start_joint_positions(self, scenario: Scenario) -> np.ndarray:
        """The arm configuration (rad, 7) of the scenario's start pose, pressed in by the start force.

        Raises ValueError when the robot cannot reach it (this is how `reset` refuses it; tools can
        use it to keep only reachable scenarios).
        """
        phantom = scenario.phantom(self.config.area)
        start = scenario.probe_start
        indentation = indentation_for_force(self.config.start_force_n, self.config.contact)
        target = phantom.probe_pose_world(start.polar_rad, start.azimuth_rad, start.roll_rad, indentation)
        result = self.solve_ik(target)
        if not result.converged:
            raise ValueError(
                f"scenario '{scenario.name}': the probe start is outside the robot's workspace "
                f"(IK residual {result.position_error_m * 1e3:.1f} mm, "
                f"{math.degrees(result.rotation_error_rad):.1f} deg)"
            )
        return result.q

    def is_reachable(self, scenario: Scenario) -> bool:
        """True when the arm can reach the scenario's start pose (see `start_joint_positions`)."""
        try:
            self.start_joint_positions(scenario)
        except ValueError:
            return False
        return True

    def solve_ik(self, probe_pose_world: Pose) -> IkResult:
        """Joint positions that put the probe frame at a world pose (kinematics only)."""
        r = self._ik_robot
        rest = np.array(REST_POSTURE)
        heading = math.atan2(probe_pose_world.position[1], probe_pose_world.position[0])
        seeds = []
        for twist in (0.0, 0.8, -0.8):  # spread a large probe roll over joints 3 and 5
            for q7 in (math.pi / 4, -math.pi / 4, 3 * math.pi / 4, -3 * math.pi / 4):
                seed = rest.copy()
                seed[0] = heading
                seed[2] = seed[4] = twist
                seed[6] = q7
                seeds.append(seed)
        # rare awkward poses (array pointing back at the robot): fixed pseudo-random seeds
        seeds += list(np.random.default_rng(0).uniform(r.lower, r.upper, size=(_RANDOM_IK_SEEDS, 7)))
        return solve_link_pose(self._ik_client, r.body, r.arm, r.probe_link, probe_pose_world.position,
                               probe_pose_world.rotation, r.lower, r.upper, seeds, rest,
                               position_tol_m=self.config.ik_position_tol_m,
                               rotation_tol_rad=self.config.ik_rotation_tol_rad)

    # --- stepping -------------------------------------------------------------------------------
    def step(self, joint_velocities) -> None:
        """Advance one physics step commanding the 7 arm joint velocities (rad/s).

        Raises ValueError (and does not step) for a command that is not 7 finite numbers.
        """
        qdot = np.asarray(joint_velocities, dtype=float)
        if qdot.shape != (7,):
            raise ValueError(f"joint velocity command must have 7 values, got shape {qdot.shape}")
        if not np.all(np.isfinite(qdot)):
            raise ValueError(f"joint velocity command must be finite, got {qdot.tolist()}")
        self._require()
        if not np.array_equal(self._patient_offset, self._patient_goal):
            self._move_patient()
        self._step_physics(qdot)
        self._steps += 1

    # --- patient motion ---------------------------------------------------------------------------
    def move_patient(self, shift_xy_m, turn_rad: float, speed_mps: float = 0.01,
                     angular_speed_radps: float = float(np.radians(10.0))) -> None:
        """The patient moves: the phantom goes to ``shift_xy_m`` (2, m, world x-y) and ``turn_rad`` (about
        its vertical axis) from the scenario's placement, at most at the given speeds, while the sim steps
        (fault injection: a patient who moves mid-scan). Kept across resets.

        Raises:
            ValueError: a non-finite offset, or speeds that are not > 0.
        """
        goal = np.array([*np.asarray(shift_xy_m, float).reshape(2), float(turn_rad)])
        rate = np.array([speed_mps, speed_mps, angular_speed_radps], float)
        if not (np.all(np.isfinite(goal)) and np.all(np.isfinite(rate)) and np.all(rate > 0)):
            raise ValueError(f"patient motion needs a finite offset and speeds > 0, got {goal.tolist()}, {rate.tolist()}")
        self._patient_goal, self._patient_rate = goal, rate

    @property
    def patient_offset(self) -> np.ndarray:
        """Where the phantom is now relative to the scenario's placement: [dx, dy (m), turn (rad)]."""
        return self._patient_offset.copy()

    def _move_patient(self) -> None:
        step = self._patient_goal - self._patient_offset
        linear = float(np.linalg.norm(step[:2]))
        max_linear = self._patient_rate[0] * self.dt
        if linear > max_linear:
            step[:2] *= max_linear / linear
        step[2] = float(np.clip(step[2], -self._patient_rate[2] * self.dt, self._patient_rate[2] * self.dt))
        self._patient_offset = self._patient_offset + step
        if np.allclose(self._patient_offset, self._patient_goal, rtol=0.0, atol=1e-12):
            self._patient_offset = self._patient_goal.copy()
        self._place_phantom()

    def _place_phantom(self) -> None:
        placed, (dx, dy, turn) = self._placed_phantom, self._patient_offset
        self._phantom = replace(placed, base_center_world=placed.base_center_world + np.array([dx, dy, 0.0]),
                                yaw_rad=placed.yaw_rad + turn)
        self._phantom_rotation = self._phantom.pose_in_world.rotation

    def _limit(self, qdot: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Velocity, acceleration and position limits applied to a command."""
        r = self._robot
        v = np.minimum(np.maximum(qdot, -r.velocity_limit), r.velocity_limit)
        # braking: a joint must still be able to stop before its limit at the acceleration limit
        room_up = np.maximum(r.upper - q, 0.0)
        room_down = np.maximum(q - r.lower, 0.0)
        v = np.minimum(v, np.sqrt(self._two_accel * room_up))
        v = np.maximum(v, -np.sqrt(self._two_accel * room_down))
        v = np.minimum(np.maximum(v, self._target - self._dv), self._target + self._dv)
        return np.minimum(np.maximum(v, -room_down / self.dt), room_up / self.dt)

    def _step_physics(self, qdot: np.ndarray) -> None:
        c, r = self._client, self._robot
        states = pb.getJointStates(r.body, r.arm, physicsClientId=c)
        q = np.array([s[0] for s in states])
        self._target = self._limit(qdot, q)
        # the joint servo tracks the integrated velocity command (no creep under load); the
        # reference stays within a band of the measured position so that it cannot wind up
        self._q_ref = np.minimum(np.maximum(self._q_ref + self._target * self.dt, q - _REFERENCE_BAND_RAD),
                                 q + _REFERENCE_BAND_RAD)
        self._q_ref = np.minimum(np.maximum(self._q_ref, r.lower), r.upper)
        pb.setJointMotorControlArray(r.body, r.arm, pb.POSITION_CONTROL, targetPositions=self._q_ref.tolist(),
                                     targetVelocities=self._target.tolist(), forces=self._efforts,
                                     positionGains=self._position_gains, velocityGains=self._velocity_gains,
                                     physicsClientId=c)
        link = pb.getLinkState(r.body, r.probe_link, computeLinkVelocity=1, computeForwardKinematics=1,
                               physicsClientId=c)
        position = np.array(link[4])
        rotation = _rotation(link[5])
        self._apply_contact(position, rotation, np.array(link[6]), np.array(link[7]))
        if self._hand.active:
            pb.applyExternalForce(r.body, r.probe_link, self._hand.force_world.tolist(), position.tolist(),
                                  pb.WORLD_FRAME, physicsClientId=c)
            pb.applyExternalTorque(r.body, r.probe_link, self._hand.torque_world.tolist(), pb.WORLD_FRAME,
                                   physicsClientId=c)
        pb.stepSimulation(physicsClientId=c)

    def _apply_contact(self, position: np.ndarray, rotation: np.ndarray, velocity: np.ndarray,
                       angular_velocity: np.ndarray) -> None:
        """Penalty force of the tissue on the probe face, from the state at the start of the step."""
        r_ph, base = self._phantom_rotation, self._phantom.base_center_world
        face_center = (position - base) @ r_ph
        face_rotation = r_ph.T @ rotation
        contact = face_sphere_contact(face_center, face_rotation, self._half_width, self._half_thickness,
                                      self._phantom.radius_m)
        point_world = base + r_ph @ contact.point
        if not contact.in_contact:
            self._contact = ContactState(contact.indentation_m, 0.0, np.zeros(3), point_world)
            return
        point_velocity = velocity + cross3(angular_velocity, point_world - position)
        force = r_ph @ contact_force(contact, point_velocity @ r_ph, self.config.contact)
        normal_world = r_ph @ contact.normal
        self._contact = ContactState(contact.indentation_m, float(force @ normal_world), force, point_world)
        pb.applyExternalForce(self._robot.body, self._robot.probe_link, force.tolist(), point_world.tolist(),
                              pb.WORLD_FRAME, physicsClientId=self._client)

    def teleport(self, joint_positions) -> None:
        """Put the arm at joint positions (rad, 7, within the limits) at rest, without stepping.

        For tests and tools (e.g. to lift the probe off the tissue); the clock does not change.
        """
        self._require()
        q = np.asarray(joint_positions, dtype=float)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            raise ValueError(f"joint positions must be 7 finite numbers, got {q.tolist()}")
        r = self._robot
        if np.any(q < r.lower - 1e-9) or np.any(q > r.upper + 1e-9):
            raise ValueError(f"joint positions {q.tolist()} are outside the joint limits")
        for j, value in zip(r.arm, q):
            pb.resetJointState(r.body, j, float(value), 0.0, physicsClientId=self._client)
        self._q_ref = q.copy()
        self._target = np.zeros(7)

    def apply_hand_wrench(self, force_world, torque_world=(0.0, 0.0, 0.0)) -> None:
        """Set the hand's wrench on the probe; it stays applied at every step until set again.

        Args:
            force_world: the force (3,) (N, world frame, at the probe origin); zeros release the probe.
            torque_world: the torque (3,) (N m, world frame, about the probe origin).

        Raises:
            ValueError: not two vectors of 3 finite numbers.
        """
        f = np.asarray(force_world, dtype=float)
        t = np.asarray(torque_world, dtype=float)
        if f.shape != (3,) or t.shape != (3,) or not (np.all(np.isfinite(f)) and np.all(np.isfinite(t))):
            raise ValueError(f"hand wrench must be two vectors of 3 finite numbers, got {f.tolist()}, {t.tolist()}")
        self._hand = _Hand(f.copy(), t.copy())

    # --- state ------------------------------------------------------------------------------------
    def _require(self) -> None:
        if self._robot is None:
            raise RuntimeError("SimWorld.reset() has not been called")

    @property
    def time_s(self) -> float:
        """Sim time since the last reset (s)."""
        return self._steps * self.dt

    @property
    def step_count(self) -> int:
        """Physics steps since the last reset."""
        return self._steps

    @property
    def scenario(self) -> Scenario:
        """The loaded scenario (RuntimeError before `reset`)."""
        self._require()
        return self._scenario

    @property
    def phantom(self) -> Phantom:
        """The loaded scenario's phantom (RuntimeError before `reset`)."""
        self._require()
        return self._phantom

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The seven arm joint names (the order of every joint vector)."""
        return ARM_JOINT_NAMES

    @property
    def joint_lower_limits(self) -> np.ndarray:
        """Lower arm joint limits (7,) (rad), a copy."""
        return self._ik_robot.lower.copy()

    @property
    def joint_upper_limits(self) -> np.ndarray:
        """Upper arm joint limits (7,) (rad), a copy."""
        return self._ik_robot.upper.copy()

    @property
    def joint_velocity_limits(self) -> np.ndarray:
        """Arm joint velocity limits (7,) (rad/s), a copy."""
        return self._ik_robot.velocity_limit.copy()

    def _joint_states(self) -> list:
        self._require()
        return pb.getJointStates(self._robot.body, self._robot.arm, physicsClientId=self._client)

    def joint_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Arm joint positions (rad), velocities (rad/s) and motor torques (N m), each (7,)."""
        states = self._joint_states()
        return (np.array([s[0] for s in states]), np.array([s[1] for s in states]),
                np.array([s[3] for s in states]))

    def joint_positions(self) -> np.ndarray:
        """Arm joint positions (7,) in rad."""
        return np.array([s[0] for s in self._joint_states()])

    def joint_velocities(self) -> np.ndarray:
        """Arm joint velocities (7,) in rad/s."""
        return np.array([s[1] for s in self._joint_states()])

    def joint_efforts(self) -> np.ndarray:
        """Motor torques of the last step (7,) in N m."""
        return np.array([s[3] for s in self._joint_states()])

    def probe_pose_world(self) -> Pose:
        """The ``probe`` frame in ``world``."""
        self._require()
        position, rotation = link_pose(self._client, self._robot.body, self._robot.probe_link)
        return Pose(position, rotation)

    def probe_pose_in_phantom(self) -> Pose:
        """The ``probe`` frame in the ``phantom`` frame."""
        return self.phantom.pose_in_world.inverse().compose(self.probe_pose_world())

    def wrench_probe(self) -> np.ndarray:
        """F/T reading [Fx, Fy, Fz, Mx, My, Mz] (N, N m), probe frame, about the probe origin.

        The wrench the flange exerts on the tool through ``ft_sensor_joint`` (see `ft_sensor`):
        pressing into tissue reads +Fz.
        """
        self._require()
        c, r = self._client, self._robot
        reaction = pb.getJointState(r.body, r.ft_joint, physicsClientId=c)[2]
        com = pb.getLinkState(r.body, r.ft_link, computeForwardKinematics=1, physicsClientId=c)
        probe = self.probe_pose_world()
        return reaction_to_probe_wrench(np.array(reaction), _rotation(com[1]), np.array(com[0]),
                                        probe.rotation, probe.position)

    def contact(self) -> ContactState:
        """Contact of the face with the tissue as applied during the last step."""
        self._require()
        return self._contact

    def render(self, rng: np.random.Generator | None = None, coupling: np.ndarray | None = None
               ) -> RenderResult:
        """Ultrasound frame at the current probe pose.

        Args:
            rng: draws the electronic noise; by default the world's own generator (seeded by the
                scenario at reset), so a run is reproducible frame by frame.
            coupling: per column, [0, 1]; default: from the contact.

        Returns:
            The image and its seroma mask.
        """
        self._require()
        return self._renderer.render(self._phantom, self.probe_pose_in_phantom(),
                                     self._render_rng if rng is None else rng, coupling)
