"""Default hyper-parameters of IProMP and IntervalIProMP: a reviewed constant.

Provenance: the simulation study's 5-fold cross-validation (us_promp_core.select_parameters) over
its 50 training demonstrations (never the test placements; docs/study.md), as written to
results/study/selected_params.json by commit 55eb347, after conditioning took in the model noise
Sigma_y and the jitter was scaled on the trajectory, and reviewed by hand (earlier: commit 2ead67f,
IProMP width 0.5, interval lower ridge 1e-6 and gamma 100; the CV surface is flat: width 0.5 now
scores within 0.2 % of 4.0). Other data sets want their own selection (select_parameters); these
are the values for scans like the study's. The values are copied here, not read from that
file, so re-running the study cannot change the library: adopt a new selection by editing this
module (and docs/method.md) after reviewing it. Widths are in units of the basis-centre spacing
1 / (N - 1) (basis.default_width); the conditioning noise is the caller's, so it has no default.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class IProMPDefaults:
    """Defaults of IProMP (field names as the "ipromp" section of selected_params.json).

    Args:
        n_basis: Gaussians per dimension.
        width: basis standard deviation, in centre spacings.
        ridge: ridge factor of the per-demonstration regression.
        cov_reg: relative weight-covariance regularisation.
    """

    n_basis: int
    width: float
    ridge: float
    cov_reg: float


@dataclass(frozen=True)
class IntervalDefaults:
    """Defaults of IntervalIProMP (field names as the "interval" section of selected_params.json).

    Args:
        n_basis: Gaussians per dimension (both models).
        upper_width: upper (wider) basis standard deviation, in centre spacings.
        lower_width: lower (narrower) basis standard deviation, in centre spacings.
        upper_ridge: ridge factor of the upper model.
        lower_ridge: ridge factor of the lower model.
        cov_reg: relative weight-covariance regularisation of both models.
        gamma: adaptation gain of alpha (dimensionless).
        alpha0: initial alpha of every dimension.
    """

    n_basis: int
    upper_width: float
    lower_width: float
    upper_ridge: float
    lower_ridge: float
    cov_reg: float
    gamma: float
    alpha0: float


IPROMP_DEFAULTS = IProMPDefaults(n_basis=15, width=4.0, ridge=1e-6, cov_reg=1e-5)
INTERVAL_DEFAULTS = IntervalDefaults(
    n_basis=15,
    upper_width=4.0,
    lower_width=0.5,
    upper_ridge=1e-6,
    lower_ridge=1.0,
    cov_reg=1e-5,
    gamma=10.0,
    alpha0=0.5,
)
