"""Scripted expert (clinician): slides the probe over the breast until the seroma is centred.

Pure kinematics on the geometric `Phantom` (no PyBullet). The path is a clean function of
``(phantom, start, rng)``: `expert_path` returns a `SurfacePath`, the probe pose as a function of
time. `demonstrate` samples it at the image rate into a `Demonstration` (times, probe poses,
image features, robot motion). The clinician node of the full simulator reuses `SurfacePath` as
the reference the hand follows.

The path, in the phantom frame (metres, radians, seconds):

- the probe-face centre runs along the great circle of the hemisphere from the start to the
  centred pose (`Phantom.centred_probe_angles`), the beam always along the inward normal;
- the probe is carried along that arc without turning about the beam (the start frame is rotated
  about the arc's axis), so it keeps its start roll relative to the direction of motion, plus a
  small smooth roll drift. In (polar, azimuth, roll) terms the roll changes where the meridians
  turn (near the pole); the pose is what is kept;
- progress along the arc is minimum-jerk-like with a random asymmetry (peak speed earlier or
  later than mid-way), sometimes a hesitation (a dip in speed) and sometimes a small overshoot
  that is corrected before the end;
- a smooth wobble of a few tenths of a millimetre on the surface (along and across the motion)
  that vanishes (with its speed) at the start and at the end, so a demonstration starts at rest
  exactly at the start and ends at rest exactly centred.

Robot motion (`Demonstration.motion`) is the probe pose relative to its start pose, in the START
probe frame: translation ``R0^T (p(t) - p0)`` (m) and the rotation vector of ``R0^T R(t)`` (rad).
It is zero at t = 0 and does not depend on where the phantom sits in the world.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from us_common.geometry import Pose

from .image_plane import ImagePlane
from .phantom import Phantom, spherical_direction
from .scenario import ProbeStart, Scenario

FEATURE_NAMES = ("area_m2", "centroid_lateral_m", "centroid_depth_m", "visible")
MOTION_NAMES = ("dx_m", "dy_m", "dz_m", "rx_rad", "ry_rad", "rz_rad")

_PROGRESS_GRID = 2001  # samples of the progress profile over the phase [0, 1]
_WOBBLE_TERMS = 4  # sinusoids summed into one smooth wobble signal


@dataclass(frozen=True)
class ExpertStyle:
    """Ranges of the expert's human-like variation (s, m, rad, Hz); each demo draws from them."""

    duration_s: tuple[float, float] = (4.0, 9.0)
    peak_speed_phase: tuple[float, float] = (0.38, 0.62)  # about the phase of peak speed (0.5 = symmetric)
    hesitation_probability: float = 0.4
    hesitation_depth: tuple[float, float] = (0.3, 0.8)  # relative drop of the speed
    hesitation_phase: tuple[float, float] = (0.3, 0.7)
    hesitation_width: tuple[float, float] = (0.04, 0.08)  # phase, standard deviation of the dip
    overshoot_probability: float = 0.3
    overshoot_fraction: tuple[float, float] = (0.04, 0.12)  # of the arc length, corrected by the end
    wobble_rms_m: tuple[float, float] = (0.05e-3, 0.3e-3)  # per tangent axis
    wobble_frequency_hz: tuple[float, float] = (0.2, 1.0)
    roll_drift_sd_rad: float = math.radians(2.0)  # end-to-end drift of the roll about the beam
    roll_wobble_rms_rad: float = math.radians(0.5)
    rate_hz: float = 30.0  # sampling rate of a demonstration (the image rate)

    def __post_init__(self) -> None:
        for name in ("duration_s", "peak_speed_phase", "hesitation_depth", "hesitation_phase",
                     "hesitation_width", "overshoot_fraction", "wobble_rms_m", "wobble_frequency_hz"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo <= hi):
                raise ValueError(f"ExpertStyle.{name} must be a range 0 <= low <= high, got {(lo, hi)!r}")
        if self.duration_s[0] <= 0.0:
            raise ValueError(f"ExpertStyle.duration_s must be > 0 s, got {self.duration_s!r}")
        if not (0.2 <= self.peak_speed_phase[0] and self.peak_speed_phase[1] <= 0.8):
            raise ValueError(f"ExpertStyle.peak_speed_phase must lie in [0.2, 0.8], got {self.peak_speed_phase!r}")
        if self.hesitation_depth[1] >= 1.0:
            raise ValueError(f"ExpertStyle.hesitation_depth must stay below 1, got {self.hesitation_depth!r}")
        for name in ("hesitation_probability", "overshoot_probability"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"ExpertStyle.{name} must be in [0, 1], got {getattr(self, name)!r}")
        for name in ("roll_drift_sd_rad", "roll_wobble_rms_rad"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0.0):
                raise ValueError(f"ExpertStyle.{name} must be >= 0, got {getattr(self, name)!r}")
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0.0):
            raise ValueError(f"ExpertStyle.rate_hz must be > 0 Hz, got {self.rate_hz!r}")


@dataclass(frozen=True)
class SmoothNoise:
    """A smooth zero-mean signal of time: a sum of sinusoids, ``sum a_k sin(2 pi f_k t + phi_k)``."""

    amplitudes: np.ndarray
    frequencies_hz: np.ndarray
    phases_rad: np.ndarray

    @staticmethod
    def draw(rng: np.random.Generator, rms: float, frequency_hz: tuple[float, float]) -> "SmoothNoise":
        """Random sinusoids whose sum has root-mean-square ``rms``.

        Args:
            rng: the random generator (amplitude weights, frequencies, phases).
            rms: the root-mean-square of the sum (the signal's units).
            frequency_hz: (low, high) range the frequencies are drawn from (Hz).

        Returns:
            The smooth noise signal.
        """
        weights = rng.uniform(0.5, 1.0, _WOBBLE_TERMS)
        amplitudes = rms * math.sqrt(2.0) * weights / np.linalg.norm(weights)
        return SmoothNoise(amplitudes, rng.uniform(*frequency_hz, _WOBBLE_TERMS),
                           rng.uniform(0.0, 2.0 * math.pi, _WOBBLE_TERMS))

    def __call__(self, times_s: np.ndarray) -> np.ndarray:
        t = np.asarray(times_s, dtype=float)[..., None]
        return np.sum(self.amplitudes * np.sin(2.0 * math.pi * self.frequencies_hz * t + self.phases_rad), axis=-1)


@dataclass(frozen=True)
class SurfacePath:
    """The expert's probe path over the hemisphere as a function of time (phantom frame).

    ``progress`` is the fraction of the start -> goal arc reached at each phase of
    ``progress_phase`` (may exceed 1 during an overshoot; 0 at phase 0, 1 at phase 1).
    """

    radius_m: float
    duration_s: float
    start_rotation: np.ndarray  # (3, 3) start probe frame in the phantom frame
    arc_axis: np.ndarray  # (3,) unit axis of the great circle start -> goal
    arc_angle_rad: float
    progress_phase: np.ndarray
    progress: np.ndarray
    wobble_along_m: SmoothNoise
    wobble_across_m: SmoothNoise
    roll_drift_rad: float
    roll_wobble_rad: SmoothNoise

    def _checked_times(self, times_s: np.ndarray | float) -> np.ndarray:
        t = np.atleast_1d(np.asarray(times_s, dtype=float))
        if t.ndim != 1 or not np.all(np.isfinite(t)):
            raise ValueError("times must be a finite scalar or 1-D array of seconds")
        if np.any(t < -1e-9) or np.any(t > self.duration_s + 1e-9):
            raise ValueError(f"times must lie in [0, {self.duration_s:.3f}] s, got [{t.min()}, {t.max()}]")
        return np.clip(t, 0.0, self.duration_s)

    def rotations(self, times_s: np.ndarray | float) -> np.ndarray:
        """Probe frames in the phantom frame at ``times_s`` (n, 3, 3)."""
        t = self._checked_times(times_s)
        phase = t / self.duration_s
        envelope = np.sin(math.pi * phase) ** 2  # wobble and its speed vanish at the start and the end
        s = np.interp(phase, self.progress_phase, self.progress)
        base = Rotation.from_rotvec(np.outer(self.arc_angle_rad * s, self.arc_axis)) * Rotation.from_matrix(self.start_rotation)
        normal = -base.as_matrix()[:, :, 2]
        along = np.cross(self.arc_axis, normal)  # tangent in the direction of motion
        tilt = (envelope * self.wobble_along_m(t) / self.radius_m)[:, None] * self.arc_axis \
            - (envelope * self.wobble_across_m(t) / self.radius_m)[:, None] * along
        ramp = phase**2 * (3.0 - 2.0 * phase)
        roll = self.roll_drift_rad * ramp + envelope * self.roll_wobble_rad(t)
        spin = Rotation.from_rotvec(np.outer(roll, [0.0, 0.0, 1.0]))
        return (Rotation.from_rotvec(tilt) * base * spin).as_matrix()

    def poses(self, times_s: np.ndarray | float) -> list[Pose]:
        """Probe poses in the phantom frame at ``times_s`` (face on the surface)."""
        rot = self.rotations(times_s)
        return [Pose(-self.radius_m * r[:, 2], r) for r in rot]

    def angles(self, times_s: np.ndarray | float) -> np.ndarray:
        """(polar, azimuth, roll) at ``times_s`` (n, 3), as in `probe_pose_on_sphere`; roll in (-pi, pi]."""
        return angles_of_rotations(self.rotations(times_s))

    def sample_times(self, rate_hz: float) -> np.ndarray:
        """Times 0, 1/rate, 2/rate, ... up to the duration (s), the duration included.

        `expert_path` makes the duration a whole number of periods of the style's rate, so at that
        rate the samples are evenly spaced.
        """
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate must be > 0 Hz, got {rate_hz!r}")
        times = np.arange(math.floor(self.duration_s * rate_hz + 1e-9) + 1) / rate_hz
        return times if self.duration_s - times[-1] < 1e-9 else np.append(times, self.duration_s)


def angles_of_rotations(rotations: np.ndarray) -> np.ndarray:
    """(polar, azimuth, roll) (n, 3) of probe frames (n, 3, 3) whose beam is along the inward normal."""
    normal = -rotations[:, :, 2]
    polar = np.arccos(np.clip(normal[:, 2], -1.0, 1.0))
    azimuth = np.arctan2(normal[:, 1], normal[:, 0])
    e_polar = np.stack([np.cos(polar) * np.cos(azimuth), np.cos(polar) * np.sin(azimuth), -np.sin(polar)], axis=1)
    e_other = np.cross(-normal, e_polar)
    lateral = rotations[:, :, 0]
    roll = np.arctan2(np.sum(lateral * e_other, axis=1), np.sum(lateral * e_polar, axis=1))
    return np.stack([polar, azimuth, roll], axis=1)


def _progress_profile(rng: np.random.Generator, style: ExpertStyle) -> tuple[np.ndarray, np.ndarray]:
    """(phase grid, progress): minimum-jerk speed, time-warped for asymmetry, maybe a dip and an overshoot."""
    phase = np.linspace(0.0, 1.0, _PROGRESS_GRID)
    peak = float(rng.uniform(*style.peak_speed_phase))
    exponent = math.log(0.5) / math.log(peak)  # warp phase**exponent puts the speed peak at `peak`
    warped = phase**exponent
    d_warped = exponent * np.maximum(phase, 1e-12) ** (exponent - 1.0)
    speed = 30.0 * warped**2 * (1.0 - warped) ** 2 * d_warped
    if rng.uniform() < style.hesitation_probability:
        depth = rng.uniform(*style.hesitation_depth)
        centre = rng.uniform(*style.hesitation_phase)
        width = rng.uniform(*style.hesitation_width)
        speed = speed * (1.0 - depth * np.exp(-0.5 * ((phase - centre) / width) ** 2))
    progress = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(phase))])
    progress /= progress[-1]
    if rng.uniform() < style.overshoot_probability:
        bump = phase**17 * (1.0 - phase) ** 3  # zero at both ends, at rest at the end, peak at phase 0.85
        progress = progress + rng.uniform(*style.overshoot_fraction) * bump / bump.max()
    return phase, progress


def expert_path(phantom: Phantom, start: ProbeStart, rng: np.random.Generator,
                style: ExpertStyle = ExpertStyle()) -> SurfacePath:
    """The expert's path from ``start`` to the pose where the seroma is centred (phantom frame).

    Args:
        phantom: the phantom the path lies on.
        start: the probe's start on the surface (rad).
        rng: the random generator of the duration, progress profile and wobble.
        style: the expert's duration, speed profile and wobble ranges; the duration is a whole
            number of periods of ``style.rate_hz``.

    Returns:
        The surface path (phantom frame).
    """
    start_rotation = phantom.probe_pose(start.polar_rad, start.azimuth_rad, start.roll_rad).rotation
    n0 = spherical_direction(start.polar_rad, start.azimuth_rad)
    n_goal = spherical_direction(*phantom.centred_probe_angles())
    axis = np.cross(n0, n_goal)
    sin_angle = float(np.linalg.norm(axis))
    angle = math.atan2(sin_angle, float(np.dot(n0, n_goal)))
    # start already centred: no arc to follow; any tangent axis keeps the formulas valid
    axis = axis / sin_angle if sin_angle > 1e-12 else start_rotation[:, 1].copy()
    frames = max(1, round(float(rng.uniform(*style.duration_s)) * style.rate_hz))
    duration = frames / style.rate_hz  # a whole number of image periods
    phase, progress = _progress_profile(rng, style)
    wobble_rms = rng.uniform(*style.wobble_rms_m, 2)
    return SurfacePath(
        radius_m=phantom.radius_m,
        duration_s=duration,
        start_rotation=start_rotation,
        arc_axis=axis,
        arc_angle_rad=angle,
        progress_phase=phase,
        progress=progress,
        wobble_along_m=SmoothNoise.draw(rng, float(wobble_rms[0]), style.wobble_frequency_hz),
        wobble_across_m=SmoothNoise.draw(rng, float(wobble_rms[1]), style.wobble_frequency_hz),
        roll_drift_rad=float(rng.normal(0.0, style.roll_drift_sd_rad)),
        roll_wobble_rad=SmoothNoise.draw(rng, style.roll_wobble_rms_rad, style.wobble_frequency_hz),
    )


@dataclass(frozen=True)
class Demonstration:
    """One sampled expert demonstration (SI units; frames in the field names).

    ``features`` columns are `FEATURE_NAMES` (the /us/features order, from a perfect
    segmentation); ``motion`` columns are `MOTION_NAMES`: the probe pose relative to its start,
    in the start probe frame (translation m, rotation vector rad).
    """

    name: str
    times_s: np.ndarray  # (T,)
    angles_rad: np.ndarray  # (T, 3) polar, azimuth, roll in the phantom frame
    probe_positions_phantom_m: np.ndarray  # (T, 3)
    probe_rotations_phantom: np.ndarray  # (T, 3, 3)
    probe_positions_world_m: np.ndarray  # (T, 3)
    probe_rotations_world: np.ndarray  # (T, 3, 3)
    features: np.ndarray  # (T, 4)
    motion: np.ndarray  # (T, 6)
    path: SurfacePath

    @property
    def duration_s(self) -> float:
        """Duration of the demonstration (s)."""
        return float(self.times_s[-1])


def relative_motion(rotations: np.ndarray, positions_m: np.ndarray) -> np.ndarray:
    """Poses relative to the first one, in its frame.

    Args:
        rotations: probe rotations (n, 3, 3).
        positions_m: probe positions (n, 3) (m, the frame of ``rotations``).

    Returns:
        (n, 6): [translation (m), rotation vector (rad)], both in the first pose's frame.
    """
    r0, p0 = rotations[0], positions_m[0]
    translation = (positions_m - p0) @ r0
    rotvec = Rotation.from_matrix(np.einsum("ji,njk->nik", r0, rotations)).as_rotvec()
    return np.concatenate([translation, rotvec], axis=1)


def demonstrate(phantom: Phantom, start: ProbeStart, rng: np.random.Generator,
                style: ExpertStyle = ExpertStyle(), plane: ImagePlane = ImagePlane(),
                name: str = "demo") -> Demonstration:
    """Sample one expert demonstration at ``style.rate_hz``: poses, image features and robot motion.

    Args:
        phantom: the phantom to scan.
        start: the probe's start on the surface (rad).
        rng: the random generator of the path.
        style: the expert's timing and wobble ranges.
        plane: the image plane the features are taken in.
        name: the demonstration's name.

    Returns:
        The demonstration: times (s), angles (rad), probe poses in the phantom frame and in
        ``world`` (m), image features, motion relative to the first pose and the path.
    """
    path = expert_path(phantom, start, rng, style)
    times = path.sample_times(style.rate_hz)
    rotations = path.rotations(times)
    positions = -phantom.radius_m * rotations[:, :, 2]
    features = np.array([phantom.section(Pose(p, r), plane).as_array() for p, r in zip(positions, rotations)])
    world = phantom.pose_in_world
    return Demonstration(
        name=name,
        times_s=times,
        angles_rad=angles_of_rotations(rotations),
        probe_positions_phantom_m=positions,
        probe_rotations_phantom=rotations,
        probe_positions_world_m=world.transform_point(positions),
        probe_rotations_world=np.einsum("ij,njk->nik", world.rotation, rotations),
        features=features,
        motion=relative_motion(rotations, positions),
        path=path,
    )


def demonstrate_scenarios(scenarios: list[Scenario], seed: int, style: ExpertStyle = ExpertStyle(),
                          plane: ImagePlane = ImagePlane()) -> list[Demonstration]:
    """One demonstration per scenario; scenario i always gets the same draw for the same seed.

    Args:
        scenarios: the scenarios (non-empty); each names its demonstration.
        seed: the seed from which each scenario's generator is spawned.
        style: the expert's timing and wobble ranges.
        plane: the image plane the features are taken in.

    Returns:
        The demonstrations, in the order of ``scenarios``.

    Raises:
        ValueError: ``scenarios`` is empty.
    """
    if not scenarios:
        raise ValueError("no scenarios to demonstrate")
    children = np.random.SeedSequence(seed).spawn(len(scenarios))
    return [demonstrate(s.phantom(), s.probe_start, np.random.default_rng(child), style, plane, s.name)
            for s, child in zip(scenarios, children)]
