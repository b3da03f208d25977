"""Model parameters of the study (iProMP and interval iProMP) and the selected-parameters file.

Widths are given in units of the basis-centre spacing 1 / (N - 1) (the library defaults of
`us_promp_core` are this selection); ridge factors as in the library (added to Psi^T Psi); ``cov_reg`` is the
library's relative weight-covariance regularisation; ``noise`` is the observation-noise variance
used when conditioning, in standardised feature units^2 (features have unit variance over the
training samples).
"""
from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from us_promp_core import IntervalIProMP, IProMP, default_width

PARAMS_FORMAT_VERSION = 1


@dataclass(frozen=True)
class IProMPParams:
    """Parameters of the iProMP baseline."""

    n_basis: int
    width: float  # centre spacings
    ridge: float
    cov_reg: float
    noise: float

    def model(self) -> IProMP:
        """An unfitted `IProMP` with these parameters."""
        return IProMP(n_basis=self.n_basis, width=self.width * default_width(self.n_basis),
                      ridge=self.ridge, cov_reg=self.cov_reg)


@dataclass(frozen=True)
class IntervalParams:
    """Parameters of the interval iProMP (upper = wider basis)."""

    n_basis: int
    upper_width: float  # centre spacings
    lower_width: float
    upper_ridge: float
    lower_ridge: float
    cov_reg: float
    gamma: float
    noise: float
    alpha0: float = 0.5

    def __post_init__(self) -> None:
        if not self.upper_width > self.lower_width:
            raise ValueError(f"upper width ({self.upper_width}) must exceed lower width ({self.lower_width})")

    def model(self) -> IntervalIProMP:
        """An unfitted `IntervalIProMP` with these parameters."""
        spacing = default_width(self.n_basis)
        return IntervalIProMP(n_basis=self.n_basis, upper_width=self.upper_width * spacing,
                              lower_width=self.lower_width * spacing, upper_ridge=self.upper_ridge,
                              lower_ridge=self.lower_ridge, cov_reg=self.cov_reg, gamma=self.gamma,
                              alpha0=self.alpha0)

    def upper(self) -> IProMPParams:
        """The upper model as iProMP parameters."""
        return IProMPParams(self.n_basis, self.upper_width, self.upper_ridge, self.cov_reg, self.noise)

    def lower(self) -> IProMPParams:
        """The lower model as iProMP parameters."""
        return IProMPParams(self.n_basis, self.lower_width, self.lower_ridge, self.cov_reg, self.noise)


@dataclass(frozen=True)
class SelectedParams:
    """What `--select` chose, and how (``selection``: the CV set-up and scores, free-form JSON)."""

    ipromp: IProMPParams
    interval: IntervalParams
    selection: dict[str, Any]


def save_selected(path: str | os.PathLike, selected: SelectedParams) -> None:
    """Write the selected parameters (JSON, format version 1).

    Args:
        path: the file to write (its folder is created).
        selected: the parameters and how they were selected.
    """
    doc = {"version": PARAMS_FORMAT_VERSION, "ipromp": asdict(selected.ipromp),
           "interval": asdict(selected.interval), "selection": selected.selection}
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(doc, indent=1) + "\n")


def load_selected(path: str | os.PathLike) -> SelectedParams:
    """Read a selected-parameters file; ValueError naming the problem."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("version") != PARAMS_FORMAT_VERSION:
        raise ValueError(f"{path}: not a selected-parameters file of version {PARAMS_FORMAT_VERSION}")
    try:
        return SelectedParams(IProMPParams(**doc["ipromp"]), IntervalParams(**doc["interval"]),
                              doc.get("selection", {}))
    except (KeyError, TypeError) as exc:
        raise ValueError(f"{path}: missing or unexpected parameter ({exc})") from None
