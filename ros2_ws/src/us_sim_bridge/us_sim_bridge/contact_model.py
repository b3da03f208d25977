"""Compliant contact between the flat probe face and the hemispherical breast (penalty model).

The tissue is not a PyBullet collision body: the simulator computes the geometric indentation of
the probe face into the sphere and applies the resulting force itself, which keeps the
force-indentation curve exactly the one documented here, smooth, and independent of the solver.

Geometry (phantom frame, metres): the face is the rectangle ``|x| <= half_width``,
``|y| <= half_thickness`` in the probe x-y plane at the probe origin. Its point closest to the
sphere centre is the contact point ``q``; the indentation is ``d = R - |q|`` (> 0 in contact) and
the outward surface normal is ``n = q / |q|``. When the face lies flat on the sphere, ``q`` is the
foot of the perpendicular from the centre, ``n`` is ``-z_probe`` and ``d`` is the depth the face is
pushed in along the beam. Tissue exists only above the table (``q_z >= 0``).

Force on the probe (Hunt-Crossley normal force + regularised Coulomb friction, gel-lubricated):

    F_n = k * d**1.5 * (1 + c * d_dot)        (>= 0; d_dot = indentation rate, m/s)
    F_t = -mu * F_n * v_t / sqrt(|v_t|**2 + v_eps**2)   (v_t = tangential slip velocity)
    F   = F_n * n + F_t,  applied at q.

With the defaults (k = 3.0e4 N/m^1.5) the static curve is 0.95 N at 1 mm, 2.7 N at 2 mm,
4.9 N at 3 mm, 7.6 N at 4 mm, 10.6 N at 5 mm; its slope is 1.5 k sqrt(d) = 1.4 / 2.0 / 2.5 / 2.8 /
3.2 N/mm there, i.e. a few N per mm like tissue-mimicking breast phantoms.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ContactParams:
    """Parameters of the tissue contact law (Hunt-Crossley normal force, regularised Coulomb friction).

    Args:
        stiffness_n_per_m_1_5: k in F = k d^1.5 (N/m^1.5, > 0).
        exponent: the exponent of the indentation d (in [1, 3]).
        damping_s_per_m: c, the Hunt-Crossley damping: relative force per (m/s) of indentation rate
            (s/m, >= 0).
        friction_coefficient: mu of the probe on gel-covered skin (>= 0).
        slip_velocity_m_s: v_eps, the friction regularisation (m/s, > 0): full friction above a few
            mm/s.

    Raises:
        ValueError: a parameter is not finite or is out of its range.
    """

    stiffness_n_per_m_1_5: float = 3.0e4  # k in F = k d^1.5
    exponent: float = 1.5
    damping_s_per_m: float = 2.0  # c: Hunt-Crossley damping, relative force per (m/s) of indentation rate
    friction_coefficient: float = 0.1  # mu: probe on gel-covered skin
    slip_velocity_m_s: float = 0.002  # v_eps: friction regularisation (full friction above a few mm/s)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.stiffness_n_per_m_1_5) and self.stiffness_n_per_m_1_5 > 0):
            raise ValueError(f"contact stiffness must be > 0, got {self.stiffness_n_per_m_1_5!r}")
        if not (np.isfinite(self.exponent) and 1.0 <= self.exponent <= 3.0):
            raise ValueError(f"contact exponent must be in [1, 3], got {self.exponent!r}")
        for name in ("damping_s_per_m", "friction_coefficient"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be >= 0, got {value!r}")
        if not (np.isfinite(self.slip_velocity_m_s) and self.slip_velocity_m_s > 0):
            raise ValueError(f"slip_velocity_m_s must be > 0, got {self.slip_velocity_m_s!r}")


def static_normal_force(indentation_m: float | np.ndarray, params: ContactParams = ContactParams()
                        ) -> float | np.ndarray:
    """Normal force at rest (N) for an indentation (m); 0 when not in contact.

    Args:
        indentation_m: the indentation (m, > 0 in contact; negative values give 0), scalar or array.
        params: the contact law.

    Returns:
        k d^exponent (N), the shape of ``indentation_m``.
    """
    d = np.clip(indentation_m, 0.0, None)
    return params.stiffness_n_per_m_1_5 * d**params.exponent


def indentation_for_force(force_n: float, params: ContactParams = ContactParams()) -> float:
    """The static indentation (m) that gives a normal force (N): the inverse of `static_normal_force`.

    Args:
        force_n: the normal force (N, finite, >= 0).
        params: the contact law.

    Returns:
        The indentation (m).

    Raises:
        ValueError: ``force_n`` is not finite or is negative.
    """
    if not (np.isfinite(force_n) and force_n >= 0):
        raise ValueError(f"force must be a finite number >= 0 N, got {force_n!r}")
    return float((force_n / params.stiffness_n_per_m_1_5) ** (1.0 / params.exponent))


@dataclass(frozen=True)
class FaceContact:
    """Geometric contact of the face with the sphere (phantom frame, m).

    ``indentation_m`` is negative (the gap) when the face does not touch.
    """

    point: np.ndarray  # contact point q on the face (3,)
    normal: np.ndarray  # outward tissue normal at q (3,), unit
    indentation_m: float

    @property
    def in_contact(self) -> bool:
        """True when the face is pressed into the tissue (indentation > 0)."""
        return self.indentation_m > 0.0


def face_sphere_contact(face_center: np.ndarray, face_rotation: np.ndarray, half_width_m: float,
                        half_thickness_m: float, sphere_radius_m: float) -> FaceContact:
    """Contact of the probe face (pose in the phantom frame) with the hemisphere at the origin.

    Points below the table (z < 0) carry no tissue: a contact point there counts as a gap.

    Args:
        face_center: the probe origin, the face centre (3,) (m, phantom frame).
        face_rotation: the probe rotation (3, 3): its columns are the probe axes in the phantom frame.
        half_width_m: half the face's extent along x_probe (m).
        half_thickness_m: half the face's extent along y_probe (m).
        sphere_radius_m: the breast radius R (m).

    Returns:
        The contact point q (the face point closest to the centre), the outward normal and the
        indentation R - |q| (m, > 0 in contact).
    """
    c = np.asarray(face_center, dtype=float)
    rot = np.asarray(face_rotation, dtype=float)
    # centre of the sphere in face coordinates, projected onto the face rectangle
    local = -(c @ rot)
    u = min(max(float(local[0]), -half_width_m), half_width_m)
    v = min(max(float(local[1]), -half_thickness_m), half_thickness_m)
    q = c + u * rot[:, 0] + v * rot[:, 1]
    dist = math.sqrt(float(q @ q))
    normal = q / dist if dist > 1e-12 else -rot[:, 2]
    depth = sphere_radius_m - dist
    if q[2] < 0.0:
        depth = min(depth, -1e-6)
    return FaceContact(q, normal, float(depth))


def contact_force(contact: FaceContact, point_velocity: np.ndarray,
                  params: ContactParams = ContactParams()) -> np.ndarray:
    """Force (N, phantom frame, 3) the tissue exerts on the probe at the contact point.

    Args:
        contact: the face contact (`face_sphere_contact`); out of contact the force is 0.
        point_velocity: the velocity of the face at the contact point (3,) (m/s, phantom frame).
        params: the contact law.

    Returns:
        The normal (Hunt-Crossley) plus friction force (3,) (N, phantom frame).
    """
    if not contact.in_contact:
        return np.zeros(3)
    v = np.asarray(point_velocity, dtype=float)
    n = contact.normal
    v_n = float(v @ n)
    d_dot = -v_n  # moving against the outward normal presses in
    k_term = params.stiffness_n_per_m_1_5 * contact.indentation_m**params.exponent
    f_n = max(0.0, k_term * (1.0 + params.damping_s_per_m * d_dot))
    v_t = v - v_n * n
    slip = math.sqrt(float(v_t @ v_t) + params.slip_velocity_m_s**2)
    return f_n * n - (params.friction_coefficient * f_n / slip) * v_t
