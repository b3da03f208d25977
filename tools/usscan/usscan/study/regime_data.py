"""Data sets of the regime study in one form, whatever the features: raw training arrays, raw test
demonstrations, the feature scaling and the fitted models.

A `RegimeSet` holds training arrays (T_i, n_obs + 3) in raw units (features first: mm^2, mm,
unitless; then the robot translation dx, dy, dz in mm, start probe frame) with their durations
(s), and test demonstrations with the 30 Hz robot truth and raw features at the observed samples.
Features are standardised with the mean and sd over every training sample (`Scaler`, never the
test data); the robot columns stay in mm. Noise parameters are variances in standardised feature
units^2, as in `params`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from us_promp_core import default_width

from .data import StudyDemo
from .dual_width import dual_width_class
from .params import IntervalParams, IProMPParams
from .regime_eval import Models, TestDemo

ROBOT_NAMES = ("dx_mm", "dy_mm", "dz_mm")


@dataclass(frozen=True)
class RawTest:
    """A test demonstration in raw units: times (T,) s, robot (T, 3) mm, observed samples (K,)
    and their raw features (K, n_obs)."""

    name: str
    times_s: np.ndarray
    robot_mm: np.ndarray
    obs_index: np.ndarray
    obs_raw: np.ndarray


@dataclass(frozen=True)
class RegimeSet:
    """Training arrays (raw, features then robot mm), their durations (s), the test demos and the
    feature names."""

    train: list[np.ndarray]
    durations_s: np.ndarray
    test: list[RawTest]
    feature_names: tuple[str, ...]

    @property
    def n_obs(self) -> int:
        """Number of observed features."""
        return len(self.feature_names)

    def subset(self, n_train: int) -> "RegimeSet":
        """The first ``n_train`` training demonstrations, the same test demos."""
        return RegimeSet(self.train[:n_train], self.durations_s[:n_train], self.test, self.feature_names)


@dataclass(frozen=True)
class Scaler:
    """(raw - mean) / sd of the features, from training samples only."""

    mean: np.ndarray
    sd: np.ndarray

    @staticmethod
    def fit(arrays: list[np.ndarray], n_obs: int) -> "Scaler":
        """Mean and sd of each feature over every training sample; ValueError if one is constant."""
        samples = np.concatenate([a[:, :n_obs] for a in arrays])
        sd = samples.std(axis=0)
        if np.any(sd <= 0):
            raise ValueError("a feature is constant over the training demonstrations")
        return Scaler(samples.mean(axis=0), sd)

    def features(self, raw: np.ndarray) -> np.ndarray:
        """Scaled features (..., n_obs)."""
        return (raw - self.mean) / self.sd

    def array(self, raw: np.ndarray) -> np.ndarray:
        """A training array with its feature columns scaled."""
        out = np.array(raw, dtype=float)
        out[:, : self.mean.size] = self.features(out[:, : self.mean.size])
        return out

    def test(self, demo: RawTest) -> TestDemo:
        """The test demo in model units."""
        return TestDemo(demo.name, demo.times_s, demo.robot_mm, demo.obs_index, self.features(demo.obs_raw))


def from_study_demos(train: list[StudyDemo], test: list[StudyDemo], stride: int) -> RegimeSet:
    """The geometric study's data (perfect segmentation, 30 Hz training arrays, every ``stride``-th
    test image observed) as a `RegimeSet`."""
    tests = [RawTest(d.name, d.times_s, d.robot_mm, np.arange(0, d.times_s.size, stride),
                     d.raw_state[::stride, :3]) for d in test]
    return RegimeSet([d.raw_state for d in train], np.array([d.duration_s for d in train]), tests,
                     ("area_mm2", "lateral_mm", "depth_mm"))


@dataclass(frozen=True)
class DualParams:
    """The dual-width iProMP: N centres, wide width (centre spacings), narrow / wide ratio, ridge,
    cov_reg, noise (standardised units^2)."""

    n_basis: int
    width: float
    ratio: float
    ridge: float
    cov_reg: float
    noise: float

    def model(self):
        """An unfitted dual-width IProMP."""
        return dual_width_class(self.ratio)(n_basis=self.n_basis, width=self.width * default_width(self.n_basis),
                                            ridge=self.ridge, cov_reg=self.cov_reg)


def fit_models(data: RegimeSet, ipromp: IProMPParams, interval: IntervalParams,
               dual: DualParams | None = None) -> tuple[Models, Scaler]:
    """Fit the models on the training arrays (features standardised).

    Args:
        data: the data set.
        ipromp: the iProMP's parameters.
        interval: the interval model's parameters.
        dual: the dual-width model's parameters (None: no dual model).

    Returns:
        (the fitted models, the scaler of the test features).
    """
    scaler = Scaler.fit(data.train, data.n_obs)
    arrays = [scaler.array(a) for a in data.train]
    observed = list(range(data.n_obs))
    names = list(data.feature_names) + list(ROBOT_NAMES)
    common = dict(dim_names=names, durations=data.durations_s)
    models = Models(ipromp.model().fit(arrays, observed, **common), ipromp.noise,
                    interval.model().fit(arrays, observed, **common), interval.noise)
    if dual is not None:
        models = Models(models.ipromp, models.ipromp_noise, models.interval, models.interval_noise,
                        dual.model().fit(arrays, observed, **common), dual.noise)
    return models, scaler
