"""Karamalis et al. (2012) random-walk confidence map: exact (one image) and fast (streams) modes."""

from .exact import confidence_map
from .mapper import ConfidenceMapper

__all__ = ["ConfidenceMapper", "confidence_map"]
