"""Interval interaction ProMP core (ROS-free): learn image-feature / probe-motion coordination
from demonstrations, condition on live observations, predict the probe motion.

Quick use::

    from us_promp_core import IProMP, IntervalIProMP, load_model

    model = IntervalIProMP(n_basis=15, gamma=10.0).fit(demos, observed_dims=[0, 1, 2, 3],
                                                       dim_names=names, sample_rate=30.0)
    post = model.condition(phases, values, noise=1e-6)     # new model; `model` is unchanged
    path = post.mean_trajectory(np.linspace(0, 1, 200))    # (200, D) crisp prediction
    post = model.condition_on_times(times_s, values, noise=1e-6)   # duration estimated (ML)
    post.save("scan.npz"); again = load_model("scan.npz")

Data: ``demos`` is a list of (T_i, D) arrays (lengths may differ; demo i lies on phase
z = linspace(0, 1, T_i)); ``observed_dims`` are the observed agent's columns (image features), the
others the unobserved agent (robot). ``values`` for conditioning are (k, len(observed_dims)) in
the order of ``observed_dims``; ``noise`` is a variance (units^2): scalar, per observed dim
(n_obs,), or a covariance (n_obs, n_obs). Phases are in [0, 1]; times in s since the start.

IProMP(n_basis=15, width=None, ridge=1e-6, cov_reg=1e-5)
    fit(demos, observed_dims, dim_names=None, durations=None, sample_rate=None) -> self
    condition(phases, values, noise, sequential=False) -> IProMP
    condition_on_times(times, values, noise, duration=None, duration_range=None) -> IProMP
    estimate_duration(times, values, noise=0.0, duration_range=None, n_grid=41) -> float (s)
    log_likelihood(phases, values, noise=0.0) -> float
    mean_trajectory(phases) -> (len, D); covariance_trajectory(phases) -> (len, D, D)
    variance_trajectory(phases) -> (len, D); basis(phases) -> (len, N); prior() -> IProMP
    weight_mean (D*N,), weight_cov (D*N, D*N): weights dimension by dimension (read-only)
    obs_noise_var, dim_variance (D,); durations (M,); mean_duration; observations; duration
    save(path); IProMP.load(path)

IntervalIProMP(n_basis=15, upper_width=None, lower_width=None, upper_ridge=1e-6,
               lower_ridge=1.0, cov_reg=1e-5, gamma=10.0, alpha0=0.5, unobserved_alpha="mean")
    the same fit / condition / condition_on_times / estimate_duration / log_likelihood /
    mean_trajectory / covariance_trajectory / variance_trajectory / prior / save / load, with
    conditioning always one observation at a time (alpha adapts before each);
    upper, lower (IProMP), alpha (D,), alpha_history (k+1, D), basis(phases, which="upper")

Both share the base ConditionableModel (the checks, files and shared attributes, once); the
defaults are the reviewed constants IPROMP_DEFAULTS and INTERVAL_DEFAULTS (module defaults).
load_model(path) -> IProMP | IntervalIProMP, whichever the file holds (MODEL_CLASSES by name).
select_parameters(model_class, demos, observed_dims, *, folds=5, grid=None, noise=None,
                  progress=False, fractions=..., stride=None, scored_dims=None) -> Selection
    k-fold cross-validation over a grid (default_grid: n_basis, widths in centre spacings, ridge,
    cov_reg, relative noise, gamma): Selection.params -> model_class(**params), .noise (per
    observed dim, for condition), .score, .table; deterministic (fold = demo index mod folds).
Every bad input raises ValueError naming the problem (ModelFileError, a ValueError, for files).
The method as implemented is described in docs/method.md.
"""
from .basis import GaussianBasis, default_width
from .conditionable import ConditionableModel
from .defaults import INTERVAL_DEFAULTS, IPROMP_DEFAULTS
from .interaction_promp import IProMP
from .interval_promp import IntervalIProMP
from .loading import MODEL_CLASSES, load_model
from .model_file import FORMAT_NAME, FORMAT_VERSION, ModelFileError
from .phase_estimation import maximum_likelihood_duration
from .selection import Selection, default_grid, select_parameters

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "INTERVAL_DEFAULTS",
    "IPROMP_DEFAULTS",
    "MODEL_CLASSES",
    "ConditionableModel",
    "GaussianBasis",
    "IProMP",
    "IntervalIProMP",
    "ModelFileError",
    "Selection",
    "default_grid",
    "default_width",
    "load_model",
    "maximum_likelihood_duration",
    "select_parameters",
]
