"""Karamalis et al. (2012) random-walk confidence map: exact (one image), fast (streams) and pooled modes."""

from .exact import confidence_map
from .mapper import ConfidenceMapper
from .pool import ConfidenceMapPool

__all__ = ["ConfidenceMapPool", "ConfidenceMapper", "confidence_map"]
