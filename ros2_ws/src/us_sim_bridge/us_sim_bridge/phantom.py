"""Geometric breast phantom: a hemisphere on the table with a spherical seroma inside.

Frames (all right-handed, metres, radians):

- ``world`` (= ``panda_link0``): z up; the table top is the plane z = ``table_z``.
- ``phantom``: origin at the centre of the breast's base (on the table), z up, turned by
  ``yaw_rad`` about the world z axis.
- ``probe``: origin at the probe-face centre, z along the beam (into tissue), x along the array
  (lateral), y = z x x (elevation).

A probe pose on the surface is given by the polar angle from the vertical, the azimuth about it
(both in the phantom frame) and a roll of the array about the beam. The beam runs along the inward
surface normal, so it passes through the base centre. With roll 0 the lateral axis points along the
meridian towards a larger polar angle.

The image features here are those a perfect segmentation gives: the section of the seroma by the
image plane (the probe x-z plane), clipped to the field of view (`ImagePlane`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from us_common.geometry import Pose

from .image_plane import ImagePlane


def rot_z(angle_rad: float) -> np.ndarray:
    """Rotation matrix about z (3, 3)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class SeromaSection:
    """Section of the seroma by the image plane, clipped to the field of view (SI units).

    ``centroid_lateral_m`` and ``centroid_depth_m`` are in the probe frame (x and z). When the
    seroma is not visible, area and centroid are 0 and ``visible`` is False.
    """

    area_m2: float
    centroid_lateral_m: float
    centroid_depth_m: float
    visible: bool
    full_area_m2: float  # area of the unclipped section circle (0 when the plane misses the seroma)

    def as_array(self) -> np.ndarray:
        """[area_m2, centroid_lateral_m, centroid_depth_m, visible] (the /us/features order)."""
        return np.array(
            [self.area_m2, self.centroid_lateral_m, self.centroid_depth_m, float(self.visible)]
        )


@dataclass(frozen=True)
class Phantom:
    """A hemispherical breast with a spherical seroma, placed on the table.

    ``base_center_world`` is the phantom-frame origin in ``world`` (m); ``seroma_center`` is in the
    phantom frame (m).
    """

    base_center_world: np.ndarray
    yaw_rad: float
    radius_m: float
    seroma_center: np.ndarray
    seroma_radius_m: float

    def __post_init__(self) -> None:
        c = np.asarray(self.seroma_center, dtype=float)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise ValueError(f"seroma centre must be 3 finite numbers (m), got {self.seroma_center!r}")
        if not (np.isfinite(self.radius_m) and self.radius_m > 0):
            raise ValueError(f"breast radius must be > 0 m, got {self.radius_m!r}")
        if not (np.isfinite(self.seroma_radius_m) and self.seroma_radius_m > 0):
            raise ValueError(f"seroma radius must be > 0 m, got {self.seroma_radius_m!r}")
        if np.linalg.norm(c) + self.seroma_radius_m >= self.radius_m:
            raise ValueError(
                f"seroma (centre {c.tolist()}, radius {self.seroma_radius_m}) does not fit inside "
                f"the breast of radius {self.radius_m}"
            )
        if c[2] - self.seroma_radius_m <= 0.0:
            raise ValueError(f"seroma reaches below the breast base (centre z {c[2]}, radius {self.seroma_radius_m})")
        object.__setattr__(self, "seroma_center", c)
        object.__setattr__(self, "base_center_world", np.asarray(self.base_center_world, dtype=float))

    # --- frames ---------------------------------------------------------------------------
    @property
    def pose_in_world(self) -> Pose:
        """The phantom frame in ``world``."""
        return Pose(self.base_center_world.copy(), rot_z(self.yaw_rad))

    @property
    def seroma_center_world(self) -> np.ndarray:
        """Seroma centre in ``world`` (m)."""
        return self.pose_in_world.transform_point(self.seroma_center)

    # --- surface --------------------------------------------------------------------------
    def surface_point(self, polar_rad: float, azimuth_rad: float) -> np.ndarray:
        """Point on the hemisphere (phantom frame, m).

        Args:
            polar_rad: the polar angle from +z (rad).
            azimuth_rad: the azimuth about z (rad).

        Returns:
            The surface point (3,) (m, phantom frame).
        """
        return self.radius_m * spherical_direction(polar_rad, azimuth_rad)

    def probe_pose(self, polar_rad: float, azimuth_rad: float, roll_rad: float,
                   indentation_m: float = 0.0) -> Pose:
        """Probe frame in the phantom frame, face on the surface (pressed in by ``indentation_m``).

        Args:
            polar_rad: the polar angle of the contact point from +z (rad).
            azimuth_rad: its azimuth about z (rad).
            roll_rad: the roll about the beam (rad; see `probe_pose_on_sphere`).
            indentation_m: how far the face is pressed in along the beam (m).

        Returns:
            The probe pose in the phantom frame.
        """
        return probe_pose_on_sphere(self.radius_m - indentation_m, polar_rad, azimuth_rad, roll_rad)

    def probe_pose_world(self, polar_rad: float, azimuth_rad: float, roll_rad: float,
                         indentation_m: float = 0.0) -> Pose:
        """Probe frame in ``world``.

        Args:
            polar_rad, azimuth_rad, roll_rad, indentation_m: as for `probe_pose`.

        Returns:
            The probe pose in ``world``.
        """
        return self.pose_in_world.compose(self.probe_pose(polar_rad, azimuth_rad, roll_rad, indentation_m))

    def centred_probe_angles(self) -> tuple[float, float]:
        """(polar, azimuth) where the beam passes through the seroma centre (the standard plane).

        Every beam runs through the base centre, so the seroma is centred laterally and cut
        through its middle when the probe sits where the ray base centre -> seroma centre meets
        the surface. Any roll keeps it centred.
        """
        c = self.seroma_center
        polar = float(np.arccos(np.clip(c[2] / np.linalg.norm(c), -1.0, 1.0)))
        azimuth = float(np.arctan2(c[1], c[0]))
        return polar, azimuth

    # --- image features -------------------------------------------------------------------
    def section(self, probe_in_phantom: Pose, plane: ImagePlane = ImagePlane(),
                samples: int = 512) -> SeromaSection:
        """The seroma section seen by a probe at ``probe_in_phantom`` (perfect segmentation).

        Args:
            probe_in_phantom: the probe frame in the phantom frame.
            plane: the image plane (aperture and depth, m).
            samples: lateral strips the section is integrated over (see `section_of_sphere`).

        Returns:
            The section's area, centroid and visibility.
        """
        return section_of_sphere(
            probe_in_phantom.inverse_transform_point(self.seroma_center),
            self.seroma_radius_m, plane, samples,
        )


def spherical_direction(polar_rad: float, azimuth_rad: float) -> np.ndarray:
    """Unit vector at a polar angle from +z and an azimuth about z (3,).

    Args:
        polar_rad: the polar angle from +z (rad).
        azimuth_rad: the azimuth about z (rad).

    Returns:
        The unit vector (3,).
    """
    sp = np.sin(polar_rad)
    return np.array([sp * np.cos(azimuth_rad), sp * np.sin(azimuth_rad), np.cos(polar_rad)])


def probe_pose_on_sphere(radius_m: float, polar_rad: float, azimuth_rad: float,
                         roll_rad: float) -> Pose:
    """Probe frame on a sphere centred at the origin: beam along the inward normal.

    Roll 0 puts the lateral axis along the meridian, towards a larger polar angle; a positive roll
    turns it about the beam axis (right-hand rule about +z_probe).

    Args:
        radius_m: the sphere's radius (m): the distance of the probe origin from the centre.
        polar_rad: the polar angle of the probe origin from +z (rad).
        azimuth_rad: its azimuth about z (rad).
        roll_rad: the roll about the beam (rad).

    Returns:
        The probe pose in the sphere's frame.
    """
    n = spherical_direction(polar_rad, azimuth_rad)
    e_polar = np.array([np.cos(polar_rad) * np.cos(azimuth_rad),
                        np.cos(polar_rad) * np.sin(azimuth_rad),
                        -np.sin(polar_rad)])
    z = -n
    x0 = e_polar
    y0 = np.cross(z, x0)
    c, s = np.cos(roll_rad), np.sin(roll_rad)
    x = c * x0 + s * y0
    y = np.cross(z, x)
    return Pose(radius_m * n, np.column_stack([x, y, z]))


def section_of_sphere(center_in_probe: np.ndarray, radius_m: float, plane: ImagePlane,
                      samples: int = 512) -> SeromaSection:
    """Section of a sphere (centre in the probe frame) by the image plane, clipped to the view.

    The circle of the section is integrated column by column over ``samples`` lateral strips (area
    error well below 0.1 % for a 12 mm seroma at the default of 512).

    Args:
        center_in_probe: the sphere's centre (3,) (m, probe frame).
        radius_m: the sphere's radius (m).
        plane: the image plane (aperture and depth, m).
        samples: the number of lateral strips.

    Returns:
        The visible section's area (m^2), centroid (lateral, depth; m), whether any of it is in
        view, and the area of the full section (m^2).
    """
    cx, cy, cz = (float(v) for v in center_in_probe)
    if abs(cy) >= radius_m:
        return SeromaSection(0.0, 0.0, 0.0, False, 0.0)
    rho = float(np.sqrt(radius_m**2 - cy**2))
    full_area = float(np.pi * rho**2)
    half = plane.aperture_m / 2.0
    lo, hi = max(cx - rho, -half), min(cx + rho, half)
    if hi <= lo:
        return SeromaSection(0.0, 0.0, 0.0, False, full_area)
    edges = np.linspace(lo, hi, samples + 1)
    u = 0.5 * (edges[:-1] + edges[1:])
    du = edges[1] - edges[0]
    half_chord = np.sqrt(np.clip(rho**2 - (u - cx) ** 2, 0.0, None))
    top = np.clip(cz - half_chord, 0.0, plane.depth_m)
    bottom = np.clip(cz + half_chord, 0.0, plane.depth_m)
    length = bottom - top
    area = float(np.sum(length) * du)
    if area <= 0.0:
        return SeromaSection(0.0, 0.0, 0.0, False, full_area)
    lateral = float(np.sum(u * length) * du / area)
    depth = float(np.sum(0.5 * (top + bottom) * length) * du / area)
    return SeromaSection(area, lateral, depth, True, full_area)
