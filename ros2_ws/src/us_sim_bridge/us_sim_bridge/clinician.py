"""The simulated clinician (ROS-free): a hand that pushes the probe along the expert path.

The admittance controller is in ``hand_guiding`` mode: the probe is free in its x-y plane (it
moves at about ``force / 100 N s/m``), the force along the beam is regulated to the set contact
force, and the contact moment rolls the beam onto the surface normal. `Clinician` is the person's
hand on it: every control period it returns the hand wrench (world frame, force at and torque about
the probe origin, N and N m) that pulls the probe towards the reference pose of the expert's
`SurfacePath` (`us_sim_bridge.expert`, human-like speed, hesitations, overshoots and wobble).

The hand law (frames: ``world``; ``n`` = the beam, probe z):

- position on the surface: ``e = P(s_ref - s)``, the vector from the probe's point on the breast
  surface (the face centre projected radially onto the sphere) to the reference's, with ``P``
  removing its component along the beam. Force ``F = K e + K_i integral(e) dt``, at most
  ``max_force_n``; the integral (at most ``max_integral_force_n``, frozen while the force
  saturates or while the probe lags beyond ``slow_down_error_m[1]`` and still moves, where the
  person waits rather than pushes harder) is the person pushing harder while the probe lags: it
  takes up the controller's damping, the gel friction and the force deadband. A probe that lags
  beyond it and stands still (below ``centred_speed_mps``) is stuck in the gel's static friction:
  the person pushes harder then too, else ``K e`` alone could stay below the friction for good.
  The hand never pushes along the beam: the controller regulates that axis, so the contact force
  stays the controller's;
- roll about the beam: ``tau = (K_r e_r + K_ir integral(e_r) dt) n`` with ``e_r`` the reference's
  rotation relative to the probe's, about the beam; at most ``max_torque_nm``;
- tilt (rx, ry): no hand torque: the contact rolls the beam onto the normal, as the expert path has
  it (its tilt wobble is below 0.3 degrees);
- pace: a person slows down when the probe lags. The path's clock (the phase of the reference)
  runs at real speed while the tracking error is below ``slow_down_error_m[0]`` and stops at
  ``slow_down_error_m[1]`` (linear in between), so the probe never falls far behind. A period
  longer than ``max_period_s`` (the caller was held up) advances the path's clock and the integral
  by ``max_period_s`` only.

States: ``idle`` (a path loaded) -> `start` -> ``preparing`` (waiting until the controller holds the
set force in hand guiding) -> ``guiding`` (the hand follows the path, then holds the centred pose)
-> ``centred`` (the path is done and the probe has settled at its end: the seroma is centred; the
hand lets go) or ``failed`` with a reason (`FailReason`). Times are seconds of the caller's clock
(sim time in the node); poses are `us_common.geometry.Pose` of the probe frame in ``world``.
"""
from __future__ import annotations

import enum
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from us_common.geometry import Pose

from .expert import FEATURE_NAMES, ExpertStyle, SurfacePath, expert_path
from .phantom import Phantom
from .scenario import OperationArea, Scenario, scenario_seed


class Phase(str, enum.Enum):
    """What the clinician is doing (the values are the state names on /scan/status)."""

    IDLE = "idle"
    PREPARING = "preparing"
    GUIDING = "guiding"
    CENTRED = "centred"
    FAILED = "failed"

    @property
    def final(self) -> bool:
        """True for the states a demonstration ends in."""
        return self in (Phase.CENTRED, Phase.FAILED)


class FailReason(str, enum.Enum):
    """Why a demonstration failed."""

    NONE = ""
    CONTROLLER_NOT_READY = "controller_not_ready"  # never held the set force in hand guiding
    CONTROLLER_FAULT = "controller_fault"  # the admittance controller latched a fault
    CONTACT_LOST = "contact_lost"
    STALE_POSE = "stale_pose"  # no probe pose for too long
    OFF_PATH = "off_path"  # the probe is far from the reference
    TIMEOUT = "timeout"  # not centred in time
    STOPPED = "stopped"  # stopped from outside (a reset, a new scenario)


@dataclass(frozen=True)
class HandParams:
    """Gains, limits and tolerances of the hand (SI units: m, rad, s, N, N m)."""

    stiffness_n_per_m: float = 1500.0
    integral_gain_n_per_m_s: float = 6000.0
    max_force_n: float = 15.0
    max_integral_force_n: float = 6.0
    roll_stiffness_nm_per_rad: float = 1.5  # 3.0 went into a growing roll oscillation in the loaded graph
    roll_integral_gain_nm_per_rad_s: float = 4.0
    max_torque_nm: float = 0.3
    max_integral_torque_nm: float = 0.1
    slow_down_error_m: tuple[float, float] = (0.6e-3, 1.4e-3)
    centred_position_tolerance_m: float = 0.3e-3
    centred_roll_tolerance_rad: float = math.radians(1.0)
    centred_speed_mps: float = 1.0e-3
    centred_dwell_s: float = 0.3
    settle_timeout_s: float = 5.0  # after the path's end, to be centred
    prepare_timeout_s: float = 5.0
    off_path_error_m: float = 0.01
    contact_lost_timeout_s: float = 0.5
    stale_pose_timeout_s: float = 0.5
    speed_filter_time_constant_s: float = 0.05
    max_period_s: float = 0.02  # a longer period (the caller was held up) counts as this long

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            values = value if isinstance(value, tuple) else (value,)
            if not all(math.isfinite(v) and v >= 0.0 for v in values):
                raise ValueError(f"HandParams.{name} must be finite and >= 0, got {value!r}")
        lo, hi = self.slow_down_error_m
        if not 0.0 < lo < hi:
            raise ValueError(f"HandParams.slow_down_error_m must be 0 < low < high, got {self.slow_down_error_m!r}")
        for name in ("max_force_n", "centred_dwell_s", "settle_timeout_s", "prepare_timeout_s",
                     "off_path_error_m", "contact_lost_timeout_s", "stale_pose_timeout_s", "max_period_s"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"HandParams.{name} must be > 0, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class ControllerView:
    """What the clinician knows of the admittance controller (from its status)."""

    ready: bool  # in hand_guiding, active, the contact force at the (final) set force
    in_contact: bool
    fault: str = ""  # "" when none


def controller_view(status: Mapping[str, str], previous_setpoint_n: float | None, settled_n: float) -> ControllerView:
    """The controller as the clinician sees it, from the admittance's /scan/status values.

    Args:
        status: the key/values of one status (docs/admittance.md: mode, state, fault,
            contact_force_n, force_setpoint_n, in_contact).
        previous_setpoint_n: ``force_setpoint_n`` of the status before (None: none yet); ready
            needs the set force to have stopped ramping, i.e. the same in two statuses.
        settled_n: ready needs the contact force within this of the set force (N).

    Raises:
        ValueError: a key is missing or a number does not parse.
    """
    try:
        force, setpoint = float(status["contact_force_n"]), float(status["force_setpoint_n"])
        mode, state, fault, contact = status["mode"], status["state"], status["fault"], status["in_contact"]
    except KeyError as exc:
        raise ValueError(f"controller status lacks {exc}") from None
    ready = (mode == "hand_guiding" and state == "active" and fault == "none"
             and previous_setpoint_n is not None and setpoint == previous_setpoint_n
             and abs(force - setpoint) <= settled_n)
    return ControllerView(ready=ready, in_contact=contact == "true", fault="" if fault == "none" else fault)


def image_shows_centred(values: Sequence[float], labels: Sequence[str], tolerance_m: float) -> bool:
    """Whether /us/features show the seroma visible with ``|centroid_lateral_m| <= tolerance_m``.

    Args:
        values: the feature values.
        labels: their names (the layout label; empty: the /us/features order `FEATURE_NAMES`).
        tolerance_m: lateral tolerance (m).

    Raises:
        ValueError: the labels lack ``visible`` or ``centroid_lateral_m``, or do not match the values.
    """
    labels = tuple(labels) or FEATURE_NAMES
    if len(labels) != len(values):
        raise ValueError(f"{len(values)} feature values for {len(labels)} labels {list(labels)}")
    named = dict(zip(labels, values))
    try:
        visible, lateral = float(named["visible"]), float(named["centroid_lateral_m"])
    except KeyError as exc:
        raise ValueError(f"features lack {exc} (labels {list(labels)})") from None
    return visible > 0.5 and math.isfinite(lateral) and abs(lateral) <= tolerance_m


@dataclass(frozen=True)
class HandCommand:
    """One period's result: the hand wrench (world) and the clinician's state."""

    force_n: np.ndarray  # (3,) world, applied at the probe origin
    torque_nm: np.ndarray  # (3,) world
    phase: Phase
    reason: FailReason
    progress: float  # phase of the reference along the path, 0..1
    path_error_m: float  # surface distance probe -> reference now (nan before guiding)
    max_path_error_m: float  # largest so far in this demonstration
    roll_error_rad: float  # reference roll about the beam minus the probe's
    elapsed_s: float  # since guiding began (0 before)

    @property
    def wrench(self) -> np.ndarray:
        """[Fx, Fy, Fz, Mx, My, Mz] (6,) world."""
        return np.concatenate([self.force_n, self.torque_nm])


def surface_point(sphere_centre: np.ndarray, radius_m: float, point: np.ndarray) -> np.ndarray:
    """The point of a sphere radially above/below ``point``.

    Args:
        sphere_centre: the sphere's centre (3,) (m).
        radius_m: the sphere's radius (m).
        point: the point to project (3,) (m, the same frame as ``sphere_centre``).

    Returns:
        The point on the sphere along the ray from the centre through ``point`` (3,) (m, same frame).

    Raises:
        ValueError: ``point`` is at the sphere centre (no direction).
    """
    d = np.asarray(point, dtype=float) - sphere_centre
    norm = float(np.linalg.norm(d))
    if norm < 1e-9:
        raise ValueError("point at the sphere centre has no surface point")
    return sphere_centre + radius_m * d / norm


def _clip_norm(vector: np.ndarray, limit: float) -> tuple[np.ndarray, bool]:
    norm = float(np.linalg.norm(vector))
    if norm > limit:
        return vector * (limit / norm), True
    return vector, False


def _roll_error(reference: np.ndarray, probe: np.ndarray) -> float:
    """Rotation (rad) of ``reference`` relative to ``probe`` about the probe's beam (world rotations)."""
    rotvec = Rotation.from_matrix(reference @ probe.T).as_rotvec()
    return float(rotvec @ probe[:, 2])


class Clinician:
    """The simulated clinician's hand and its state machine, for one demonstration at a time.

    Each control period it returns the hand wrench (world frame, force at and torque about the probe
    origin, N and N m) that pulls the probe along the reference of the expert's `SurfacePath`, the
    admittance controller being in ``hand_guiding``; the hand law and the states (``idle`` ->
    ``preparing`` -> ``guiding`` -> ``centred`` or ``failed``) are in the module docstring. Times
    are seconds of the caller's clock (sim time in the node).

    Args:
        params: gains, limits and tolerances of the hand (SI units).
    """

    def __init__(self, params: HandParams = HandParams()) -> None:
        self.params = params
        self.path: SurfacePath | None = None
        self.phantom: Phantom | None = None
        self.phase = Phase.IDLE
        self.reason = FailReason.NONE
        self._clear()

    def _clear(self) -> None:
        self._path_time = 0.0  # the reference's time along the path (s), slowed when the probe lags
        self._last_now: float | None = None
        self._start_time: float | None = None  # of `start` (preparing) or of guiding
        self._integral = np.zeros(3)
        self._roll_integral = 0.0
        self._last_position: np.ndarray | None = None
        self._speed = 0.0
        self._error = math.nan
        self._max_error = 0.0
        self._roll = math.nan
        self._since_pose: float | None = None  # time of the last pose
        self._since_contact: float | None = None
        self._centred_since: float | None = None
        self._guiding_since: float | None = None

    # ---------------------------------------------------------------- control
    def load(self, phantom: Phantom, path: SurfacePath) -> None:
        """Load a new demonstration, ending any running one (back to ``idle``).

        Args:
            phantom: the phantom the path lies on.
            path: the expert's path (phantom frame).
        """
        self.phantom, self.path = phantom, path
        self.phase, self.reason = Phase.IDLE, FailReason.NONE
        self._clear()

    def start(self, now: float) -> str | None:
        """Begin the loaded demonstration at ``now`` (s); returns why not, or None."""
        if self.path is None:
            return "no scenario loaded"
        if self.phase in (Phase.PREPARING, Phase.GUIDING):
            return f"already {self.phase.value}"
        if self.phase.final:
            return f"demonstration already {self.phase.value}: reset the scenario first"
        self._clear()
        self.phase = Phase.PREPARING
        self._start_time = now
        return None

    def stop(self) -> None:
        """End a running demonstration (failed: stopped); the hand lets go."""
        if self.phase in (Phase.PREPARING, Phase.GUIDING):
            self._fail(FailReason.STOPPED)

    def reference_pose(self, path_time_s: float) -> Pose:
        """The expert's probe pose (world, face on the surface) at ``path_time_s`` of the path."""
        if self.path is None or self.phantom is None:
            raise ValueError("no path loaded")
        t = min(max(path_time_s, 0.0), self.path.duration_s)
        return self.phantom.pose_in_world.compose(self.path.poses(t)[0])

    def step(self, now: float, probe: Pose | None, controller: ControllerView | None,
             features_centred: bool | None = None) -> HandCommand:
        """One period at ``now`` (s): the hand wrench for the coming period and the state.

        Args:
            now: the clock (s); steps backwards are treated as a zero period.
            probe: the probe pose in ``world`` now, or None when it is stale.
            controller: the admittance controller's latest status, or None when unknown.
            features_centred: whether the image shows the seroma centred (None: not checked).

        Returns:
            The hand command; a zero wrench outside ``guiding``.
        """
        # a person does not leap ahead when the hand was not looked after for a while
        dt = 0.0 if self._last_now is None else min(max(0.0, now - self._last_now), self.params.max_period_s)
        self._last_now = now
        if probe is not None:
            self._track_speed(probe.position, dt)
            self._since_pose = now
        if self.phase is Phase.PREPARING:
            self._prepare(now, probe, controller)
            dt = 0.0  # guiding, if it begins now, begins at `now`
        if self.phase is Phase.GUIDING:
            return self._guide(now, dt, probe, controller, features_centred)
        return self._command(np.zeros(3), np.zeros(3), now)

    # ---------------------------------------------------------------- internals
    def _track_speed(self, position: np.ndarray, dt: float) -> None:
        if self._last_position is not None and dt > 0.0:
            raw = float(np.linalg.norm(position - self._last_position)) / dt
            alpha = 1.0 - math.exp(-dt / max(self.params.speed_filter_time_constant_s, 1e-9))
            self._speed += alpha * (raw - self._speed)
        self._last_position = np.array(position, dtype=float)

    def _fail(self, reason: FailReason) -> None:
        self.phase, self.reason = Phase.FAILED, reason

    def _prepare(self, now: float, probe: Pose | None, controller: ControllerView | None) -> None:
        if controller is not None and controller.fault:
            self._fail(FailReason.CONTROLLER_FAULT)
        elif controller is not None and controller.ready and probe is not None:
            self.phase = Phase.GUIDING
            self._guiding_since = self._since_contact = now
        elif now - self._start_time > self.params.prepare_timeout_s:
            self._fail(FailReason.CONTROLLER_NOT_READY)

    def _guide(self, now: float, dt: float, probe: Pose | None, controller: ControllerView | None,
               features_centred: bool | None) -> HandCommand:
        p = self.params
        if controller is not None and controller.fault:
            self._fail(FailReason.CONTROLLER_FAULT)
        elif (controller is not None and not controller.in_contact
              and now - self._since_contact > p.contact_lost_timeout_s):
            self._fail(FailReason.CONTACT_LOST)
        elif probe is None and now - self._since_pose > p.stale_pose_timeout_s:
            self._fail(FailReason.STALE_POSE)
        elif now - self._guiding_since > self.path.duration_s + p.settle_timeout_s:
            self._fail(FailReason.TIMEOUT)
        if controller is None or controller.in_contact:
            self._since_contact = now
        if self.phase is not Phase.GUIDING or probe is None:
            return self._command(np.zeros(3), np.zeros(3), now)

        reference = self.reference_pose(self._path_time)
        centre, radius = self.phantom.base_center_world, self.phantom.radius_m
        beam = probe.rotation[:, 2]
        offset = surface_point(centre, radius, reference.position) - surface_point(centre, radius, probe.position)
        error = offset - (offset @ beam) * beam
        self._error = float(np.linalg.norm(offset))
        self._max_error = max(self._max_error, self._error)
        self._roll = _roll_error(reference.rotation, probe.rotation)
        if self._error > p.off_path_error_m:
            self._fail(FailReason.OFF_PATH)
            return self._command(np.zeros(3), np.zeros(3), now)

        force, saturated = _clip_norm(p.stiffness_n_per_m * error + p.integral_gain_n_per_m_s * self._integral,
                                      p.max_force_n)
        lo, hi = p.slow_down_error_m
        stuck = self._speed <= p.centred_speed_mps  # held by static friction: waiting would not free it
        if not saturated and (self._error <= hi or stuck):  # lagging far behind, a person waits rather than pushes
            integral = self._integral + error * dt
            integral -= (integral @ beam) * beam  # only what the hand can push: in the surface plane
            self._integral = _clip_norm(integral, p.max_integral_force_n / max(p.integral_gain_n_per_m_s, 1e-12))[0]
        torque = p.roll_stiffness_nm_per_rad * self._roll + p.roll_integral_gain_nm_per_rad_s * self._roll_integral
        if abs(torque) < p.max_torque_nm:
            limit = p.max_integral_torque_nm / max(p.roll_integral_gain_nm_per_rad_s, 1e-12)
            self._roll_integral = float(np.clip(self._roll_integral + self._roll * dt, -limit, limit))
        torque = float(np.clip(torque, -p.max_torque_nm, p.max_torque_nm))

        pace = float(np.clip((hi - self._error) / (hi - lo), 0.0, 1.0))
        self._path_time = min(self.path.duration_s, self._path_time + pace * dt)

        if self._is_centred(now, features_centred):
            self.phase = Phase.CENTRED
            return self._command(np.zeros(3), np.zeros(3), now)
        return self._command(force, torque * beam, now)

    def _is_centred(self, now: float, features_centred: bool | None) -> bool:
        p = self.params
        settled = (self._path_time >= self.path.duration_s
                   and self._error <= p.centred_position_tolerance_m
                   and abs(self._roll) <= p.centred_roll_tolerance_rad
                   and self._speed <= p.centred_speed_mps
                   and features_centred is not False)
        if not settled:
            self._centred_since = None
            return False
        if self._centred_since is None:
            self._centred_since = now
        return now - self._centred_since >= p.centred_dwell_s

    def _command(self, force: np.ndarray, torque: np.ndarray, now: float) -> HandCommand:
        guiding_since = self._guiding_since
        return HandCommand(
            force_n=np.asarray(force, dtype=float), torque_nm=np.asarray(torque, dtype=float),
            phase=self.phase, reason=self.reason,
            progress=0.0 if self.path is None else self._path_time / self.path.duration_s,
            path_error_m=self._error, max_path_error_m=self._max_error, roll_error_rad=self._roll,
            elapsed_s=0.0 if guiding_since is None else max(0.0, now - guiding_since),
        )


@dataclass(frozen=True)
class DemonstrationPlan:
    """The phantom and the expert path a clinician demonstrates on one scenario."""

    scenario: Scenario
    phantom: Phantom
    path: SurfacePath


def plan_demonstration(scenario: Scenario, seed: int = 0, area: OperationArea = OperationArea(),
                       style: ExpertStyle = ExpertStyle()) -> DemonstrationPlan:
    """The phantom of ``scenario`` and its expert path, drawn from (the scenario's content, ``seed``).

    The same scenario and seed always give the same path, wherever the scenario comes from.

    Args:
        scenario: the scenario to demonstrate.
        seed: extra seed of the path draw, combined with the scenario's own seed.
        area: the operation area that places the phantom in ``world``.
        style: the expert's speed, hesitation and wobble ranges.

    Returns:
        The scenario, its phantom and the expert path (phantom frame).
    """
    rng = np.random.default_rng(np.random.SeedSequence([scenario_seed(scenario), int(seed)]))
    phantom = scenario.phantom(area)
    return DemonstrationPlan(scenario, phantom, expert_path(phantom, scenario.probe_start, rng, style))


def path_deviation(path: SurfacePath, phantom: Phantom, positions_world: np.ndarray,
                   samples: int = 4001) -> np.ndarray:
    """Distance (m) of each probe position to the expert path, on the breast surface.

    Both are projected radially onto the sphere before the distance is taken.

    Args:
        path: the expert path (phantom frame).
        phantom: the phantom the path lies on (gives its pose in ``world``, centre and radius).
        positions_world: probe positions (n, 3) (m, world frame).
        samples: the number of times the path is sampled at, evenly over its duration.

    Returns:
        The distance of each position to the nearest path sample (n,) (m).
    """
    centre, radius = phantom.base_center_world, phantom.radius_m
    times = np.linspace(0.0, path.duration_s, samples)
    curve = phantom.pose_in_world.transform_point(-radius * path.rotations(times)[:, :, 2])
    d = np.asarray(positions_world, dtype=float) - centre
    points = centre + radius * d / np.linalg.norm(d, axis=1, keepdims=True)
    return np.array([float(np.min(np.linalg.norm(curve - q, axis=1))) for q in points])
