"""``usscan render-dataset``: a labelled image set for a scenario file, in the BUSI layout.

    usscan render-dataset --scenarios FILE --out DIR [--per-scenario N] [augmentation options]

For every scenario it renders ``N`` frames (at least one): frame 0 at the scenario's start pose
exactly, the others spread along the great-circle path from the start to the centred pose (the
standard plane), each displaced around that path point (surface arc jitter, roll jitter, press-in
depth). Some frames are "partial contact": the probe tilted about its elevation axis so that one
end of the array lifts off, or a gel gap that uncouples a run of columns at one edge. Each
scenario gets its own gain / dynamic range / noise level (the augmentation ranges) and its own
tissue (speckle seeded by the scenario content).

Output in ``DIR``: ``<scenario>_<k>.png`` (uint8 B-mode) + ``<scenario>_<k>_mask.png`` (0 / 255),
``labels.csv`` (pose and ground-truth features per image) and ``dataset.json`` (what was rendered).
The images depend only on the scenario content, the options and ``--seed``: the same file gives
the same images, bit for bit. Re-rendering into a folder that holds an earlier render replaces it.
"""
from __future__ import annotations

import argparse
import csv
import hashlib
import json
import math
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from us_common.geometry import Pose

from .contact_model import indentation_for_force
from .image_plane import ImagePlane
from .phantom import Phantom
from .scenario import Scenario, load_scenarios, scenario_seed
from .ultrasound_renderer import RenderParams, RenderResult, UltrasoundRenderer, column_indentation, \
    coupling_from_indentation

LABEL_FIELDS = ("name", "scenario", "index", "polar_rad", "azimuth_rad", "roll_rad", "indentation_m",
                "tilt_rad", "gel_gap_columns", "visible", "area_m2", "centroid_lateral_m", "centroid_depth_m",
                "seroma_x_m", "seroma_y_m", "seroma_z_m")


@dataclass(frozen=True)
class DatasetOptions:
    """How many frames per scenario and the augmentation ranges (SI units, rad, dB)."""

    per_scenario: int = 8
    seed: int = 0
    arc_jitter_m: float = 0.003  # surface displacement around the path point
    roll_jitter_rad: float = 0.25
    indentation_m: tuple[float, float] = (1.0e-3, 4.0e-3)
    partial_contact: float = 0.2  # share of frames 1.. with a tilt or a gel gap
    tilt_rad: tuple[float, float] = (math.radians(4.0), math.radians(10.0))
    gain_jitter_db: float = 4.0
    dynamic_range_db: tuple[float, float] = (50.0, 60.0)
    noise_amplitude: tuple[float, float] = (0.01, 0.05)

    def __post_init__(self) -> None:
        if self.per_scenario < 1:
            raise ValueError(f"--per-scenario must be >= 1, got {self.per_scenario}")
        if not 0.0 <= self.partial_contact <= 1.0:
            raise ValueError(f"--partial-contact must be in [0, 1], got {self.partial_contact}")
        for name in ("indentation_m", "tilt_rad", "dynamic_range_db", "noise_amplitude"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(f"{name}: need low <= high, got {lo}, {hi}")
        if self.dynamic_range_db[0] <= 0 or self.noise_amplitude[0] < 0:
            raise ValueError("dynamic range must be > 0 dB and noise >= 0")
        for name in ("arc_jitter_m", "roll_jitter_rad", "gain_jitter_db"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class FramePose:
    """Where one frame is taken (phantom frame angles, m, rad) and its partial-contact setting."""

    polar_rad: float
    azimuth_rad: float
    roll_rad: float
    indentation_m: float
    tilt_rad: float = 0.0
    gel_gap_columns: int = 0

    def pose(self, phantom: Phantom) -> Pose:
        """The probe frame in the phantom frame (tilted about its elevation axis at the face)."""
        base = phantom.probe_pose(self.polar_rad, self.azimuth_rad, self.roll_rad, self.indentation_m)
        c, s = math.cos(self.tilt_rad), math.sin(self.tilt_rad)
        return Pose(base.position, base.rotation @ np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]))


def _unit(polar: float, azimuth: float) -> np.ndarray:
    return np.array([math.sin(polar) * math.cos(azimuth), math.sin(polar) * math.sin(azimuth), math.cos(polar)])


def _angles(direction: np.ndarray) -> tuple[float, float]:
    d = direction / np.linalg.norm(direction)
    return float(math.acos(np.clip(d[2], -1.0, 1.0))), float(math.atan2(d[1], d[0]))


def _slerp(a: np.ndarray, b: np.ndarray, u: float) -> np.ndarray:
    angle = math.acos(float(np.clip(a @ b, -1.0, 1.0)))
    if angle < 1e-9:
        return a.copy()
    return (math.sin((1 - u) * angle) * a + math.sin(u * angle) * b) / math.sin(angle)


def frame_poses(scenario: Scenario, options: DatasetOptions, rng: np.random.Generator) -> list[FramePose]:
    """The frames of one scenario: the start, then points along the way to the centred pose.

    Args:
        scenario: the scenario (its phantom and probe start).
        options: frames per scenario and the jitter / partial-contact ranges.
        rng: the random generator of the jitter.

    Returns:
        ``options.per_scenario`` frame poses, the first at the start pose.
    """
    phantom = scenario.phantom()
    start = scenario.probe_start
    start_dir = _unit(start.polar_rad, start.azimuth_rad)
    goal_dir = _unit(*phantom.centred_probe_angles())
    poses = [FramePose(start.polar_rad, start.azimuth_rad, start.roll_rad, indentation_for_force(2.0))]
    n = options.per_scenario
    for k in range(1, n):
        u = k / (n - 1)
        direction = _slerp(start_dir, goal_dir, u)
        # jitter: a random tangent step of up to arc_jitter_m
        tangent = np.cross(direction, rng.normal(size=3))
        tangent /= np.linalg.norm(tangent)
        arc = options.arc_jitter_m * math.sqrt(rng.uniform()) / phantom.radius_m
        direction = math.cos(arc) * direction + math.sin(arc) * tangent
        polar, azimuth = _angles(direction)
        polar = min(polar, math.radians(80.0))
        roll = start.roll_rad + float(rng.uniform(-options.roll_jitter_rad, options.roll_jitter_rad))
        indentation = float(rng.uniform(*options.indentation_m))
        tilt, gap = 0.0, 0
        if rng.uniform() < options.partial_contact:
            if rng.uniform() < 0.5:
                tilt = float(rng.uniform(*options.tilt_rad)) * (1 if rng.uniform() < 0.5 else -1)
            else:
                gap = int(rng.integers(20, 110)) * (1 if rng.uniform() < 0.5 else -1)
        poses.append(FramePose(polar, azimuth, roll, indentation, tilt, gap))
    return poses


def scenario_params(options: DatasetOptions, rng: np.random.Generator, base: RenderParams = RenderParams()
                    ) -> RenderParams:
    """The render parameters of one scenario (one scanner setting per patient).

    Args:
        options: the gain, dynamic range and noise ranges (dB, re tissue).
        rng: the random generator of the draw.
        base: the parameters the draw starts from.

    Returns:
        ``base`` with a drawn gain, dynamic range and noise amplitude.
    """
    return replace(base,
                   gain_db=base.gain_db + float(rng.uniform(-options.gain_jitter_db, options.gain_jitter_db)),
                   dynamic_range_db=float(rng.uniform(*options.dynamic_range_db)),
                   noise_amplitude=float(rng.uniform(*options.noise_amplitude)))


def _gel_gap(width: int, columns: int) -> np.ndarray:
    """Coupling factor with ``|columns|`` uncoupled columns at the left (> 0) or right (< 0) edge."""
    c = np.arange(width, dtype=float)
    if columns < 0:
        c = c[::-1]
    u = np.clip((c - abs(columns)) / 6.0, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def render_frame(renderer: UltrasoundRenderer, phantom: Phantom, frame: FramePose, rng: np.random.Generator
                 ) -> RenderResult:
    """One frame at a `FramePose` (gel gaps multiply the contact coupling).

    Args:
        renderer: the scenario's renderer.
        phantom: the scenario's phantom.
        frame: where the frame is taken and its partial-contact setting.
        rng: the random generator of the electronic noise.

    Returns:
        The rendered image and its seroma mask.
    """
    pose = frame.pose(phantom)
    coupling = None
    if frame.gel_gap_columns:
        plane = renderer.plane
        contact = coupling_from_indentation(column_indentation(phantom, pose, plane), renderer.params)
        coupling = contact * _gel_gap(plane.width_px, frame.gel_gap_columns)
    return renderer.render(phantom, pose, rng, coupling)


def _labels(name: str, scenario: Scenario, index: int, frame: FramePose, result: RenderResult,
            plane: ImagePlane) -> dict:
    rows, cols = np.nonzero(result.mask)
    area = float(rows.size * plane.row_spacing_m * plane.col_spacing_m)
    lateral = float(plane.lateral_centres_m()[cols].mean()) if rows.size else 0.0
    depth = float(plane.depth_centres_m()[rows].mean()) if rows.size else 0.0
    c = result.seroma_center_probe
    return {"name": name, "scenario": scenario.name, "index": index, "polar_rad": frame.polar_rad,
            "azimuth_rad": frame.azimuth_rad, "roll_rad": frame.roll_rad, "indentation_m": frame.indentation_m,
            "tilt_rad": frame.tilt_rad, "gel_gap_columns": frame.gel_gap_columns, "visible": int(rows.size > 0),
            "area_m2": area, "centroid_lateral_m": lateral, "centroid_depth_m": depth,
            "seroma_x_m": float(c[0]), "seroma_y_m": float(c[1]), "seroma_z_m": float(c[2])}


def _clear_previous(out: Path) -> None:
    """Remove the files of an earlier render-dataset run in ``out`` (nothing else)."""
    if not (out / "dataset.json").exists():
        return
    labels = out / "labels.csv"
    if labels.exists():
        with labels.open() as f:
            for row in csv.DictReader(f):
                for suffix in (".png", "_mask.png"):
                    (out / (row["name"] + suffix)).unlink(missing_ok=True)
        labels.unlink()
    (out / "dataset.json").unlink()


class _Progress:
    """A progress line on stderr: redrawn in place on a terminal, every 10 % otherwise."""

    def __init__(self, total: int) -> None:
        self.total = total
        self.tty = sys.stderr.isatty()
        self.last_decile = -1

    def update(self, done: int, label: str) -> None:
        text = f"render-dataset: {done}/{self.total} images ({100 * done // self.total}%) {label}"
        if self.tty:
            print("\r" + text + "\033[K", end="", file=sys.stderr, flush=True)
        elif 10 * done // self.total != self.last_decile:
            self.last_decile = 10 * done // self.total
            print(text, file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.tty:
            print(file=sys.stderr)


def render_dataset(scenarios: list[Scenario], out: Path, options: DatasetOptions = DatasetOptions(),
                   plane: ImagePlane = ImagePlane(), progress: bool = True) -> list[dict]:
    """Render the set into ``out`` (BUSI layout: name.png + name_mask.png, and labels.csv).

    Args:
        scenarios: the scenarios to render.
        out: the output folder (created; previous images cleared).
        options: frames per scenario and the augmentation ranges.
        plane: the image plane.
        progress: print a progress line.

    Returns:
        The label rows (also written to labels.csv).

    Raises:
        OSError: an image could not be written.
    """
    out.mkdir(parents=True, exist_ok=True)
    _clear_previous(out)
    total = len(scenarios) * options.per_scenario
    rows: list[dict] = []
    done = 0
    report = _Progress(total) if progress else None
    for scenario in scenarios:
        seed = scenario_seed(scenario)
        rng = np.random.default_rng([seed, options.seed & 0xFFFFFFFF])
        renderer = UltrasoundRenderer(scenario_params(options, rng), plane, tissue_seed=seed)
        phantom = scenario.phantom()
        for index, frame in enumerate(frame_poses(scenario, options, rng)):
            result = render_frame(renderer, phantom, frame, rng)
            name = f"{scenario.name}_{index:03d}"
            if not (cv2.imwrite(str(out / f"{name}.png"), result.image)
                    and cv2.imwrite(str(out / f"{name}_mask.png"), result.mask.astype(np.uint8) * 255)):
                raise OSError(f"could not write images into {out}")
            rows.append(_labels(name, scenario, index, frame, result, plane))
            done += 1
            if report is not None:
                report.update(done, scenario.name)
    if report is not None:
        report.close()
    with (out / "labels.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=LABEL_FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    return rows


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this command's options to ``parser``."""
    d = DatasetOptions()
    parser.add_argument("--scenarios", required=True, type=Path, help="scenario file (JSON, format version 1)")
    parser.add_argument("--out", required=True, type=Path, help="output folder (BUSI layout: name.png + name_mask.png)")
    parser.add_argument("--per-scenario", type=int, default=d.per_scenario,
                        help=f"frames per scenario, the first at the start pose (default {d.per_scenario})")
    parser.add_argument("--seed", type=int, default=d.seed,
                        help="extra seed for the pose and augmentation draws (default 0)")
    parser.add_argument("--partial-contact", type=float, default=d.partial_contact,
                        help=f"share of frames with a tilted probe or a gel gap (default {d.partial_contact})")
    parser.add_argument("--gain-jitter-db", type=float, default=d.gain_jitter_db,
                        help=f"per-scenario gain drawn in +-this (dB, default {d.gain_jitter_db})")
    parser.add_argument("--noise", type=float, nargs=2, metavar=("LOW", "HIGH"), default=list(d.noise_amplitude),
                        help="per-scenario electronic noise amplitude range, re tissue (default %(default)s)")
    parser.add_argument("--dynamic-range-db", type=float, nargs=2, metavar=("LOW", "HIGH"),
                        default=list(d.dynamic_range_db), help="per-scenario dynamic range (dB, default %(default)s)")
    parser.add_argument("--clean", action="store_true",
                        help="no augmentation: default gain, dynamic range and noise, no partial contact, no jitter")
    parser.add_argument("--no-progress", action="store_true", help="do not print the progress line")


def options_from_args(args: argparse.Namespace) -> DatasetOptions:
    """The `DatasetOptions` of parsed command-line arguments."""
    if args.clean:
        base = RenderParams()
        return DatasetOptions(per_scenario=args.per_scenario, seed=args.seed, arc_jitter_m=0.0, roll_jitter_rad=0.0,
                              indentation_m=(3e-3, 3e-3), partial_contact=0.0, gain_jitter_db=0.0,
                              dynamic_range_db=(base.dynamic_range_db, base.dynamic_range_db),
                              noise_amplitude=(base.noise_amplitude, base.noise_amplitude))
    return DatasetOptions(per_scenario=args.per_scenario, seed=args.seed, partial_contact=args.partial_contact,
                          gain_jitter_db=args.gain_jitter_db, noise_amplitude=tuple(args.noise),
                          dynamic_range_db=tuple(args.dynamic_range_db))


def run(args: argparse.Namespace) -> int:
    """Run the command with the parsed ``args``; returns the exit code (0 on success)."""
    options = options_from_args(args)
    scenarios = load_scenarios(args.scenarios)
    plane = ImagePlane()
    rows = render_dataset(scenarios, args.out, options, plane, progress=not args.no_progress)
    digest = hashlib.sha256(args.scenarios.read_bytes()).hexdigest()
    meta = {"scenario_file": str(args.scenarios), "scenario_file_sha256": digest, "scenarios": len(scenarios),
            "images": len(rows), "options": {k: v for k, v in options.__dict__.items()},
            "image": {"width_px": plane.width_px, "height_px": plane.height_px,
                      "row_spacing_m": plane.row_spacing_m, "col_spacing_m": plane.col_spacing_m,
                      "rows": "depth from the probe face", "columns": "lateral, along +x_probe"},
            "mask": "seroma pixels in coupled columns, 0 / 255"}
    (args.out / "dataset.json").write_text(json.dumps(meta, indent=1) + "\n")
    visible = sum(r["visible"] for r in rows)
    print(f"wrote {len(rows)} images ({visible} showing the seroma) for {len(scenarios)} scenarios to {args.out}")
    return 0
