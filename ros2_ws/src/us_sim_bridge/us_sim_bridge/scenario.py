"""Scenario files: breast placement, seroma and probe start, as JSON (format version 1).

    {"version": 1, "scenarios": [
      {"name": "s001",
       "breast": {"center_xy_m": [0.03, -0.05], "yaw_rad": 0.3, "radius_m": 0.076},
       "seroma": {"center_m": [0.012, -0.02, 0.035], "radius_m": 0.012},
       "probe_start": {"polar_rad": 0.35, "azimuth_rad": 1.2, "roll_rad": 0.0}}]}

``breast.center_xy_m`` is relative to the centre of the operation area (a disc on the table, see
`OperationArea`); ``seroma.center_m`` is in the phantom frame (origin at the base centre, z up);
``probe_start`` is as in `us_sim_bridge.phantom.probe_pose_on_sphere`. Unknown extra fields are
kept on load (``extra``) and written back on save. Every error names the scenario and field.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from us_common.text_file import read_text

from .image_plane import ImagePlane
from .phantom import Phantom

FORMAT_VERSION = 1
MAX_START_POLAR_RAD = math.radians(70.0)


@dataclass(frozen=True)
class OperationArea:
    """Disc on the table where the breast may be placed (world frame, m)."""

    center_xy_m: tuple[float, float] = (0.50, 0.0)
    radius_m: float = 0.114
    table_z_m: float = 0.0


@dataclass(frozen=True)
class ProbeStart:
    """Probe start on the hemisphere (rad)."""

    polar_rad: float
    azimuth_rad: float
    roll_rad: float = 0.0


@dataclass(frozen=True)
class Scenario:
    """One placement of breast, seroma and probe start."""

    name: str
    breast_center_xy_m: tuple[float, float]
    breast_yaw_rad: float
    breast_radius_m: float
    seroma_center_m: tuple[float, float, float]
    seroma_radius_m: float
    probe_start: ProbeStart
    extra: dict[str, Any] = field(default_factory=dict, compare=False)

    def phantom(self, area: OperationArea = OperationArea()) -> Phantom:
        """The phantom of this scenario placed in ``world``."""
        cx, cy = area.center_xy_m
        base = np.array([cx + self.breast_center_xy_m[0], cy + self.breast_center_xy_m[1], area.table_z_m])
        return Phantom(base, self.breast_yaw_rad, self.breast_radius_m,
                       np.array(self.seroma_center_m), self.seroma_radius_m)

    def to_json(self) -> dict[str, Any]:
        """The JSON object of this scenario (the file format above)."""
        out = dict(self.extra)
        out.update({
            "name": self.name,
            "breast": {"center_xy_m": [float(v) for v in self.breast_center_xy_m],
                       "yaw_rad": float(self.breast_yaw_rad), "radius_m": float(self.breast_radius_m)},
            "seroma": {"center_m": [float(v) for v in self.seroma_center_m],
                       "radius_m": float(self.seroma_radius_m)},
            "probe_start": {"polar_rad": float(self.probe_start.polar_rad),
                            "azimuth_rad": float(self.probe_start.azimuth_rad),
                            "roll_rad": float(self.probe_start.roll_rad)},
        })
        return out


# --- validation -------------------------------------------------------------------------------
def _number(obj: dict, key: str, where: str) -> float:
    if key not in obj:
        raise ValueError(f"{where}: missing field '{key}'")
    value = obj[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{where}.{key}: must be a finite number, got {value!r}")
    return float(value)


def _vector(obj: dict, key: str, length: int, where: str) -> tuple[float, ...]:
    if key not in obj:
        raise ValueError(f"{where}: missing field '{key}'")
    value = obj[key]
    if not isinstance(value, list) or len(value) != length:
        raise ValueError(f"{where}.{key}: must be a list of {length} numbers, got {value!r}")
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"{where}.{key}: must hold finite numbers, got {value!r}")
    return tuple(float(v) for v in value)


def _section(obj: dict, key: str, where: str) -> dict:
    if key not in obj:
        raise ValueError(f"{where}: missing section '{key}'")
    if not isinstance(obj[key], dict):
        raise ValueError(f"{where}.{key}: must be an object, got {type(obj[key]).__name__}")
    return obj[key]


def scenario_from_json(obj: Any, where: str, area: OperationArea = OperationArea()) -> Scenario:
    """Parse and check one scenario object.

    Args:
        obj: the decoded JSON object.
        where: names the object in error messages.
        area: the operation area the breast centre must lie in.

    Returns:
        The scenario.

    Raises:
        ValueError: a field is missing, of the wrong type or out of its range (named in the message).
    """
    if not isinstance(obj, dict):
        raise ValueError(f"{where}: must be an object, got {type(obj).__name__}")
    name = obj.get("name")
    if not isinstance(name, str) or not name:
        raise ValueError(f"{where}.name: must be a non-empty string, got {name!r}")
    where = f"{where} ('{name}')"
    breast = _section(obj, "breast", where)
    seroma = _section(obj, "seroma", where)
    start = _section(obj, "probe_start", where)
    center_xy = _vector(breast, "center_xy_m", 2, f"{where}.breast")
    yaw = _number(breast, "yaw_rad", f"{where}.breast")
    radius = _number(breast, "radius_m", f"{where}.breast") if "radius_m" in breast else 0.076
    if not 0.02 <= radius <= 0.20:
        raise ValueError(f"{where}.breast.radius_m: must be in [0.02, 0.20] m, got {radius}")
    if math.hypot(*center_xy) > area.radius_m + 1e-12:
        raise ValueError(
            f"{where}.breast.center_xy_m: {list(center_xy)} is {math.hypot(*center_xy):.4f} m from the "
            f"centre of the operation area, outside its radius {area.radius_m} m"
        )
    s_center = _vector(seroma, "center_m", 3, f"{where}.seroma")
    s_radius = _number(seroma, "radius_m", f"{where}.seroma")
    if s_radius <= 0:
        raise ValueError(f"{where}.seroma.radius_m: must be > 0, got {s_radius}")
    if float(np.linalg.norm(s_center)) + s_radius >= radius:
        raise ValueError(f"{where}.seroma: does not fit inside the breast (|center| + radius >= {radius} m)")
    if s_center[2] - s_radius <= 0:
        raise ValueError(f"{where}.seroma: reaches below the breast base (center z - radius <= 0)")
    polar = _number(start, "polar_rad", f"{where}.probe_start")
    if not 0.0 <= polar <= MAX_START_POLAR_RAD:
        raise ValueError(
            f"{where}.probe_start.polar_rad: must be in [0, {MAX_START_POLAR_RAD:.3f}] rad, got {polar}"
        )
    azimuth = _number(start, "azimuth_rad", f"{where}.probe_start")
    roll = _number(start, "roll_rad", f"{where}.probe_start") if "roll_rad" in start else 0.0
    extra = {k: v for k, v in obj.items() if k not in ("name", "breast", "seroma", "probe_start")}
    return Scenario(name, (center_xy[0], center_xy[1]), yaw, radius, (s_center[0], s_center[1], s_center[2]),
                    s_radius, ProbeStart(polar, azimuth, roll), extra)


def scenarios_from_json(doc: Any, source: str = "scenario file",
                        area: OperationArea = OperationArea()) -> list[Scenario]:
    """Parse and check a whole scenario document.

    Args:
        doc: the decoded JSON document ({"version": 1, "scenarios": [...]}).
        source: names the document in error messages.
        area: the operation area the breast centres must lie in.

    Returns:
        The scenarios, in file order.

    Raises:
        ValueError: wrong top level or version, no scenarios, an invalid scenario or duplicate names.
    """
    if not isinstance(doc, dict):
        raise ValueError(f"{source}: top level must be an object with 'version' and 'scenarios'")
    if doc.get("version") != FORMAT_VERSION:
        raise ValueError(f"{source}: unsupported version {doc.get('version')!r} (this reader knows {FORMAT_VERSION})")
    items = doc.get("scenarios")
    if not isinstance(items, list) or not items:
        raise ValueError(f"{source}: 'scenarios' must be a non-empty list")
    scenarios = [scenario_from_json(obj, f"{source}: scenarios[{i}]", area) for i, obj in enumerate(items)]
    names = [s.name for s in scenarios]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ValueError(f"{source}: duplicate scenario names {dupes}")
    return scenarios


def load_scenarios(path: str | os.PathLike, area: OperationArea = OperationArea()) -> list[Scenario]:
    """Read a scenario file.

    Args:
        path: the JSON file (format version 1).
        area: the operation area the breast centres must lie in.

    Returns:
        The scenarios, in file order.

    Raises:
        ValueError: the file is not valid JSON or not a valid scenario document (naming the problem).
        FileNotFoundError: the file does not exist.
    """
    path = Path(path)
    try:
        doc = json.loads(read_text(path, "scenario file"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    return scenarios_from_json(doc, str(path), area)


def save_scenarios(path: str | os.PathLike, scenarios: list[Scenario]) -> None:
    """Write a scenario file (format version 1).

    Args:
        path: the JSON file to write.
        scenarios: the scenarios to write.
    """
    doc = {"version": FORMAT_VERSION, "scenarios": [s.to_json() for s in scenarios]}
    Path(path).write_text(json.dumps(doc, indent=1) + "\n")


def scenario_seed(scenario: Scenario) -> int:
    """A reproducible 63-bit seed from the scenario's whole content (name, placement, extra fields).

    Seeds everything random that belongs to a scenario (tissue texture, image noise), so a
    scenario renders the same wherever it comes from.
    """
    text = json.dumps(scenario.to_json(), sort_keys=True, separators=(",", ":"))
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little") >> 1


# --- random scenarios -------------------------------------------------------------------------
@dataclass(frozen=True)
class ScenarioRanges:
    """Ranges the generator draws from (m, rad)."""

    breast_radius_m: tuple[float, float] = (0.076, 0.076)
    seroma_radius_m: tuple[float, float] = (0.008, 0.014)
    seroma_depth_m: tuple[float, float] = (0.012, 0.035)  # skin to seroma centre, along the normal
    seroma_polar_rad: tuple[float, float] = (0.0, math.radians(40.0))
    start_offset_m: tuple[float, float] = (0.010, 0.030)  # surface distance, start to centred pose
    max_visible_fraction: float = 0.6  # start: visible area < this x the central cross-section


def is_partly_visible(phantom: Phantom, start: ProbeStart, plane: ImagePlane = ImagePlane(),
                      max_visible_fraction: float = 0.6) -> bool:
    """True when the start image shows some, but less than a fraction, of the seroma's largest section.

    Args:
        phantom: the phantom.
        start: the probe's start on the surface (rad).
        plane: the image plane.
        max_visible_fraction: the visible area must be below this fraction of the largest section.

    Returns:
        Whether the seroma is visible but less than ``max_visible_fraction`` of it.
    """
    section = phantom.section(phantom.probe_pose(start.polar_rad, start.azimuth_rad, start.roll_rad), plane)
    largest = math.pi * phantom.seroma_radius_m**2
    return section.visible and section.area_m2 < max_visible_fraction * largest


def random_scenario(rng: np.random.Generator, name: str, area: OperationArea = OperationArea(),
                    ranges: ScenarioRanges = ScenarioRanges(), plane: ImagePlane = ImagePlane()) -> Scenario:
    """Draw one scenario whose probe start shows the seroma only partly.

    Args:
        rng: the random generator.
        name: the scenario's name.
        area: the operation area the breast centre is drawn in.
        ranges: the ranges of the breast, seroma and start offset (m, rad).
        plane: the image plane (the seroma must be within its depth).

    Returns:
        The scenario.

    Raises:
        ValueError: no scenario with a partly visible start in 1000 draws (widen the ranges).
    """
    for _ in range(1000):
        r_area = area.radius_m * math.sqrt(rng.uniform())
        phi = rng.uniform(-math.pi, math.pi)
        center_xy = (r_area * math.cos(phi), r_area * math.sin(phi))
        yaw = float(rng.uniform(-math.pi, math.pi))
        radius = float(rng.uniform(*ranges.breast_radius_m))
        s_radius = float(rng.uniform(*ranges.seroma_radius_m))
        depth = float(rng.uniform(max(ranges.seroma_depth_m[0], s_radius + 0.003), ranges.seroma_depth_m[1]))
        s_polar = float(rng.uniform(*ranges.seroma_polar_rad))
        s_azimuth = float(rng.uniform(-math.pi, math.pi))
        dist = radius - depth
        s_center = dist * np.array([math.sin(s_polar) * math.cos(s_azimuth),
                                    math.sin(s_polar) * math.sin(s_azimuth), math.cos(s_polar)])
        if s_center[2] - s_radius <= 0.005 or depth + s_radius > plane.depth_m - 0.003:
            continue
        phantom = Phantom(np.zeros(3), yaw, radius, s_center, s_radius)
        # start: move along the surface from the centred pose by an arc in a random direction
        goal_polar, goal_azimuth = phantom.centred_probe_angles()
        offset = float(rng.uniform(*ranges.start_offset_m)) / radius
        heading = rng.uniform(-math.pi, math.pi)
        start_dir = _geodesic_step(goal_polar, goal_azimuth, heading, offset)
        polar = float(math.acos(np.clip(start_dir[2], -1.0, 1.0)))
        azimuth = float(math.atan2(start_dir[1], start_dir[0]))
        roll = float(rng.uniform(-math.pi / 2, math.pi / 2))
        if polar > MAX_START_POLAR_RAD:
            continue
        start = ProbeStart(polar, azimuth, roll)
        if not is_partly_visible(phantom, start, plane, ranges.max_visible_fraction):
            continue
        return Scenario(name, center_xy, yaw, radius, tuple(float(v) for v in s_center), s_radius, start)
    raise ValueError("could not draw a scenario with a partly visible start in 1000 tries; widen the ranges")


def _geodesic_step(polar: float, azimuth: float, heading: float, angle: float) -> np.ndarray:
    """Unit vector reached from (polar, azimuth) by a great-circle arc ``angle`` along ``heading``."""
    n = np.array([math.sin(polar) * math.cos(azimuth), math.sin(polar) * math.sin(azimuth), math.cos(polar)])
    e_polar = np.array([math.cos(polar) * math.cos(azimuth), math.cos(polar) * math.sin(azimuth), -math.sin(polar)])
    e_azimuth = np.cross(n, e_polar)
    tangent = math.cos(heading) * e_polar + math.sin(heading) * e_azimuth
    return math.cos(angle) * n + math.sin(angle) * tangent


def generate_scenarios(count: int, seed: int, area: OperationArea = OperationArea(),
                       ranges: ScenarioRanges = ScenarioRanges(), prefix: str = "s",
                       accept: Callable[[Scenario], bool] | None = None) -> list[Scenario]:
    """``count`` random scenarios, the same for the same seed (and the same ``accept``).

    Args:
        count: the number of scenarios (>= 1).
        seed: the random seed.
        area: the operation area the breast centres are drawn in.
        ranges: the ranges of the breast, seroma and start offset (m, rad).
        prefix: the name prefix (names are the prefix and a zero-padded index from 1).
        accept: optional filter: keeps only the scenarios it returns True for, drawing again
            otherwise; e.g. `us_sim_bridge.world.SimWorld.is_reachable` keeps only starts the arm
            can reach.

    Returns:
        The scenarios.

    Raises:
        ValueError: ``count`` < 1, or no acceptable scenario in 100 draws.
    """
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    rng = np.random.default_rng(seed)
    width = max(3, len(str(count)))
    scenarios: list[Scenario] = []
    for i in range(count):
        name = f"{prefix}{i + 1:0{width}d}"
        for _ in range(100):
            scenario = random_scenario(rng, name, area, ranges)
            if accept is None or accept(scenario):
                break
        else:
            raise ValueError(f"no acceptable scenario for {name} in 100 draws; check the area and ranges")
        scenarios.append(scenario)
    return scenarios
