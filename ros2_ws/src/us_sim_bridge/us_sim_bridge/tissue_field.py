"""Tissue-anchored random fields sampled at phantom-frame points: speckle scatterers, echogenicity.

Both fields are fixed to the tissue, so the speckle pattern moves with the tissue when the probe
moves (as in a real image stream) and the same pose always gives the same pattern.

- Scatterers: the tissue is cut into cubic voxels (``voxel_m``); each voxel holds one scatterer
  with a complex amplitude drawn from an integer hash of its index and the field's seed. Image
  pixels take the scatterer of the voxel they fall in; the renderer then blurs with the PSF.
- Echogenicity: a sum of a few plane waves (wavelengths 4-16 mm, random directions and phases) in
  the phantom frame: a smooth lobular modulation of the tissue brightness. On an image plane the
  phase of a wave is affine in (lateral, depth), so it costs only outer products of row and column
  vectors.
"""
from __future__ import annotations

import cv2
import numpy as np

_M1 = np.uint32(0x9E3779B1)
_M2 = np.uint32(0x85EBCA77)
_M3 = np.uint32(0xC2B2AE3D)
_P1 = np.uint32(73856093)
_P2 = np.uint32(19349663)
_P3 = np.uint32(83492791)
_OFFSET = 4096.0  # voxels: keeps indices positive (the phantom spans < 0.2 m)


def _mix(h: np.ndarray) -> np.ndarray:
    """A 32-bit avalanche (murmur3 finaliser) on uint32 arrays, in place."""
    h ^= h >> np.uint32(16)
    h *= _M2
    h ^= h >> np.uint32(13)
    h *= _M3
    h ^= h >> np.uint32(16)
    return h


class TissueField:
    """Random but reproducible tissue properties for one phantom (``seed`` picks the phantom).

    Args:
        seed: picks the phantom's scatterers and echogenicity field.
        voxel_m: the scatterer grid spacing (m, > 0).
        waves: the number of plane waves summed into the echogenicity field.
        wavelength_range_m: (low, high) range the waves' wavelengths are drawn from (m).

    Raises:
        ValueError: ``voxel_m`` <= 0.
    """

    def __init__(self, seed: int, voxel_m: float = 0.15e-3, waves: int = 4,
                 wavelength_range_m: tuple[float, float] = (4e-3, 16e-3)) -> None:
        if not voxel_m > 0:
            raise ValueError(f"voxel_m must be > 0, got {voxel_m!r}")
        self.seed = int(seed)
        self.voxel_m = float(voxel_m)
        self._salt = _mix(np.array([self.seed & 0xFFFFFFFF], dtype=np.uint32) ^ _M1)[0]
        rng = np.random.default_rng([self.seed, 0x7155])
        directions = rng.normal(size=(waves, 3))
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        wavelengths = rng.uniform(*wavelength_range_m, size=waves)
        self._k = directions * (2.0 * np.pi / wavelengths)[:, None]  # rad/m, (waves, 3)
        self._phase = rng.uniform(0.0, 2.0 * np.pi, size=waves)
        self._amp = rng.uniform(0.5, 1.0, size=waves)
        self._amp /= np.sqrt(0.5 * np.sum(self._amp**2))  # unit standard deviation of the sum

    def scatterers(self, origin: np.ndarray, lateral_axis: np.ndarray, depth_axis: np.ndarray,
                   lateral_m: np.ndarray, depth_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Real and imaginary scatterer amplitudes on a plane grid, uniform in [-1, 1) (float32).

        The grid point (r, c) is ``origin + lateral_m[c] * lateral_axis + depth_m[r] * depth_axis``
        (phantom frame, m, within ``_OFFSET`` voxels of the origin).

        Args:
            origin: the grid origin (3,) (m, phantom frame).
            lateral_axis: the unit lateral axis (3,) (phantom frame).
            depth_axis: the unit depth axis (3,) (phantom frame).
            lateral_m: lateral offsets of the columns (m).
            depth_m: depth offsets of the rows (m).

        Returns:
            (real, imaginary) arrays of shape (len(depth_m), len(lateral_m)).
        """
        h = None
        for axis, prime in ((0, _P1), (1, _P2), (2, _P3)):
            col = ((origin[axis] + lateral_m * lateral_axis[axis]) / self.voxel_m + _OFFSET).astype(np.float32)
            row = (depth_m * depth_axis[axis] / self.voxel_m).astype(np.float32)
            index = (row[:, None] + col[None, :]).astype(np.int32).view(np.uint32)  # floor: values are > 0
            index *= prime
            if h is None:
                h = index
            else:
                h ^= index
        h ^= self._salt
        _mix(h)
        halves = h.view(np.int16)  # two signed 16-bit numbers per hash
        scale = np.float32(1.0 / 32768.0)
        real = halves[:, 0::2].astype(np.float32)
        real *= scale
        imag = halves[:, 1::2].astype(np.float32)
        imag *= scale
        return real, imag

    def echogenicity_modulation(self, origin: np.ndarray, lateral_axis: np.ndarray, depth_axis: np.ndarray,
                                lateral_m: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        """Zero-mean, unit-deviation smooth field on the same plane grid (float32).

        Evaluated on a grid four times coarser and interpolated (the shortest wavelength spans many
        pixels).

        Args:
            origin, lateral_axis, depth_axis: as for `scatterers` (phantom frame).
            lateral_m: lateral offsets of the columns (m, evenly spaced).
            depth_m: depth offsets of the rows (m, evenly spaced).

        Returns:
            The field, (len(depth_m), len(lateral_m)).
        """
        step = 4
        n_rows, n_cols = len(depth_m), len(lateral_m)
        rows_c, cols_c = -(-n_rows // step), -(-n_cols // step)
        # cv2.resize puts coarse sample i at fine index i * step + (step - 1) / 2: sample it there
        shift = (step - 1) / 2.0
        d_dep = depth_m[1] - depth_m[0] if n_rows > 1 else 0.0
        d_lat = lateral_m[1] - lateral_m[0] if n_cols > 1 else 0.0
        dep = depth_m[0] + (np.arange(rows_c) * step + shift) * d_dep
        lat = lateral_m[0] + (np.arange(cols_c) * step + shift) * d_lat
        # cos(b_r + a_c) = cos b cos a - sin b sin a: outer products of row and column vectors
        phase = self._phase + self._k @ origin  # (waves,)
        col = (phase[:, None] + (self._k @ lateral_axis)[:, None] * lat[None, :])  # (waves, cols)
        row = (self._k @ depth_axis)[:, None] * dep[None, :]  # (waves, rows)
        amp = self._amp[:, None]
        rows_cs = np.concatenate([np.cos(row), -np.sin(row)]).astype(np.float32)  # (2 waves, rows)
        cols_cs = np.concatenate([amp * np.cos(col), amp * np.sin(col)]).astype(np.float32)
        coarse = np.einsum("kr,kc->rc", rows_cs, cols_cs)
        full = cv2.resize(coarse, (cols_c * step, rows_c * step), interpolation=cv2.INTER_LINEAR)
        return full[:n_rows, :n_cols]
