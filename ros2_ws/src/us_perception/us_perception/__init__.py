"""U-Net seroma segmentation, image features and Karamalis confidence map, with their nodes."""
from __future__ import annotations

import importlib
from typing import Any

# Bound here, not lazily: the function shares its name with its (numpy-only) submodule, and importing
# the submodule anywhere first would make `from us_perception import confidence_moment` the module.
from .confidence_moment import ConfidenceMoment, confidence_moment

# Public names loaded on first use, so `import us_perception` stays light (no torch until needed):
# name -> submodule that defines it. Add a line here for each lazily exported name.
_LAZY: dict[str, str] = {
    "Segmenter": ".segmenter",
    "confidence_map": ".confidence",
    "ConfidenceMapper": ".confidence",
    "ConfidenceMapPool": ".confidence",
    "mask_features": ".features",
    "MaskFeatures": ".features",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
