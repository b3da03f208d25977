"""The admittance controller: inputs in, 7 joint velocities out, once per fixed period.

One `step` (period ``dt = 1 / control_rate_hz`` of the caller's clock, sim time in the node):

1. watchdogs: joint states and wrench (and the target, in tracking) must be fresh, else zero
   velocity (state ``stopped``; on recovery the controller re-activates, holding the pose); a clock
   that goes back or joint states that jump farther than the arm can move (a simulator reset)
   also re-activate;
2. latched fault: retract (force fault) or stay still until `reset`;
3. FK + Jacobian (Pinocchio); the F/T reading becomes the external wrench on the probe (tool
   weight and tare removed, `wrench_filter`), filtered; an external force magnitude above the
   hard limit (unfiltered, so spikes count) latches ``force_limit`` and starts the retraction;
4. activation (first time, after `reset`, after stale input): tare at rest if configured, then
   hold the current pose with zero velocity, force setpoint = the force measured then;
5. admittance law in the probe frame on the pose error w.r.t. the mode's reference and the
   deadbanded wrench error ``W_ext - W_set`` (``W_set = [0, 0, -F_set, 0, 0, 0]``, F_set ramping
   to F_d); contact-lost rules of `modes`;
6. clamps: Cartesian speed and acceleration, workspace boundary, IK joint limits, joint step;
   any non-finite value latches ``internal_nan`` and stops.

Mode changes keep the admittance velocity and the last command, so the command never jumps;
only the reference changes, and the acceleration clamp bounds what follows.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from .admittance_law import AdmittanceLaw, damping_from_ratio
from .diff_ik import DifferentialIk
from .kinematics import BASE_FRAME, KinematicState, PandaProbeKinematics, Pose, displace, pose_error, \
    quaternion_to_matrix
from .modes import ForceSetpoint, Mode
from .params import PROBE_AXIS, AdmittanceParams
from .supervisor import (Fault, FaultLatch, Retraction, TwistLimiter, Watchdog, Workspace, clamp_joint_step)
from .wrench_filter import WrenchProcessor, check_tare, contact_force, deadband, validate_wrench_sample

WORLD_FRAMES = ("world", BASE_FRAME)  # the same frame under its two names
# a joint sample farther from the last one than the URDF speed limit allows (times this factor,
# plus this slack) means the arm was moved by something else (a simulator reset, a teleport)
JUMP_SPEED_FACTOR = 1.5
JUMP_SLACK_RAD = 0.02


class State(str, enum.Enum):
    """What the controller is doing."""

    WAITING = "waiting"  # never activated: inputs missing
    TARING = "taring"  # averaging the wrench at rest (zero velocity)
    ACTIVE = "active"
    STOPPED = "stopped"  # stale input: zero velocity until it is fresh again
    RETRACTING = "retracting"  # force fault: moving away from the tissue
    FAULTED = "faulted"  # latched fault: zero velocity until reset


@dataclass(frozen=True)
class ControlOutput:
    """Result of one control cycle."""

    qdot: np.ndarray  # (7,) rad/s, panda_joint1..7
    state: State
    mode: Mode
    fault: Fault
    fault_detail: str
    contact_force_n: float  # filtered pressing force along the beam (nan before any wrench)
    force_norm_n: float  # compensated, unfiltered force magnitude (what the hard limit sees)
    force_setpoint_n: float
    in_contact: bool
    limits: tuple[str, ...] = field(default=())  # clamps and limits that acted this cycle
    stale: tuple[str, ...] = field(default=())  # inputs that are stale or invalid
    twist_world: np.ndarray = field(default_factory=lambda: np.zeros(6))  # commanded probe twist
    note: str = ""  # last noteworthy event (tare result, rejected target, ...)

    def status_values(self) -> list[tuple[str, str]]:
        """Key/value pairs for /scan/status."""
        return [
            ("mode", self.mode.value), ("state", self.state.value), ("fault", self.fault.value),
            ("fault_detail", self.fault_detail), ("contact_force_n", f"{self.contact_force_n:.3f}"),
            ("force_norm_n", f"{self.force_norm_n:.3f}"), ("force_setpoint_n", f"{self.force_setpoint_n:.3f}"),
            ("in_contact", str(self.in_contact).lower()), ("limits_hit", ",".join(self.limits)),
            ("stale_inputs", ",".join(self.stale)), ("note", self.note),
        ]


class AdmittanceController:
    """The ROS-free admittance controller: joint states, F/T readings and targets in, 7 joint velocities out.

    One `step` per fixed period runs the watchdogs, the fault latch, FK and wrench compensation,
    activation, the admittance law of the current mode and the clamps (the module docstring lists
    the cycle); a rejected input is counted and returned as a reason, never raised.

    Args:
        params: all controller parameters (gains, limits, timeouts, mode).
        kinematics: the arm + probe model (FK, Jacobians, joint limits).
    """

    def __init__(self, params: AdmittanceParams, kinematics: PandaProbeKinematics) -> None:
        self.kinematics = kinematics
        self._joint_speed_limits = kinematics.velocity_limits
        self.params = params
        p = params
        self.dt = p.dt
        self.ik = DifferentialIk(kinematics.lower_limits, kinematics.upper_limits,
                                 kinematics.velocity_limits * p.joint_velocity_scale, damping=p.ik_damping,
                                 margin_rad=p.joint_limit_margin_rad, posture=np.array(p.posture),
                                 posture_gain=p.posture_gain)
        self.workspace = Workspace(tuple(p.workspace_center_xy_m), p.workspace_radius_m, p.workspace_z_min_m,
                                   p.workspace_z_max_m, p.workspace_max_tilt_rad)
        self.joint_watchdog = Watchdog(p.joint_state_timeout_s)
        self.wrench_watchdog = Watchdog(p.wrench_timeout_s)
        self.target_watchdog = Watchdog(p.target_timeout_s)
        self.faults = FaultLatch()
        self.mode = Mode(p.mode)
        self.desired_force_n = p.desired_force_n
        # no deadband on the force-regulated probe axis: there it would become a steady force error
        self._deadband = np.array([p.deadband_force_n] * 3 + [p.deadband_torque_nm] * 3)
        self._deadband[PROBE_AXIS] = 0.0
        self._selected = np.array(p.selected_axes, dtype=bool)
        self._mass = np.array(p.mass)
        self._gains = {}  # mode -> (stiffness, damping), probe frame
        for mode in Mode:
            k = np.array(p.hand_guiding_stiffness if mode is Mode.HAND_GUIDING else p.stiffness)
            self._gains[mode] = (k, damping_from_ratio(self._mass, k, np.array(p.damping_ratio),
                                                       np.array(p.free_damping)))
        self._q: np.ndarray | None = None
        self._raw_wrench: np.ndarray | None = None
        self._target: Pose | None = None
        self._activated_once = False
        self._last_now: float | None = None
        self._fresh_state()
        self.rejected = {"joint_states": 0, "wrench": 0, "target": 0}
        self.note = ""

    # ---------------------------------------------------------------- inputs
    def set_joint_state(self, names: list[str] | tuple[str, ...], positions: np.ndarray, now: float) -> str | None:
        """Take a joint state (any joint order, extra joints ignored).

        Joint states that jump farther than the arm can move since the last (e.g. a simulator reset)
        make the controller re-activate, holding the new pose.

        Args:
            names: the joint names, one per position.
            positions: the joint positions (rad).
            now: the receive time (s, the controller's clock).

        Returns:
            Why it was rejected (length mismatch, missing arm joints, non-finite), or None.
        """
        positions = np.asarray(positions, dtype=float)
        if len(names) != positions.size:
            return self._reject_joint_state(f"{len(names)} joint names but {positions.size} positions")
        index = {name: i for i, name in enumerate(names)}
        missing = [n for n in self.kinematics.joint_names if n not in index]
        if missing:
            return self._reject_joint_state(f"joint state lacks {missing}")
        q = positions[[index[n] for n in self.kinematics.joint_names]]
        if not np.all(np.isfinite(q)):
            return self._reject_joint_state(f"joint positions are not finite: {q.tolist()}")
        last = self.joint_watchdog.last_time
        if self._q is not None and last is not None:
            reach = JUMP_SLACK_RAD + JUMP_SPEED_FACTOR * self._joint_speed_limits * abs(now - last)
            if np.any(np.abs(q - self._q) > reach):  # faster than the arm can move: it was moved
                self._needs_activation = True  # (e.g. a simulator reset): hold the new pose
                self.note = "joint states jumped: re-activating at the new pose"
        self._q = q
        self.joint_watchdog.feed(now)
        return None

    def _reject_joint_state(self, why: str) -> str:
        self.rejected["joint_states"] += 1
        self.joint_watchdog.invalidate()
        return why

    def set_wrench(self, values: np.ndarray, frame_id: str, now: float) -> str | None:
        """Take an F/T reading (`wrench_filter` convention, probe frame).

        Args:
            values: [Fx, Fy, Fz, Mx, My, Mz] (N, N m), probe frame.
            frame_id: the reading's frame (must be the probe frame).
            now: the receive time (s, the controller's clock).

        Returns:
            Why it was rejected (wrong frame, length or non-finite), or None.
        """
        why = validate_wrench_sample(values, frame_id)
        if why is not None:
            self.rejected["wrench"] += 1
            self.wrench_watchdog.invalidate()
            return why
        self._raw_wrench = np.asarray(values, dtype=float).copy()
        self.wrench_watchdog.feed(now)
        return None

    def set_target(self, position: np.ndarray, quaternion_xyzw: np.ndarray, frame_id: str, now: float) -> str | None:
        """Take a tracking target (probe pose in world).

        A rejected target is ignored: the previous one stays until its watchdog expires.

        Args:
            position: the probe position (3,) (m, world frame).
            quaternion_xyzw: the probe orientation (x, y, z, w) (unit within 0.1).
            frame_id: the target's frame (one of the world frames).
            now: the receive time (s, the controller's clock).

        Returns:
            Why it was rejected (frame, non-finite, non-unit quaternion, outside the workspace), or None.
        """
        position = np.asarray(position, dtype=float)
        quat = np.asarray(quaternion_xyzw, dtype=float)
        why = None
        if frame_id not in WORLD_FRAMES:
            why = f"target frame_id '{frame_id}', expected one of {list(WORLD_FRAMES)}"
        elif position.shape != (3,) or quat.shape != (4,) or not (np.all(np.isfinite(position))
                                                                  and np.all(np.isfinite(quat))):
            why = f"target is not a finite pose: position {position.tolist()}, quaternion {quat.tolist()}"
        elif abs(float(np.linalg.norm(quat)) - 1.0) > 0.1:
            why = f"target quaternion is not unit (norm {np.linalg.norm(quat):.3f})"
        if why is None:
            pose = Pose(position.copy(), quaternion_to_matrix(quat))
            why = self.workspace.target_rejection(pose)
        if why is not None:
            self.rejected["target"] += 1
            self.note = f"target rejected: {why}"
            return why
        self._target = pose
        self.target_watchdog.feed(now)
        return None

    def set_mode(self, mode: Mode | str) -> None:
        """Switch mode; bumpless (velocity state and last command kept, reference re-captured)."""
        mode = Mode(mode)
        if mode is not self.mode:
            self.mode = mode
            self._capture_reference = True

    def set_desired_force(self, force_n: float) -> None:
        """Change F_d (validated like the parameter); the setpoint ramps to it."""
        self.params = self.params.with_values(desired_force_n=float(force_n))
        self.desired_force_n = self.params.desired_force_n

    def _fresh_state(self) -> None:
        """The law, the F/T filter and tare, the twist limiter, the force ramp and the reference as
        built: nothing of what ran before (activation then holds the current pose)."""
        p = self.params
        self.law = AdmittanceLaw(self.dt)
        self.wrench = WrenchProcessor(p.tool_mass_kg, np.array(p.tool_com_m), p.filter_time_constant_s, self.dt)
        self.limiter = TwistLimiter(p.max_linear_velocity_mps, p.max_angular_velocity_radps,
                                    p.max_linear_acceleration_mps2, p.max_angular_acceleration_radps2, self.dt)
        self.force_setpoint = ForceSetpoint(p.force_ramp_n_per_s)
        self._gains_mode: Mode | None = None  # the mode whose gains the law holds
        self._reference: Pose | None = None
        self._retraction: Retraction | None = None
        self._previous_twist = np.zeros(6)  # world-aligned, last command
        self._filtered = np.full(6, np.nan)
        self._force_norm = float("nan")
        self._needs_activation = True
        self._tare_pending = p.tare_on_activation
        self._tare_samples: list[np.ndarray] = []
        self._capture_reference = True

    def reset(self) -> None:
        """Clear a latched fault and start over (tare if configured, then hold the current pose).

        The filters, the tare, the law's velocity and the limits' memory start as built, with the
        current parameters, mode and inputs, so that what follows a reset does not carry the
        filter and tare state of what ran before it (docs/admittance.md).
        """
        self.faults.reset()
        self._fresh_state()
        self.note = "reset"

    # ---------------------------------------------------------------- cycle
    def step(self, now: float) -> ControlOutput:
        """One control period at time ``now`` (s); never raises: an internal error latches a fault."""
        try:
            return self._step(now)
        except Exception as exc:  # noqa: BLE001 - the controller must stop, not crash
            self.faults.trip(Fault.INTERNAL_ERROR, f"{type(exc).__name__}: {exc}")
            self._retraction = None
            self.law.set_velocity(np.zeros(6))
            self._previous_twist = np.zeros(6)
            return self._output(np.zeros(7), State.FAULTED)

    def _step(self, now: float) -> ControlOutput:
        stale = self._stale_inputs(now)
        clock_went_back = self._last_now is not None and now < self._last_now
        self._last_now = now
        if self.faults.active:
            return self._faulted_output(stale)
        if clock_went_back:  # e.g. the simulator was reset: whatever was held no longer applies
            self.note = "clock jumped back: re-activating"
            return self._stop(State.STOPPED, stale)
        if "joint_states" in stale or "wrench" in stale:
            return self._stop(State.STOPPED if self._activated_once else State.WAITING, stale)
        kin = self.kinematics.evaluate(self._q)
        compensated, filtered = self.wrench.update(self._raw_wrench, kin.pose.rotation)
        self._filtered = filtered
        self._force_norm = float(np.linalg.norm(compensated[:3]))
        if self._force_norm > self.params.hard_force_limit_n:
            self._trip_force_fault(kin.pose)
            return self._faulted_output(stale)
        if self._tare_pending:
            return self._tare_cycle(compensated, stale)
        if self._needs_activation:
            self._activate(kin, filtered)
        if self.mode is Mode.TRACKING and "target" in stale:
            return self._stop(State.STOPPED, stale)
        return self._active_cycle(kin, filtered, stale)

    def _stale_inputs(self, now: float) -> tuple[str, ...]:
        stale = []
        if not self.joint_watchdog.fresh(now):
            stale.append("joint_states")
        if not self.wrench_watchdog.fresh(now):
            stale.append("wrench")
        if self.mode is Mode.TRACKING and not self.target_watchdog.fresh(now):
            stale.append("target")
        return tuple(stale)

    def _activate(self, kin: KinematicState, filtered: np.ndarray) -> None:
        self.law.set_velocity(np.zeros(6))
        self._previous_twist = np.zeros(6)
        self._reference = kin.pose
        self._capture_reference = True
        self.force_setpoint.reset(float(np.clip(contact_force(filtered), 0.0, self.params.hard_force_limit_n)))
        self._needs_activation = False
        self._activated_once = True

    def _tare_cycle(self, compensated: np.ndarray, stale: tuple[str, ...]) -> ControlOutput:
        self._tare_samples.append(compensated)
        if len(self._tare_samples) >= self.params.tare_samples:
            bias = np.mean(self._tare_samples, axis=0)
            why = check_tare(bias, self.params.tare_max_force_n)
            if why is None:
                self.wrench.bias = self.wrench.bias + bias
                self.note = f"tared: force bias {np.round(bias[:3], 3).tolist()} N"
            else:
                self.note = why
            self.wrench.filter.reset()
            self._tare_pending = False
            self._tare_samples = []
            self._needs_activation = True
        return self._stop(State.TARING, stale)

    def _stop(self, state: State, stale: tuple[str, ...]) -> ControlOutput:
        """Zero velocity now; re-activate (hold the pose, zero velocity) when inputs are fresh."""
        self.law.set_velocity(np.zeros(6))
        self._previous_twist = np.zeros(6)
        if state is not State.TARING:
            self._needs_activation = True
        return self._output(np.zeros(7), state, stale=stale)

    def _trip_force_fault(self, pose: Pose) -> None:
        p = self.params
        if self.faults.trip(Fault.FORCE_LIMIT, f"force {self._force_norm:.2f} N > {p.hard_force_limit_n} N"):
            self._retraction = Retraction(pose, p.retract_distance_m, p.retract_speed_mps,
                                          p.max_angular_velocity_radps)
            self.law.set_velocity(np.zeros(6))
            self._previous_twist = np.zeros(6)

    def _faulted_output(self, stale: tuple[str, ...]) -> ControlOutput:
        retraction = self._retraction
        if retraction is None or retraction.done or "joint_states" in stale:
            self._previous_twist = np.zeros(6)
            return self._output(np.zeros(7), State.FAULTED, stale=stale)
        kin = self.kinematics.evaluate(self._q)
        twist = retraction.twist(kin.pose)
        if retraction.done:
            self._previous_twist = np.zeros(6)
            return self._output(np.zeros(7), State.FAULTED, stale=stale)
        twist, limits = self.limiter.limit(twist, self._previous_twist)
        qdot, ik_limits = self._joint_velocities(kin, twist)
        if qdot is None:
            return self._output(np.zeros(7), State.FAULTED, stale=stale)
        self._previous_twist = twist
        return self._output(qdot, State.RETRACTING, limits | ik_limits, stale, twist)

    def _active_cycle(self, kin: KinematicState, filtered: np.ndarray, stale: tuple[str, ...]) -> ControlOutput:
        p = self.params
        pose = kin.pose
        stiffness, damping = self._gains[self.mode]
        stiff = stiffness > 0.0
        if self._gains_mode is not self.mode:  # re-discretise only on a mode change
            self.law.set_gains(self._mass, damping, stiffness)
            self._gains_mode = self.mode
        if self._capture_reference:
            self._reference = pose
            self._capture_reference = False
        reference = self._target if self.mode is Mode.TRACKING else self._reference
        error = pose_error(pose, reference) * stiff  # free / force-regulated axes follow the probe
        if self.mode is not Mode.TRACKING:
            self._reference = displace(pose, error)
        in_contact = contact_force(filtered) >= p.contact_lost_n

        setpoint = self.force_setpoint.step(self.desired_force_n, self.dt)
        wrench_set = np.zeros(6)
        wrench_set[PROBE_AXIS] = -setpoint  # the tissue should push back with F_set along -z
        wrench_error = deadband(filtered - wrench_set, self._deadband)

        law_twist = self.law.step(wrench_error, error)
        twist = np.where(self._selected, law_twist, 0.0)
        limits: set[str] = set()
        if not in_contact:
            moving = self.mode.moving_axes_without_contact()
            if not np.all(moving):
                twist = np.where(moving, twist, 0.0)
                limits.add("contact_lost")
            if twist[PROBE_AXIS] > p.approach_speed_mps:
                twist[PROBE_AXIS] = p.approach_speed_mps
                limits.add("approach_speed")

        world = _probe_to_world(pose.rotation, twist)
        world, hits = self.limiter.limit(world, self._previous_twist)
        limits |= hits
        world[:3], hit = self.workspace.limit_velocity(pose.position, world[:3])
        if hit:
            limits.add("workspace")
        achieved = _world_to_probe(pose.rotation, world)
        changed = np.abs(achieved - law_twist) > 1e-12
        if np.any(changed):  # anti-windup: the law continues from what was commanded
            self.law.set_velocity(np.where(changed, achieved, self.law.velocity))

        qdot, ik_limits = self._joint_velocities(kin, world, self.law.velocity)
        if qdot is None:
            return self._output(np.zeros(7), State.FAULTED, stale=stale)
        self._previous_twist = world
        return self._output(qdot, State.ACTIVE, limits | ik_limits, stale, world, in_contact)

    def _joint_velocities(self, kin: KinematicState, twist_world: np.ndarray,
                          law_state: np.ndarray | None = None) -> tuple[np.ndarray | None, set[str]]:
        """IK + joint step clamp; None (and ``internal_nan`` latched) if anything is non-finite."""
        limits: set[str] = set()
        result = self.ik.solve(kin.q, kin.jacobian_world, twist_world)
        if result.position_limited:
            limits.add("joint_position")
        if result.velocity_scale < 1.0:
            limits.add("joint_velocity")
        qdot, hit = clamp_joint_step(result.qdot, self.params.max_joint_step_rad, self.dt)
        if hit:
            limits.add("joint_step")
        finite = np.all(np.isfinite(qdot)) and np.all(np.isfinite(twist_world))
        if law_state is not None:
            finite = finite and np.all(np.isfinite(law_state))
        if not finite:
            self.faults.trip(Fault.INTERNAL_NAN, "non-finite joint velocity or twist")
            self._retraction = None
            self.law.set_velocity(np.zeros(6))
            self._previous_twist = np.zeros(6)
            return None, limits
        return qdot, limits

    def _output(self, qdot: np.ndarray, state: State, limits: set[str] | frozenset = frozenset(),
                stale: tuple[str, ...] = (), twist: np.ndarray | None = None,
                in_contact: bool | None = None) -> ControlOutput:
        force = contact_force(self._filtered)
        if in_contact is None:
            in_contact = bool(np.isfinite(force) and force >= self.params.contact_lost_n)
        return ControlOutput(
            qdot=np.asarray(qdot, dtype=float), state=state, mode=self.mode, fault=self.faults.fault,
            fault_detail=self.faults.detail, contact_force_n=force, force_norm_n=self._force_norm,
            force_setpoint_n=self.force_setpoint.value, in_contact=in_contact, limits=tuple(sorted(limits)),
            stale=stale, twist_world=np.zeros(6) if twist is None else twist, note=self.note)


def _probe_to_world(rotation: np.ndarray, twist: np.ndarray) -> np.ndarray:
    return np.concatenate([rotation @ twist[:3], rotation @ twist[3:]])


def _world_to_probe(rotation: np.ndarray, twist: np.ndarray) -> np.ndarray:
    return np.concatenate([rotation.T @ twist[:3], rotation.T @ twist[3:]])
