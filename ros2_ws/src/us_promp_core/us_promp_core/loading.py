"""Loading a model file of either class: the registry of model classes by name.

The only module that knows every model class and the file format together, so the dependencies
run one way: model_file <- conditionable <- interaction_promp <- interval_promp <- loading.
"""
from __future__ import annotations

import os

from .conditionable import ConditionableModel
from .interaction_promp import IProMP
from .interval_promp import IntervalIProMP
from .model_file import read_model_file

# The model classes a file may hold, by the class name it records.
MODEL_CLASSES: dict[str, type[ConditionableModel]] = {cls.__name__: cls for cls in (IProMP, IntervalIProMP)}


def load_model(path: str | os.PathLike[str]) -> ConditionableModel:
    """Load a model file, whichever class it holds.

    Args:
        path: a file written by ``save`` of any class in MODEL_CLASSES.

    Returns:
        The IProMP or IntervalIProMP the file holds.

    Raises:
        FileNotFoundError: no such file.
        ModelFileError: (a ValueError) the file is not a valid model, or of an unknown class.
    """
    content = read_model_file(path)
    if content.class_name not in MODEL_CLASSES:
        raise content.error(f"unknown model class {content.class_name!r}")
    return MODEL_CLASSES[content.class_name]._from_arrays(content)
