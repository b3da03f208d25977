"""The same model with the executed probe motion observed too, so the navigator can condition on it.

A model trained on the us_demonstrations arrays has the image features as its observed agent and
the probe motion as the unobserved one. At reproduction the robot knows its executed motion: it
is an observation of the motion dims at the phase it happened. Conditioning on it as well as on
the features makes the prediction *relative to where the probe is*: the remaining motion follows
from the current features (the lateral offset still to go, the area still to gain) through the
demonstrations' feature / motion covariance, instead of being an open-loop guess from the first
images. For the interval model the motion dims then get their own alpha, adapted by the executed
motion's one-step prediction error (the reading of eq. 23 that READING-NOTES mentions for the
robot dims).

The beam-axis translation ``dz_m`` stays unobserved: the controller regulates it by force, not
the navigator, and a model needs at least one unobserved dim.

The weight distribution is the model's own (no refit): only the set of observed dims changes.
The library has no API for that, so the view is made through the model file format (write the
prior, change ``observed_dims`` in its metadata, read it back), which every model class keeps.
"""
from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np

from ..conditionable import ConditionableModel
from ..loading import load_model
from .dims import FEATURE_NAMES, MOTION_NAMES

#: the motion dims the view observes (all but the force-regulated beam-axis translation)
OBSERVED_MOTION_NAMES = tuple(n for n in MOTION_NAMES if n != "dz_m")
#: the observed columns of the view, in the order of its ``values``: features, then motion
VIEW_NAMES = FEATURE_NAMES + OBSERVED_MOTION_NAMES


def observing_motion(model: ConditionableModel) -> ConditionableModel:
    """The prior of ``model`` with the features and the probe motion but dz observed (VIEW_NAMES order).

    Args:
        model: a fitted IProMP or IntervalIProMP with the FEATURE_NAMES and MOTION_NAMES dims.

    Returns:
        A new unconditioned model of the same class and distribution.
    """
    names = model.dim_names
    missing = [n for n in VIEW_NAMES if n not in names]
    if missing:
        raise ValueError(f"the model has no dims {missing} (dims: {names})")
    observed = [names.index(n) for n in VIEW_NAMES]
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "model.npz"
        model.prior().save(path)
        with np.load(path, allow_pickle=False) as content:
            arrays = {k: content[k] for k in content.files}
        metadata = json.loads(str(arrays["metadata"]))
        n_obs = len(observed)
        for section in ("model", "upper", "lower"):
            entry = metadata.get(section)
            if isinstance(entry, dict) and "observed_dims" in entry:
                entry["observed_dims"] = observed
        for key in list(arrays):
            if key.endswith("observed_values"):
                arrays[key] = np.zeros((0, n_obs))
            elif key.endswith("observation_noises"):
                arrays[key] = np.zeros((0, n_obs, n_obs))
        arrays["metadata"] = np.array(json.dumps(metadata))
        view_path = Path(folder) / "view.npz"
        np.savez(view_path, **arrays)
        return load_model(view_path)
