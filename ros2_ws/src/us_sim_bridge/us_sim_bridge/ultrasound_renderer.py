"""B-mode image synthesis for a linear array on the breast phantom (a ray/convolution model).

Every image column is a scan line along the beam (+z_probe) starting on the face at its lateral
position (see `ImagePlane`). Per column the renderer intersects the line analytically with the
breast (sphere and table) and with the seroma, so every depth-dependent quantity is a closed form
of (row, column). The image is built as:

1. echogenicity: tissue ``1 + heterogeneity`` (a smooth tissue-anchored field), a bright skin
   band under the face, an anechoic seroma, nothing below the breast;
2. speckle: tissue-anchored complex scatterers (`TissueField`) times sqrt(echogenicity), blurred
   by a Gaussian PSF (axial and lateral widths) -> envelope ``|.|`` (fully developed speckle is
   Rayleigh);
3. specular interfaces: the seroma wall (strongest where the beam meets it at normal incidence)
   and the breast bottom (table / chest wall), with an acoustic shadow beyond the bottom and thin
   edge shadows below the seroma's sides;
4. attenuation ``exp(-2 alpha * tissue path)`` (the fluid barely attenuates, which yields the
   posterior acoustic enhancement), partly compensated by the time-gain compensation;
5. coupling: each column is multiplied by its coupling in [0, 1] (a smoothstep of the local
   indentation of the face into the tissue: columns of the array not pressed in return nothing
   but a faint lens ring-down in the first millimetre);
6. electronic noise, gain and log compression to uint8 over a dynamic range.

The ground-truth mask is the seroma section on the pixel grid where the columns are coupled
(what a perfect segmentation of this image would mark). Everything is vectorised on float32;
at 256 x 256 a frame takes about 2-3 ms (see ``bench/bench_sim.py``).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from us_common.geometry import Pose

from .image_plane import ImagePlane
from .phantom import Phantom
from .tissue_field import TissueField

_NP_PER_DB = 1.0 / 8.685889638
_MISS = 1.0e3  # depth (m) standing for 'the scan line misses the seroma'


@dataclass(frozen=True)
class RenderParams:
    """Acoustic and display parameters (SI units unless the name says otherwise)."""

    frequency_mhz: float = 7.5
    attenuation_db_cm_mhz: float = 0.3  # tissue, one way
    fluid_attenuation_db_cm_mhz: float = 0.005  # seroma fluid, one way
    tgc_fraction: float = 0.8  # share of the nominal tissue attenuation the TGC compensates
    gain_db: float = 0.0
    dynamic_range_db: float = 55.0
    reference_db: float = 30.0  # amplitude (dB re mean tissue intensity) shown as white
    psf_sigma_axial_m: float = 0.12e-3
    psf_sigma_lateral_m: float = 0.22e-3
    speckle_voxel_m: float = 0.12e-3
    heterogeneity: float = 0.40  # relative std of the tissue echogenicity (lobules)
    skin_thickness_m: float = 1.6e-3
    skin_echogenicity: float = 3.0
    seroma_echogenicity: float = 0.0  # anechoic fluid; > 0 adds internal debris echoes
    wall_reflectivity: float = 2.5  # amplitude re tissue, at normal incidence
    wall_width_m: float = 0.18e-3
    bottom_reflectivity: float = 5.0
    shadow_echogenicity: float = 0.01  # below the breast bottom
    edge_shadow: float = 0.6  # transmission loss below grazing seroma walls, in [0, 1]
    coupling_gap_m: float = 0.8e-3  # a gap this large gives no coupling (the gel bridges smaller ones)
    coupling_full_m: float = 0.3e-3  # an indentation this large gives full coupling
    ringdown_amplitude: float = 0.25  # lens reverberation of uncoupled columns, re tissue
    ringdown_depth_m: float = 1.0e-3
    noise_amplitude: float = 0.02  # electronic noise, re mean tissue amplitude

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if not np.isfinite(value):
                raise ValueError(f"RenderParams.{name} must be finite, got {value!r}")
        positive = ("frequency_mhz", "dynamic_range_db", "psf_sigma_axial_m", "psf_sigma_lateral_m",
                    "speckle_voxel_m", "wall_width_m", "ringdown_depth_m")
        for name in positive:
            if getattr(self, name) <= 0:
                raise ValueError(f"RenderParams.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("tgc_fraction", "edge_shadow"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"RenderParams.{name} must be in [0, 1], got {getattr(self, name)!r}")
        if self.coupling_full_m <= -self.coupling_gap_m:
            raise ValueError("RenderParams: coupling_full_m must exceed -coupling_gap_m")


@dataclass(frozen=True)
class RenderResult:
    """One frame: image (uint8, rows = depth), mask (bool) and its ground truth."""

    image: np.ndarray
    mask: np.ndarray  # seroma pixels in coupled columns
    coupling: np.ndarray  # per column, in [0, 1]
    tissue_depth_m: np.ndarray  # per column: depth of the breast bottom along the beam (inf if beyond)
    seroma_center_probe: np.ndarray  # seroma centre in the probe frame (m)


def column_indentation(phantom: Phantom, probe_in_phantom: Pose, plane: ImagePlane) -> np.ndarray:
    """Indentation (m, > 0 pressed in, < 0 gap) of the face under each image column.

    The array element at lateral x sits at ``probe origin + x * x_probe``; its indentation is
    ``R - |point|`` (radial, phantom frame); points below the table are in air.

    Args:
        phantom: the phantom (its radius).
        probe_in_phantom: the probe frame in the phantom frame.
        plane: the image plane (the columns' lateral positions).

    Returns:
        The indentation per column (width_px,) (m).
    """
    x = plane.lateral_centres_m()
    points = probe_in_phantom.position[None, :] + x[:, None] * probe_in_phantom.rotation[:, 0][None, :]
    depth = phantom.radius_m - np.linalg.norm(points, axis=1)
    return np.where(points[:, 2] >= 0.0, depth, np.minimum(depth, -1.0))


def coupling_from_indentation(indentation_m: np.ndarray, params: RenderParams) -> np.ndarray:
    """Smoothstep from no coupling (gap of ``coupling_gap_m``) to full (``coupling_full_m`` pressed).

    Args:
        indentation_m: indentation per column (m, > 0 pressed in).
        params: the render parameters (``coupling_gap_m``, ``coupling_full_m``).

    Returns:
        The coupling per column, in [0, 1].
    """
    u = np.clip((np.asarray(indentation_m) + params.coupling_gap_m)
                / (params.coupling_full_m + params.coupling_gap_m), 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


class UltrasoundRenderer:
    """Renders frames of one tissue (``tissue_seed``) with fixed parameters; reuse it per stream.

    Args:
        params: the render parameters (PSF, attenuation, gain, noise, coupling).
        plane: the image plane (size and pixel spacing).
        tissue_seed: picks the tissue field and the noise bank.
    """

    def __init__(self, params: RenderParams = RenderParams(), plane: ImagePlane = ImagePlane(),
                 tissue_seed: int = 0) -> None:
        self.params = params
        self.plane = plane
        self.field = TissueField(tissue_seed, params.speckle_voxel_m)
        self._x = plane.lateral_centres_m().astype(np.float64)
        self._z = plane.depth_centres_m().astype(np.float64)
        self._z32 = self._z.astype(np.float32)[:, None]
        self._sigma_px = (params.psf_sigma_lateral_m / plane.col_spacing_m,
                          params.psf_sigma_axial_m / plane.row_spacing_m)
        # normalise the speckle so that tissue of echogenicity 1 has mean intensity 1:
        # E|blur(u)|^2 = 2 Var(u) sum(h^2) with Var(u) = 1/3
        impulse = np.zeros((65, 65), np.float32)
        impulse[32, 32] = 1.0
        h = cv2.GaussianBlur(impulse, (0, 0), sigmaX=self._sigma_px[0], sigmaY=self._sigma_px[1])
        self._speckle_scale = np.float32(1.0 / np.sqrt(2.0 / 3.0 * float(np.sum(h.astype(np.float64) ** 2))))
        noise_rng = np.random.default_rng([tissue_seed, 0x0015E])
        bank = noise_rng.normal(size=(2, 2 * plane.height_px, 2 * plane.width_px)).astype(np.float32)
        self._noise_bank = np.hypot(bank[0], bank[1]) * np.float32(1.0 / np.sqrt(2.0))
        alpha = params.frequency_mhz * 100.0 * _NP_PER_DB  # Np/m per dB/cm
        self._alpha_tissue = params.attenuation_db_cm_mhz * alpha
        self._alpha_fluid = params.fluid_attenuation_db_cm_mhz * alpha
        # display: grey = 255 / DR * (20 log10(a) + gain - reference + DR) = k ln(a) + b, >= 0 from the floor
        self._grey_per_neper = 255.0 / params.dynamic_range_db * 20.0 / np.log(10.0)
        self._grey_offset = 255.0 / params.dynamic_range_db * (params.gain_db - params.reference_db
                                                              + params.dynamic_range_db)
        self._floor_amplitude = np.float32(np.exp(-self._grey_offset / self._grey_per_neper))
        tgc = 2.0 * self._alpha_tissue * (params.tgc_fraction - 1.0)
        self._depth_exponent = (tgc * self._z).astype(np.float32)[:, None]
        # an interface deposit of amplitude a gives an envelope peak of a * (kernel peak) * scale
        self._deposit_scale = 1.0 / (float(h.max()) * float(self._speckle_scale))
        ring = np.exp(-0.5 * (self._z / (0.4 * params.ringdown_depth_m)) ** 2)
        ring *= 0.6 + 0.4 * np.cos(2.0 * np.pi * self._z / (params.ringdown_depth_m / 3.0))
        self._ringdown = (params.ringdown_amplitude * ring).astype(np.float32)[:, None]

    def render(self, phantom: Phantom, probe_in_phantom: Pose, rng: np.random.Generator | None = None,
               coupling: np.ndarray | None = None) -> RenderResult:
        """One frame of the probe at ``probe_in_phantom``.

        Args:
            phantom: the phantom to image.
            probe_in_phantom: the probe frame in the phantom frame.
            rng: draws the electronic noise (None: no noise, a clean frame).
            coupling: per column, [0, 1]; overrides the contact-derived coupling (augmentation: gel
                gaps).

        Returns:
            The image and its seroma mask.

        Raises:
            ValueError: ``coupling`` does not have one value per column.
        """
        p = self.params
        plane = self.plane
        origin = np.asarray(probe_in_phantom.position, dtype=float)
        rot = np.asarray(probe_in_phantom.rotation, dtype=float)
        ex, ez = rot[:, 0], rot[:, 2]
        x, z32 = self._x, self._z32

        if coupling is None:
            coupling = coupling_from_indentation(column_indentation(phantom, probe_in_phantom, plane), p)
        else:
            coupling = np.clip(np.asarray(coupling, dtype=float), 0.0, 1.0)
            if coupling.shape != (plane.width_px,):
                raise ValueError(f"coupling must have one value per column ({plane.width_px}), got {coupling.shape}")
        geo = self._column_geometry(phantom, origin, ex, ez)
        s_in32 = geo.s_in.astype(np.float32)[None, :]
        s_out32 = geo.s_out.astype(np.float32)[None, :]
        bottom32 = geo.bottom.astype(np.float32)[None, :]
        inside_seroma = z32 > s_in32
        inside_seroma &= z32 < s_out32
        in_tissue = (z32 < bottom32).astype(np.float32)

        # --- echogenicity: tissue (lognormal lobules), skin band, anechoic seroma, shadow --------
        echo = self.field.echogenicity_modulation(origin, ex, ez, x, self._z)
        echo *= np.float32(p.heterogeneity)
        echo = cv2.exp(echo)
        skin_rows = int(np.ceil(p.skin_thickness_m / plane.row_spacing_m))
        echo[:skin_rows] = np.float32(p.skin_echogenicity)
        echo *= np.float32(1.0) - np.float32(1.0 - p.seroma_echogenicity) * inside_seroma
        echo *= in_tissue
        echo += np.float32(p.shadow_echogenicity) * (np.float32(1.0) - in_tissue)

        # --- speckle + specular interfaces, blurred by the PSF ------------------------------------
        real, imag = self.field.scatterers(origin, ex, ez, x, self._z)
        amp = cv2.sqrt(echo)
        real *= amp
        imag *= amp
        self._deposit_interfaces(real, geo)
        real = cv2.GaussianBlur(real, (0, 0), sigmaX=self._sigma_px[0], sigmaY=self._sigma_px[1])
        imag = cv2.GaussianBlur(imag, (0, 0), sigmaX=self._sigma_px[0], sigmaY=self._sigma_px[1])
        envelope = cv2.magnitude(real, imag)

        # --- attenuation (TGC-compensated), posterior enhancement, edge shadows ---------------------
        # fluid path above each pixel: clip(z, s_in, s_out) - s_in (0 for columns missing the seroma)
        fluid = np.minimum(np.maximum(z32, s_in32), s_out32)
        fluid -= s_in32
        exponent = fluid * np.float32(2.0 * (self._alpha_tissue - self._alpha_fluid))
        exponent += self._depth_exponent
        gain = cv2.exp(exponent)
        gain *= np.float32(1.0) - geo.edge_loss32 * (z32 > s_out32)
        gain *= geo.coupling_scale(coupling, self._speckle_scale)
        envelope *= gain

        # --- ring-down of uncoupled columns, noise, display ------------------------------------------
        cpl = coupling.astype(np.float32)[None, :]
        envelope += self._ringdown * (np.float32(1.0) - cpl)
        if rng is not None and p.noise_amplitude > 0:
            r0, c0 = (int(v) for v in rng.integers(0, (plane.height_px, plane.width_px)))
            noise = self._noise_bank[r0:r0 + plane.height_px, c0:c0 + plane.width_px]
            envelope += np.float32(p.noise_amplitude) * noise
        image = self._compress(envelope)

        mask = inside_seroma
        mask &= cpl > 0.5
        seroma_probe = probe_in_phantom.inverse_transform_point(phantom.seroma_center)
        return RenderResult(image, mask, coupling.astype(float), geo.bottom.copy(), seroma_probe)

    def _column_geometry(self, phantom: Phantom, origin: np.ndarray, ex: np.ndarray, ez: np.ndarray
                         ) -> "_Columns":
        """Per-column intersections of the scan lines with the breast and the seroma (m)."""
        p = self.params
        ray0 = origin[None, :] + self._x[:, None] * ex[None, :]  # (W, 3) scan-line starts
        b = ray0[:, 0] * ez[0] + ray0[:, 1] * ez[1] + ray0[:, 2] * ez[2]
        c = np.sum(ray0 * ray0, axis=1) - phantom.radius_m**2
        disc = b * b - c
        exit_sphere = np.where(disc > 0, -b + np.sqrt(np.clip(disc, 0, None)), 0.0)
        bottom = exit_sphere
        bottom_cos = np.abs(np.clip((b + exit_sphere) / phantom.radius_m, -1, 1))  # n . ez at the exit
        if ez[2] < -1e-9:
            table = -ray0[:, 2] / ez[2]
            hits_table = table < exit_sphere
            bottom = np.where(hits_table, table, exit_sphere)
            bottom_cos = np.where(hits_table, abs(ez[2]), bottom_cos)
        bottom = np.clip(bottom, 0.0, None)
        rel = ray0 - phantom.seroma_center[None, :]
        bs = rel[:, 0] * ez[0] + rel[:, 1] * ez[1] + rel[:, 2] * ez[2]
        ds = bs * bs - (np.sum(rel * rel, axis=1) - phantom.seroma_radius_m**2)
        hit = ds > 0
        half_chord = np.sqrt(np.clip(ds, 0.0, None))
        s_in = np.where(hit, np.minimum(np.clip(-bs - half_chord, 0.0, None), bottom), _MISS)
        s_out = np.where(hit, np.minimum(np.clip(-bs + half_chord, 0.0, None), bottom), _MISS)
        wall_cos = np.where(hit, half_chord / phantom.seroma_radius_m, 0.0)  # |n . ez| at both walls
        edge_loss = p.edge_shadow * np.exp(-(wall_cos / 0.3) ** 2) * hit
        return _Columns(s_in, s_out, bottom, wall_cos, bottom_cos, hit, edge_loss.astype(np.float32)[None, :])

    def _deposit_interfaces(self, real: np.ndarray, geo: "_Columns") -> None:
        """Add the specular echoes (coherent, so into the real part) of the walls and the bottom.

        Each interface puts its amplitude on the two rows around its depth (linear split); the PSF
        blur then draws it as a line of the axial resolution. Amplitudes are relative to tissue.
        """
        p = self.params
        cols = np.arange(self.plane.width_px)
        dz = self.plane.row_spacing_m
        wall = p.wall_reflectivity * geo.wall_cos**2 * self._deposit_scale
        bottom = p.bottom_reflectivity * geo.bottom_cos**2 * self._deposit_scale
        rows, weights, columns = [], [], []
        for depth, amplitude, valid in ((geo.s_in, wall, geo.hit & (geo.s_in > 0)),
                                        (geo.s_out, wall, geo.hit & (geo.s_out < geo.bottom)),
                                        (geo.bottom, bottom, geo.bottom > 0)):
            row = depth / dz - 0.5
            valid = valid & (row >= 0) & (row < self.plane.height_px - 1)
            r, a, c = row[valid], amplitude[valid], cols[valid]
            r0 = np.floor(r).astype(np.intp)
            frac = r - r0
            rows += [r0, r0 + 1]
            weights += [a * (1.0 - frac), a * frac]
            columns += [c, c]
        np.add.at(real, (np.concatenate(rows), np.concatenate(columns)),
                  np.concatenate(weights).astype(np.float32))

    def _compress(self, envelope: np.ndarray) -> np.ndarray:
        """Log compression: ``reference_db - dynamic_range_db`` .. ``reference_db`` -> 0 .. 255."""
        # grey = scale * ln(envelope) + offset, clamped: envelopes below the floor map to 0
        np.maximum(envelope, self._floor_amplitude, out=envelope)
        db = cv2.log(envelope)
        return cv2.convertScaleAbs(db, alpha=self._grey_per_neper, beta=self._grey_offset)


@dataclass(frozen=True)
class _Columns:
    """Per-column scan-line geometry (m) of one frame."""

    s_in: np.ndarray  # seroma entry depth (_MISS: the line misses it)
    s_out: np.ndarray  # seroma exit depth
    bottom: np.ndarray  # depth where the line leaves the breast (table or skin)
    wall_cos: np.ndarray  # |cos| of the incidence on the seroma wall
    bottom_cos: np.ndarray  # |cos| of the incidence on the bottom interface
    hit: np.ndarray  # the line crosses the seroma
    edge_loss32: np.ndarray  # (1, W) transmission loss below grazing walls

    @staticmethod
    def coupling_scale(coupling: np.ndarray, speckle_scale: np.float32) -> np.ndarray:
        """Per-column amplitude factor (1, W): coupling x the speckle normalisation."""
        return (coupling.astype(np.float32) * speckle_scale)[None, :]


@lru_cache(maxsize=8)
def _cached_renderer(params: RenderParams, plane: ImagePlane, tissue_seed: int) -> UltrasoundRenderer:
    return UltrasoundRenderer(params, plane, tissue_seed)


def render(phantom: Phantom, probe_in_phantom: Pose, rng: np.random.Generator | None = None,
           params: RenderParams = RenderParams(), plane: ImagePlane = ImagePlane(),
           coupling: np.ndarray | None = None, tissue_seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Standalone use: (image uint8 (H, W), seroma mask bool (H, W)) of one frame.

    Renderers are cached per (params, plane, tissue_seed).

    Args:
        phantom: the phantom to image.
        probe_in_phantom: the probe frame in the phantom frame (`Phantom.probe_pose` gives poses on
            the surface; pass ``indentation_m`` > 0 to press the probe in, which couples it).
        rng: draws the electronic noise (None: a clean frame).
        params: the render parameters.
        plane: the image plane.
        coupling: per column, [0, 1]; default: from the pose.
        tissue_seed: the seed of the tissue field.

    Returns:
        (image uint8 (H, W), seroma mask bool (H, W)).
    """
    result = _cached_renderer(params, plane, int(tissue_seed)).render(phantom, probe_in_phantom, rng, coupling)
    return result.image, result.mask
