"""Input checks shared by the models: each returns a clean float copy or raises a ValueError.

Nothing here clips or repairs a value: bad input is refused with a message naming the problem.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

# Relative tolerance for the symmetry and positive-semidefiniteness of a given noise covariance.
_PSD_RTOL = 1e-10


def finite_array(value: Any, name: str, ndim: int | None = None) -> np.ndarray:
    """A checked float copy of an array-like (the caller's data is never aliased).

    Args:
        value: anything np.array accepts.
        name: what the value is, for the error message.
        ndim: the required rank, or None for any.

    Returns:
        A new float64 array.

    Raises:
        ValueError: not numeric, wrong rank, or NaN/Inf.
    """
    try:
        array = np.array(value, dtype=float)  # always a copy: the caller's data is never aliased
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name} must be numeric: {error}") from None
    if ndim is not None and array.ndim != ndim:
        raise ValueError(f"{name} must be {ndim}-D, got shape {array.shape}")
    if not np.isfinite(array.sum()) and not np.all(np.isfinite(array)):  # sum: one cheap pass
        raise ValueError(f"{name} contains NaN or Inf")
    return array


def positive_scalar(value: Any, name: str, allow_zero: bool = False) -> float:
    """A checked positive number.

    Args:
        value: the number (bools refused).
        name: for the error message.
        allow_zero: accept 0.

    Returns:
        ``value`` as a finite float > 0 (>= 0 with ``allow_zero``).
    """
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(number):
        raise ValueError(f"{name} must be finite, got {number}")
    if number < 0.0 or (number == 0.0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be {bound}, got {number}")
    return number


def positive_int(value: Any, name: str, minimum: int = 1) -> int:
    """A checked integer.

    Args:
        value: an int or numpy integer (bools refused).
        name: for the error message.
        minimum: the smallest accepted value.

    Returns:
        ``value`` as an int >= ``minimum``.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def phases_array(phases: Any, name: str = "phases") -> np.ndarray:
    """Checked phases.

    Args:
        phases: k >= 1 values in [0, 1].
        name: for the error message.

    Returns:
        A (k,) float array.
    """
    array = finite_array(phases, name, ndim=1)
    if array.size and np.all((array >= 0.0) & (array <= 1.0)):  # fast path of the common case
        return array
    if array.size == 0:
        raise ValueError(f"{name} is empty")
    if np.any(array < 0.0) or np.any(array > 1.0):
        bad = array[(array < 0.0) | (array > 1.0)]
        raise ValueError(f"{name} must lie in [0, 1]; got {bad[:5].tolist()}")
    return array


def times_array(times: Any, name: str = "times") -> np.ndarray:
    """Checked observation times.

    Args:
        times: k >= 1 values (s since the start), all >= 0.
        name: for the error message.

    Returns:
        A (k,) float array (s).
    """
    array = finite_array(times, name, ndim=1)
    if array.size == 0:
        raise ValueError(f"{name} is empty")
    if np.any(array < 0.0):
        raise ValueError(f"{name} must be >= 0 (seconds since the start); got {array.min()}")
    return array


def values_array(values: Any, n_points: int, n_observed: int, name: str = "values") -> np.ndarray:
    """Checked observed values.

    Args:
        values: one row per phase or time, one column per observed dimension.
        n_points: k, the number of phases or times.
        n_observed: the number of observed dimensions.
        name: for the error message.

    Returns:
        A (k, n_observed) float array.
    """
    array = finite_array(values, name, ndim=2)
    if array.shape != (n_points, n_observed):
        raise ValueError(
            f"{name} must have shape (k={n_points}, n_observed_dims={n_observed}), got {array.shape}"
        )
    return array


def noise_covariance(noise: Any, n_observed: int) -> np.ndarray:
    """Checked observation noise.

    Args:
        noise: a variance (units^2): a scalar (times the identity), a per-dimension vector
            (n_observed,) or a full covariance (n_observed, n_observed). Negative variances and
            non-symmetric or indefinite matrices are refused.
        n_observed: the number of observed dimensions.

    Returns:
        The (n_observed, n_observed) positive semidefinite covariance.
    """
    array = finite_array(noise, "noise")
    if array.ndim == 0:
        if array < 0.0:
            raise ValueError(f"noise variance must be >= 0, got {float(array)}")
        return float(array) * np.eye(n_observed)
    if array.ndim == 1:
        if array.shape != (n_observed,):
            raise ValueError(f"noise vector must have shape ({n_observed},), got {array.shape}")
        if np.any(array < 0.0):
            raise ValueError(f"noise variances must be >= 0, got {array.tolist()}")
        return np.diag(array)
    if array.shape != (n_observed, n_observed):
        raise ValueError(
            f"noise must be a scalar, ({n_observed},) or ({n_observed}, {n_observed}); got {array.shape}"
        )
    scale = max(float(np.max(np.abs(array))), np.finfo(float).tiny)
    if not np.allclose(array, array.T, rtol=0.0, atol=_PSD_RTOL * scale):
        raise ValueError("noise covariance must be symmetric")
    if np.min(np.linalg.eigvalsh(array)) < -_PSD_RTOL * scale:
        raise ValueError("noise covariance must be positive semidefinite")
    return 0.5 * (array + array.T)


def observed_dims_tuple(observed_dims: Any, n_dims: int) -> tuple[int, ...]:
    """Checked indices of the observed agent.

    Args:
        observed_dims: an int or a sequence of ints: unique, in [0, n_dims), non-empty, not
            every dimension.
        n_dims: D.

    Returns:
        The indices as a tuple, in the given order.
    """
    if isinstance(observed_dims, (int, np.integer)) and not isinstance(observed_dims, bool):
        observed_dims = [observed_dims]
    if not isinstance(observed_dims, (Sequence, np.ndarray)) or isinstance(observed_dims, str):
        raise ValueError(f"observed_dims must be a sequence of integers, got {observed_dims!r}")
    dims = []
    for dim in observed_dims:
        if isinstance(dim, (bool, np.bool_)) or not isinstance(dim, (int, np.integer)):
            raise ValueError(f"observed_dims must hold integers, got {dim!r}")
        if not 0 <= dim < n_dims:
            raise ValueError(f"observed dim {dim} is out of range for {n_dims} dimensions")
        dims.append(int(dim))
    if not dims:
        raise ValueError("observed_dims is empty: the observed agent needs at least one dimension")
    if len(set(dims)) != len(dims):
        raise ValueError(f"observed_dims has duplicates: {dims}")
    if len(dims) == n_dims:
        raise ValueError("observed_dims covers every dimension: the unobserved agent would be empty")
    return tuple(dims)


def demonstrations(demos: Any) -> list[np.ndarray]:
    """Checked demonstrations.

    Args:
        demos: a list of >= 2 arrays (T_i, D), T_i >= 2, the same D >= 2; or an (M, T, D) array.

    Returns:
        A list of float copies.
    """
    if isinstance(demos, np.ndarray) and demos.ndim == 3:
        demos = list(demos)
    if not isinstance(demos, Sequence) or isinstance(demos, str):
        raise ValueError("demos must be a list of (T_i, D) arrays")
    if len(demos) == 0:
        raise ValueError("demos is empty: need at least 2 demonstrations")
    if len(demos) < 2:
        raise ValueError("a single demonstration gives no covariance: need at least 2")
    arrays = [finite_array(demo, f"demo {i}", ndim=2) for i, demo in enumerate(demos)]
    n_dims = arrays[0].shape[1]
    for i, demo in enumerate(arrays):
        if demo.shape[1] != n_dims:
            raise ValueError(f"demo {i} has {demo.shape[1]} dimensions, demo 0 has {n_dims}")
        if demo.shape[0] < 2:
            raise ValueError(f"demo {i} has {demo.shape[0]} samples: need at least 2")
    if n_dims < 2:
        raise ValueError("demos need at least 2 dimensions (one observed, one unobserved)")
    return arrays


def dim_names_tuple(dim_names: Any, n_dims: int) -> tuple[str, ...]:
    """Checked dimension names.

    Args:
        dim_names: None, or n_dims unique non-empty strings.
        n_dims: D.

    Returns:
        The names as a tuple (``dim0``, ``dim1``, ... for None).
    """
    if dim_names is None:
        return tuple(f"dim{d}" for d in range(n_dims))
    if isinstance(dim_names, str) or not isinstance(dim_names, Sequence):
        raise ValueError("dim_names must be a sequence of strings")
    names = tuple(dim_names)
    if len(names) != n_dims or not all(isinstance(name, str) and name for name in names):
        raise ValueError(f"dim_names must be {n_dims} non-empty strings, got {list(names)}")
    if len(set(names)) != n_dims:
        raise ValueError(f"dim_names must be unique, got {list(names)}")
    return names


def demo_durations(durations: Any, sample_rate: Any, lengths: Sequence[int]) -> np.ndarray:
    """Checked per-demonstration durations.

    Args:
        durations: None, or (M,) durations > 0 (s).
        sample_rate: None, or Hz: duration_i = (T_i - 1) / sample_rate, the time of the last
            sample when sample 0 is at t = 0 (phase z = t / duration). Give at most one of the
            two; neither means 1 Hz (times in sample indices).
        lengths: T_i of each demonstration.

    Returns:
        The (M,) durations (s).
    """
    if durations is not None and sample_rate is not None:
        raise ValueError("give either durations or sample_rate, not both")
    if durations is None:
        rate = 1.0 if sample_rate is None else positive_scalar(sample_rate, "sample_rate")
        return (np.asarray(lengths, dtype=float) - 1.0) / rate
    array = finite_array(durations, "durations", ndim=1)
    if array.shape != (len(lengths),):
        raise ValueError(f"durations must have one entry per demo ({len(lengths)}), got {array.shape}")
    if np.any(array <= 0.0):
        raise ValueError("durations must be > 0")
    return array
