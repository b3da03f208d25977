"""One scan of the running graph judged from the simulator's ground truth (ROS-free).

`ScanRecord` collects what a scan produced (the client of `usscan.scan.session` fills it from the
topics); `judge` turns it into a `ScanOutcome`. Success (issue 12): the navigator says centred,
and when it says so the seroma centre (``/sim/ground_truth/seroma``, probe frame) lies within 3 mm
of the image's centre line laterally (probe x) and within 3 mm of the image plane in elevation
(probe y), the ground-truth mask shows it, the contact force is within 2 N of the set force, the
force limit was never reached during the scan (no ``force_limit`` fault of the controller, the
peak contact force from ``/ft/wrench`` below the hard limit), all within 60 s of sim time.

The contact force is the F/T reading without the tool's weight (`us_admittance.wrench_filter`):
the magnitude of the external force on the probe, as the controller's hard limit sees it.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from us_admittance.wrench_filter import contact_force, external_wrench, tool_gravity_reading
from us_common.robot_description import ProbeGeometry

LATERAL_TOLERANCE_M = 3e-3
ELEVATION_TOLERANCE_M = 3e-3
FORCE_TOLERANCE_N = 2.0
TIME_LIMIT_S = 60.0
FINAL_FORCE_WINDOW_S = 0.1  # the final contact force: the mean over this long before the end
_PROBE = ProbeGeometry()


def contact_forces(wrenches: np.ndarray, rotations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(magnitude of the external force (n,), force along the beam (n,)) of F/T readings, N.

    Args:
        wrenches: (n, 6) /ft/wrench readings (probe frame, the flange on the tool).
        rotations: (n, 3, 3) the probe's orientation in world at each reading.
    """
    norms, along = [], []
    for reading, rotation in zip(np.asarray(wrenches, float), np.asarray(rotations, float)):
        gravity = tool_gravity_reading(rotation, _PROBE.tool_mass_kg, np.array(_PROBE.tool_com_in_probe_m))
        external = external_wrench(reading, gravity)
        norms.append(float(np.linalg.norm(external[:3])))
        along.append(float(contact_force(external)))
    return np.array(norms), np.array(along)


def path_length_m(positions: np.ndarray) -> float:
    """The length (m) of a polyline of probe positions (n, 3)."""
    positions = np.asarray(positions, float)
    return float(np.sum(np.linalg.norm(np.diff(positions, axis=0), axis=1))) if len(positions) > 1 else 0.0


FINAL_STATES = ("centred", "failed")  # the navigator's states that end a scan


@dataclass
class ScanRecord:
    """What one scan produced, on the sim clock (s); filled while the scan runs.

    Attributes:
        start_s: sim time of /scan/start.
        end_s: sim time when the navigator said it was done (or the scan was stopped).
        state, reason: the navigator's final state and reason.
        side: the elevation side the navigator chose (0 for the servo).
        pose_t, positions, rotations: /probe/pose during the scan.
        wrench_t, wrenches: /ft/wrench during the scan, with the probe rotation at each.
        force_limit_fault: the controller latched force_limit during the scan.
        force_setpoint_n: the controller's force setpoint at the end.
        hard_limit_n: the controller's force limit.
        seroma_probe_m: the ground-truth seroma centre (probe frame) of the first image at or after the end.
        visible: the ground-truth mask of that image shows the seroma.
        features_t, features: /us/features of the images after the start ([area, lateral, depth, visible]), at
            their image's time.
        alpha_t, alpha: the mean of /scan/alpha during the scan.
        latencies_s: the navigator's image-to-target latencies (one per image).
        compute_s: the navigator core's computation for each of those images (s of wall time).
        wall_s: wall-clock seconds of the trial (reset, settling and scan).
        settled_force_n: the controller's contact force when the scan started.
        end_status: the navigator's first final status of this scan (`note_navigator`).
    """

    start_s: float = 0.0
    end_s: float = 0.0
    state: str = "idle"
    reason: str = "none"
    side: float = 0.0
    pose_t: list[float] = field(default_factory=list)
    positions: list[np.ndarray] = field(default_factory=list)
    rotations: list[np.ndarray] = field(default_factory=list)
    wrench_t: list[float] = field(default_factory=list)
    wrenches: list[np.ndarray] = field(default_factory=list)
    wrench_rotations: list[np.ndarray] = field(default_factory=list)
    force_limit_fault: bool = False
    force_setpoint_n: float = math.nan
    hard_limit_n: float = 20.0
    seroma_probe_m: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    visible: bool = False
    features_t: list[float] = field(default_factory=list)
    features: list[np.ndarray] = field(default_factory=list)
    alpha_t: list[float] = field(default_factory=list)
    alpha: list[float] = field(default_factory=list)
    latencies_s: list[float] = field(default_factory=list)
    compute_s: list[float] = field(default_factory=list)
    wall_s: float = 0.0
    settled_force_n: float = math.nan
    end_status: dict[str, str] | None = None

    def note_navigator(self, values: dict[str, str], arrived_s: float) -> None:
        """Keep the navigator's first final status of this scan: the scan's end.

        The navigator repeats its final state at every later image, and a client reads the status only
        after its wait returns, by which time a later one may have come: taking the newest would end
        the scan one or more images late on a busy machine. Only a status decided at or after
        ``start_s`` counts (a late one of the previous scan does not).

        Args:
            values: the status's key-values (``state``, ``time_s``: the sim time of its decision).
            arrived_s: the client's sim time when it came (s), used when ``time_s`` is missing.
        """
        if self.end_status is not None or values.get("state") not in FINAL_STATES:
            return
        try:
            decided_s = float(values.get("time_s", "nan"))
        except ValueError:
            decided_s = math.nan
        if (decided_s if math.isfinite(decided_s) else arrived_s) >= self.start_s - 1e-6:
            self.end_status = dict(values)


@dataclass
class ScanOutcome:
    """One trial (mm in the ``*_mm`` fields, else SI); ``series`` holds the time series for plots."""

    scenario: str
    method: str
    success: bool
    reason: str
    navigator_state: str
    duration_s: float
    peak_force_n: float
    final_force_n: float
    force_setpoint_n: float
    final_lateral_mm: float
    final_elevation_mm: float
    visible: bool
    path_length_mm: float
    force_limit_hit: bool
    side: float
    latency_p50_ms: float
    latency_p95_ms: float
    wall_s: float
    real_time_factor: float
    scenario_index: int = -1
    settled_force_n: float = math.nan
    series: dict[str, list] = field(default_factory=dict, repr=False)

    def summary(self) -> dict:
        """The trial without its series (JSON-ready)."""
        return {k: v for k, v in asdict(self).items() if k != "series"}


def _samples_until(times: list[float], end_s: float) -> int:
    """How many of the samples at ``times`` (s, in arrival order) belong to a scan ending at ``end_s``: up to
    the last one stamped at or before it (a clock that jumped back mid-scan keeps the samples after the jump)."""
    return next((k + 1 for k in range(len(times) - 1, -1, -1) if times[k] <= end_s + 1e-9), 0)


def judge(scenario: str, method: str, record: ScanRecord, scenario_index: int = -1) -> ScanOutcome:
    """The outcome of a scan (module docstring).

    Args:
        scenario: the scenario's name.
        method: the navigation method.
        record: what the session recorded during the scan.
        scenario_index: the placement's index (-1: unknown).

    Returns:
        The outcome and its time series; ``reason`` is the navigator's reason when it failed,
        ``centred_off_target`` when it said centred but the ground truth disagrees, ``none`` on
        success.
    """
    duration = record.end_s - record.start_s
    # the scan ends at the navigator's last decision; the samples the session received after it (the sim
    # runs on until the session sees the end, longer on a fast machine) are not part of it
    n_wrench, n_pose = _samples_until(record.wrench_t, record.end_s), _samples_until(record.pose_t, record.end_s)
    n_features = _samples_until(record.features_t, record.end_s)
    norms, along = (contact_forces(np.array(record.wrenches[:n_wrench]), np.array(record.wrench_rotations[:n_wrench]))
                    if n_wrench else (np.zeros(0), np.zeros(0)))
    wrench_t = np.array(record.wrench_t[:n_wrench])
    peak = float(norms.max()) if norms.size else math.nan
    window = (wrench_t >= record.end_s - FINAL_FORCE_WINDOW_S) & (wrench_t <= record.end_s)
    final_force = float(np.mean(along[window])) if window.any() else (float(along[-1]) if along.size else math.nan)
    limit_hit = bool(record.force_limit_fault or (norms.size and peak >= record.hard_limit_n))
    lateral, elevation = (float(v) for v in record.seroma_probe_m[:2])
    centred = record.state == "centred"
    success = bool(centred and abs(lateral) <= LATERAL_TOLERANCE_M and abs(elevation) <= ELEVATION_TOLERANCE_M
                   and record.visible and abs(final_force - record.force_setpoint_n) <= FORCE_TOLERANCE_N
                   and not limit_hit and duration <= TIME_LIMIT_S)
    reason = "none" if success else ("centred_off_target" if centred else record.reason)
    latencies = np.array(record.latencies_s, float)
    latencies = latencies[np.isfinite(latencies)]
    p50, p95 = (np.percentile(latencies, [50, 95]) * 1e3) if latencies.size else (math.nan, math.nan)
    positions = np.array(record.positions[:n_pose]) if n_pose else np.zeros((0, 3))
    keep = slice(None, None, max(1, len(positions) // 1500))  # at most ~1500 points per series in the report
    series = {
        "pose_t": [t - record.start_s for t in record.pose_t[:n_pose][keep]], "position": positions[keep].tolist(),
        "force_t": (wrench_t[keep] - record.start_s).tolist() if wrench_t.size else [],
        "force_n": along[keep].tolist(),
        "features_t": [t - record.start_s for t in record.features_t[:n_features]],
        "features": [np.asarray(f).tolist() for f in record.features[:n_features]],
        "alpha_t": [t - record.start_s for t in record.alpha_t], "alpha": list(record.alpha),
    }
    return ScanOutcome(scenario, method, success, reason, record.state, float(duration), peak, final_force,
                       float(record.force_setpoint_n), lateral * 1e3, elevation * 1e3, bool(record.visible),
                       path_length_m(positions) * 1e3, limit_hit, float(record.side), float(p50), float(p95),
                       float(record.wall_s), float(duration / record.wall_s) if record.wall_s > 0 else 0.0,
                       scenario_index, float(record.settled_force_n), series)
