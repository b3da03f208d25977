"""The scan state machine every navigation method shares: inputs, outputs, states, safety rules.

    idle --start--> scanning --> centred | failed (timeout, lost, stale, fault, prediction_exhausted, stopped)

A method (`PrompNavigator`, `VisualServo`) only says, for each good image, where the probe should
go (`ScanMachine._plan`); the machine around it applies the rules that hold for all of them:

- *image quality first* (`quality`): while perception is stale (an input older than 0.2 s) the
  target stops at the probe (the pose it had when perception went stale: it does not move on, nor
  catch up with a target ahead of it), and perception stale for
  ``stale_timeout_s`` on end fails the scan (stale: a dead perception node); while the image is poor (low confidence:
  partial contact, a gel gap) the probe holds where the poor stretch began and tilts about its
  elevation axis (y) so that the side that lost contact presses in (the uncoupled edge of the
  array tells the side, else the confidence moment), at a bounded rate and angle; it goes on when
  the image is good again, keeping the tilt that restored contact. The method's clock and
  observations pause meanwhile;
- *contact kept*: in a good image one edge of the array may still be off the skin (the face
  rolled against a curved surface after a lateral move). The seroma's part under that edge is not
  imaged, so its centroid is biased towards the coupled side and a scan would centre the wrong
  point. The machine rolls the face back (the same tilt about y, at ``align_gain_radps`` per unit
  of edge imbalance, bounded as above) whenever the uncoupled shares of the two edges differ by
  more than ``align_deadband``, and accepts a method's "centred" only when they differ by at most
  ``centred_max_imbalance``. The methods plan in the untilted frame: the probe pose they see has
  the machine's tilt taken out, and their targets get it back;
- *safety*: the target moves at most ``max_speed_mps`` / ``max_angular_speed_radps`` per second
  and stays within ``max_lead_m`` of the probe in the probe's x-y plane (the beam axis is force
  regulated by the controller); a controller fault, a controller silent for ``controller_timeout_s``
  (no /scan/status: a dead controller, failed: fault), a controller that leaves ``tracking`` after
  it had reported it in this scan (restarted: it comes back in its start mode; fault),
  ``timeout_s`` of scanning, or the seroma
  out of sight for ``lost_s`` end the scan as failed.

Inputs (all times on one clock, s; the node uses the ROS clock, sim time in simulation): the
newest `Features` (/us/features), `Confidence` (/us/confidence_moment), `ProbeState`
(/probe/pose, world) and the controller's fault and mode (/scan/status). Output per `step`:
`NavigatorOutput` (target pose in world, the predicted probe path in world, alpha, state, reason,
diagnostics). The node republishes the last target at >= 10 Hz (the admittance watchdog).
"""
from __future__ import annotations

import abc
import enum
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from us_common.geometry import Pose

from .dims import pose_array
from .quality import Quality, QualityConfig, QualityGate, Verdict

TRACKING = "tracking"  # the controller's mode while it follows the navigator's targets


class ScanState(str, enum.Enum):
    """The scan's state (published on /scan/status)."""

    IDLE = "idle"
    SCANNING = "scanning"
    CENTRED = "centred"
    FAILED = "failed"

    @property
    def final(self) -> bool:
        """True for centred and failed."""
        return self in (ScanState.CENTRED, ScanState.FAILED)


class FailReason(str, enum.Enum):
    """Why a scan failed (``none`` otherwise)."""

    NONE = "none"
    TIMEOUT = "timeout"
    LOST = "lost"
    STALE = "stale"
    FAULT = "fault"
    PREDICTION_EXHAUSTED = "prediction_exhausted"
    STOPPED = "stopped"


@dataclass(frozen=True)
class Features:
    """The seroma features of one image (/us/features): stamp (s), area (m^2), centroid (m, probe frame)."""

    stamp_s: float
    area_m2: float
    centroid_lateral_m: float
    centroid_depth_m: float
    visible: bool


@dataclass(frozen=True)
class Confidence:
    """The image-quality summary of one image (/us/confidence_moment).

    Attributes:
        stamp_s: the image's time (s).
        moment_normalised, mean_confidence: the confidence map's scale-free moment and mean.
        uncoupled_left, uncoupled_right: the share of the array's columns off the skin at its left
            (-x) and right (+x) edge, in [0, 1] (`us_perception.contact`; 0 when not measured).
    """

    stamp_s: float
    moment_normalised: float
    mean_confidence: float
    uncoupled_left: float = 0.0
    uncoupled_right: float = 0.0

    @property
    def edge_imbalance(self) -> float:
        """uncoupled_left - uncoupled_right (> 0: the face is off the skin on its left side)."""
        return self.uncoupled_left - self.uncoupled_right


@dataclass(frozen=True)
class ProbeState:
    """The probe pose (world frame) at ``stamp_s`` (s)."""

    stamp_s: float
    pose: Pose


@dataclass(frozen=True)
class NavigatorOutput:
    """What one step decided.

    Attributes:
        state: idle, scanning, centred, failed.
        reason: why it failed (``none`` otherwise).
        stage: what the method does now (e.g. exploring, following, settling, holding, restoring).
        target: the probe pose to go to (world), None when idle or before the first pose.
        path: (n, 7) the predicted probe path in world, rows [x, y, z, qx, qy, qz, qw] (m).
        alpha: the interval model's alpha per model dim (empty for other methods).
        detail: a short human-readable explanation of the state / stage.
        diagnostics: numbers for /scan/status (latency_s: now - stamp of the image the target is
            conditioned on; compute_s: the method's computation for it; phase, duration_s, side, ...).
    """

    state: ScanState
    reason: FailReason = FailReason.NONE
    stage: str = ""
    target: Pose | None = None
    path: np.ndarray = field(default_factory=lambda: np.zeros((0, 7)))
    alpha: np.ndarray = field(default_factory=lambda: np.zeros(0))
    detail: str = ""
    diagnostics: dict[str, float] = field(default_factory=dict)

    def status_values(self) -> list[tuple[str, str]]:
        """Key/value pairs for /scan/status (``centred`` is true once centred)."""
        values = [("state", self.state.value), ("reason", self.reason.value), ("stage", self.stage),
                  ("centred", str(self.state is ScanState.CENTRED).lower()), ("detail", self.detail)]
        return values + [(k, f"{v:.6g}") for k, v in self.diagnostics.items()]


@dataclass(frozen=True)
class MachineConfig:
    """The shared rules (s, m, rad).

    Attributes:
        timeout_s: scanning longer than this fails (timeout).
        lost_s: the seroma out of sight (in good images) this long fails (lost).
        stale_timeout_s: perception stale this long without a break fails (stale).
        controller_timeout_s: no controller status this long fails (fault: the controller is silent).
        max_speed_mps: the target's largest speed.
        max_angular_speed_radps: the target's largest angular speed.
        max_lead_m: the target at most this far ahead of the probe in the probe x-y plane.
        restore_tilt_rate_radps: tilt speed while restoring contact (also the cap while keeping it).
        max_restore_tilt_rad: the largest tilt about y, restoring and keeping contact together.
        align_gain_radps: tilt speed per unit of edge imbalance in good images (rad/s).
        align_deadband: an edge imbalance (share of the columns) up to this is left alone.
        centred_max_imbalance: the largest edge imbalance at which a scan may end centred.
        quality: the image-quality gate.
    """

    timeout_s: float = 60.0
    lost_s: float = 1.0
    stale_timeout_s: float = 10.0
    controller_timeout_s: float = 2.0
    max_speed_mps: float = 0.01
    max_angular_speed_radps: float = 0.2
    max_lead_m: float = 0.005
    restore_tilt_rate_radps: float = math.radians(4.0)
    max_restore_tilt_rad: float = math.radians(25.0)
    align_gain_radps: float = math.radians(20.0)
    align_deadband: float = 0.02
    centred_max_imbalance: float = 0.05
    quality: QualityConfig = QualityConfig()

    def __post_init__(self) -> None:
        if not 0.0 <= self.align_deadband <= self.centred_max_imbalance <= 1.0:
            raise ValueError(f"{type(self).__name__} needs 0 <= align_deadband <= centred_max_imbalance <= 1, got "
                             f"{self.align_deadband} and {self.centred_max_imbalance}")
        for name in ("timeout_s", "lost_s", "stale_timeout_s", "controller_timeout_s", "max_speed_mps", "max_angular_speed_radps", "max_lead_m",
                     "restore_tilt_rate_radps", "max_restore_tilt_rad", "align_gain_radps"):
            if not (isinstance(getattr(self, name), (int, float)) and getattr(self, name) > 0):
                raise ValueError(f"{type(self).__name__}.{name} must be > 0, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class Plan:
    """A method's answer for one good step.

    Attributes:
        target: where the probe should go (world), before the machine's rate limits.
        path: (n, 7) the predicted path (world).
        stage: what the method is doing.
        done: the method says the seroma is centred.
        exhausted: the method has nothing more to try (fails: prediction_exhausted).
        diagnostics: extra numbers for the output.
    """

    target: Pose
    path: np.ndarray
    stage: str
    done: bool = False
    exhausted: bool = False
    diagnostics: dict[str, float] = field(default_factory=dict)


class ScanMachine(abc.ABC):
    """The shared state machine (module docstring); a method implements `_begin` and `_plan`."""

    def __init__(self, config: MachineConfig) -> None:
        self.machine_config = config
        self.gate = QualityGate(config.quality)
        self._features: Features | None = None
        self._confidence: Confidence | None = None
        self._probe: ProbeState | None = None
        self._fault = ""
        self._controller_s: float | None = None  # when the controller's status last came (s)
        self._controller_mode: str | None = None  # the mode its newest status named (None: not told)
        self._reset_scan()
        self.state = ScanState.IDLE

    def _reset_scan(self) -> None:
        self.state = ScanState.IDLE
        self.reason = FailReason.NONE
        self.detail = ""
        self._start_s = 0.0
        self._last_step_s: float | None = None
        self._tracked = False  # the controller has reported tracking since this scan started
        self._target: Pose | None = None
        self._last_plan: Plan | None = None
        self._used_stamp: float | None = None
        self._last_visible_s = 0.0
        self._stale_since: float | None = None  # when the current stale stretch began (s)
        self._hold_pose: Pose | None = None
        self._tilt = 0.0  # restoring tilt about the probe y axis (rad), kept once contact is back
        self._diagnostics: dict[str, float] = {}
        self.gate.reset()

    # ------------------------------------------------------------------ inputs
    def observe_features(self, features: Features) -> None:
        """The newest /us/features."""
        self._features = features

    def observe_confidence(self, confidence: Confidence) -> None:
        """The newest /us/confidence_moment."""
        self._confidence = confidence

    def observe_probe(self, probe: ProbeState) -> None:
        """The newest /probe/pose (world)."""
        self._probe = probe

    def observe_fault(self, fault: str, now: float | None = None, mode: str | None = None) -> None:
        """The controller's latched fault ('' or 'none': no fault), from its status that came at ``now``
        (s; given, the controller-silence rule counts from the last one) naming its ``mode`` (given, a
        scan fails once the controller leaves ``tracking`` after it had reported it: restarted, or
        switched by someone else)."""
        self._fault = "" if fault in ("", "none") else fault
        if now is not None:
            self._controller_s = float(now)
        if mode is not None:
            self._controller_mode = mode
            self._tracked |= self.state is ScanState.SCANNING and mode == TRACKING

    # ------------------------------------------------------------------ commands
    def start(self, now: float) -> str | None:
        """Start a scan from the current probe pose; returns why it cannot start, or None."""
        if self.state is ScanState.SCANNING:
            return "already scanning"
        if self._probe is None:
            return "no probe pose yet"
        if self._fault:
            return f"the controller is faulted ({self._fault})"
        self._reset_scan()
        self.state = ScanState.SCANNING
        self._start_s = self._last_visible_s = float(now)
        self._target = self._probe.pose
        self._begin(now, self._probe.pose)
        return None

    def stop(self, now: float) -> None:
        """Stop a running scan (failed: stopped); the target stays at the probe."""
        if self.state is ScanState.SCANNING:
            self._finish(ScanState.FAILED, FailReason.STOPPED, "stopped on request")
            if self._probe is not None:
                self._target = self._probe.pose

    def reset(self) -> None:
        """Back to idle, forgetting the scan (inputs are kept)."""
        self._reset_scan()

    def _finish(self, state: ScanState, reason: FailReason, detail: str) -> None:
        self.state, self.reason, self.detail = state, reason, detail

    # ------------------------------------------------------------------ method API
    @abc.abstractmethod
    def _begin(self, now: float, start: Pose) -> None:
        """A scan starts at ``start`` (world)."""

    @abc.abstractmethod
    def _plan(self, now: float, dt: float, features: Features, probe: Pose, new_image: bool) -> Plan:
        """Where to go, for a good image; ``dt`` (s) is the good time since the last step."""

    def _alpha(self) -> np.ndarray:
        """The method's alpha (empty unless an interval model)."""
        return np.zeros(0)

    # ------------------------------------------------------------------ the cycle
    def step(self, now: float) -> NavigatorOutput:
        """One decision at ``now`` (s): call it at each new image and at least at 10 Hz."""
        dt = 0.0 if self._last_step_s is None else max(0.0, now - self._last_step_s)
        self._last_step_s = now
        if self.state is ScanState.SCANNING:
            self._scan_cycle(now, dt)
        return self._output()

    def _scan_cycle(self, now: float, dt: float) -> None:
        if self._fault:
            self._finish(ScanState.FAILED, FailReason.FAULT, f"controller fault: {self._fault}")
            return
        silent = now - max(self._start_s, self._controller_s) if self._controller_s is not None else 0.0
        if silent > self.machine_config.controller_timeout_s:
            self._finish(ScanState.FAILED, FailReason.FAULT, f"the controller is silent (no status for {silent:.2f} s)")
            return
        if self._tracked and self._controller_mode != TRACKING:
            self._finish(ScanState.FAILED, FailReason.FAULT,
                         f"the controller left tracking mid-scan (mode {self._controller_mode})")
            return
        if now - self._start_s > self.machine_config.timeout_s:
            self._finish(ScanState.FAILED, FailReason.TIMEOUT, f"not centred within {self.machine_config.timeout_s} s")
            return
        f, c, p = self._features, self._confidence, self._probe
        quality = self.gate.assess(now, (f and f.stamp_s, c and c.stamp_s, p and p.stamp_s),
                                   c.mean_confidence if c else float("nan"), c.moment_normalised if c else float("nan"))
        if quality.verdict is Verdict.STALE:
            if self._stale_since is None:  # the probe stops where it is (not at the target ahead of it)
                self._stale_since = now
                self._target = self._probe.pose if self._probe is not None else self._target
            if now - self._stale_since > self.machine_config.stale_timeout_s:
                self._finish(ScanState.FAILED, FailReason.STALE,
                             f"perception stale for {self.machine_config.stale_timeout_s:g} s ({quality.detail})")
                return
            self._hold("holding", quality)
            return
        self._stale_since = None
        if quality.verdict is Verdict.POOR:
            self._restore(dt, quality)
            return
        self._hold_pose = None
        applied_tilt = self._tilt  # the tilt the probe is at (the last target's)
        self._keep_contact(dt, c)
        new_image = f.stamp_s != self._used_stamp
        if f.visible or not self._may_lose_sight():  # the out-of-sight time counts only while the rule applies
            self._last_visible_s = now
        elif now - self._last_visible_s > self.machine_config.lost_s and self._may_lose_sight():
            self._finish(ScanState.FAILED, FailReason.LOST, f"seroma out of sight for {self.machine_config.lost_s} s")
            return
        plan = self._plan(now, dt, f, self._tilted(p.pose, -applied_tilt), new_image)  # in the untilted frame
        if new_image:
            self._used_stamp = f.stamp_s
            self._diagnostics["latency_s"] = now - f.stamp_s
        self._last_plan = plan
        self._diagnostics.update(plan.diagnostics)
        self._target = self._limited(self._tilted(plan.target, self._tilt), p.pose, dt)
        self.detail = plan.stage
        if plan.done and abs(c.edge_imbalance) > self.machine_config.centred_max_imbalance:
            self.detail = f"{plan.stage}: keeping contact before centring (edge imbalance {c.edge_imbalance:+.2f})"
        elif plan.done:
            self._finish(ScanState.CENTRED, FailReason.NONE, "seroma centred")
        elif plan.exhausted:
            self._finish(ScanState.FAILED, FailReason.PREDICTION_EXHAUSTED, "the prediction ended without centring")

    def _may_lose_sight(self) -> bool:
        """False while the method's own motion may take the seroma out of view on purpose."""
        return True

    def _hold(self, stage: str, quality: Quality) -> None:
        """Stale perception: the target stays where the probe was when it went stale."""
        self.detail = f"{stage}: {quality.detail}"
        self._diagnostics["quality_stale"] = 1.0

    def _restore(self, dt: float, quality: Quality) -> None:
        """Poor image: hold where it began and tilt the lost side into the tissue."""
        probe = self._probe.pose
        if self._hold_pose is None:
            self._hold_pose = self._target if self._target is not None else probe
        c = self.machine_config
        imbalance = self._confidence.edge_imbalance
        side = quality.lost_side if abs(imbalance) <= c.align_deadband else (-1 if imbalance > 0 else 1)
        # a rotation by +theta about probe y lifts the +x end: a lost right side (+1) needs -theta
        self._tilt = float(np.clip(self._tilt - side * c.restore_tilt_rate_radps * dt,
                                   -c.max_restore_tilt_rad, c.max_restore_tilt_rad))
        hold = self._hold_pose
        self._target = self._limited(self._tilted(hold, self._tilt), probe, dt)
        self.detail = f"restoring contact: {quality.detail}"
        self._diagnostics["restore_tilt_rad"] = self._tilt

    def _keep_contact(self, dt: float, confidence: Confidence) -> None:
        """Good image: roll an uncoupled edge of the face back onto the skin (module docstring)."""
        c = self.machine_config
        imbalance = confidence.edge_imbalance
        self._diagnostics["edge_imbalance"] = imbalance
        if abs(imbalance) <= c.align_deadband:
            return
        rate = float(np.clip(c.align_gain_radps * imbalance, -c.restore_tilt_rate_radps, c.restore_tilt_rate_radps))
        self._tilt = float(np.clip(self._tilt + rate * dt, -c.max_restore_tilt_rad, c.max_restore_tilt_rad))
        self._diagnostics["restore_tilt_rad"] = self._tilt

    @staticmethod
    def _tilted(pose: Pose, tilt: float) -> Pose:
        """``pose`` turned by ``tilt`` (rad) about its own y axis (negative: a tilt taken out)."""
        if tilt == 0.0:
            return pose
        return Pose(pose.position, pose.rotation @ Rotation.from_rotvec([0.0, tilt, 0.0]).as_matrix())

    def _limited(self, goal: Pose, probe: Pose, dt: float) -> Pose:
        """``goal`` reached from the last target at the speed limits, within max_lead of the probe."""
        c = self.machine_config
        last = self._target if self._target is not None else probe
        step = goal.position - last.position
        reach = c.max_speed_mps * dt
        if np.linalg.norm(step) > reach:
            step *= reach / np.linalg.norm(step)
        position = last.position + step
        lead = position - probe.position
        tangential = lead - probe.rotation[:, 2] * (lead @ probe.rotation[:, 2])
        if np.linalg.norm(tangential) > c.max_lead_m:
            position = position - tangential * (1.0 - c.max_lead_m / np.linalg.norm(tangential))
        turn = Rotation.from_matrix(last.rotation.T @ goal.rotation).as_rotvec()
        angle_reach = c.max_angular_speed_radps * dt
        if np.linalg.norm(turn) > angle_reach:
            turn *= angle_reach / np.linalg.norm(turn)
        return Pose(position, last.rotation @ Rotation.from_rotvec(turn).as_matrix())

    def _output(self) -> NavigatorOutput:
        plan = self._last_plan
        path = plan.path if plan is not None else np.zeros((0, 7))
        stage = "" if self.state is ScanState.IDLE else (plan.stage if plan is not None else "starting")
        if self.state is ScanState.SCANNING and self.detail and not self.detail.startswith(stage):
            stage = self.detail.split(":")[0]
        return NavigatorOutput(self.state, self.reason, stage, self._target, path, self._alpha(), self.detail,
                               dict(self._diagnostics))


def pose_rows(poses: list[Pose]) -> np.ndarray:
    """(n, 7) rows [x, y, z, qx, qy, qz, qw] of poses."""
    return np.array([pose_array(p) for p in poses]) if poses else np.zeros((0, 7))
