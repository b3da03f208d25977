"""Model files: one .npz holding named float arrays plus a JSON metadata entry.

Layout: the array ``metadata`` is a 0-d unicode string with the JSON object
    {"format": "us_promp_core.model", "version": 1, "class": <class name>, ...}
(the rest is written by the model class); every other entry is a float64 array. Files are read
with allow_pickle=False. Any problem (not a zip/npz, truncated, missing or malformed metadata,
other format or version, missing array, wrong shape, non-finite values) raises ModelFileError, a
ValueError naming the file and the problem.

This module is the format only: it knows arrays, metadata and a class name, and no model class
(the models build themselves from a ModelFileContent; loading.load_model picks the class).
"""
from __future__ import annotations

import json
import os
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

FORMAT_NAME = "us_promp_core.model"
FORMAT_VERSION = 1
_METADATA_KEY = "metadata"


class ModelFileError(ValueError):
    """A model file that cannot be read as a model of the expected kind."""


@dataclass(frozen=True)
class ModelFileContent:
    """What a model file holds.

    Args:
        path: the file name, for error messages.
        class_name: the model class recorded in the metadata.
        metadata: the whole metadata JSON object (including format, version and class).
        arrays: every other entry of the archive, by name.
    """

    path: str
    class_name: str
    metadata: dict[str, Any]
    arrays: dict[str, np.ndarray]

    def error(self, problem: str) -> ModelFileError:
        """A ModelFileError naming this file and ``problem`` (for the caller to raise)."""
        return ModelFileError(f"model file {self.path}: {problem}")

    def field(self, section: dict[str, Any], key: str, kind: type | tuple[type, ...]) -> Any:
        """A checked metadata field.

        Args:
            section: a metadata object (the whole metadata or one of its sections).
            key: the field name.
            kind: the accepted type(s); a bool is accepted only if ``kind`` names bool.

        Returns:
            ``section[key]``.

        Raises:
            ModelFileError: the field is missing or of another type.
        """
        if key not in section:
            raise self.error(f"metadata field {key!r} is missing")
        value = section[key]
        if isinstance(value, bool) and bool not in (kind if isinstance(kind, tuple) else (kind,)):
            raise self.error(f"metadata field {key!r} has the wrong type (bool)")
        if not isinstance(value, kind):
            raise self.error(f"metadata field {key!r} has the wrong type ({type(value).__name__})")
        return value

    def array(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        """A checked array.

        Args:
            name: the array's name in the archive.
            shape: the exact shape expected.

        Returns:
            The array as float64, its values finite.

        Raises:
            ModelFileError: missing, not numeric, another shape, or NaN/Inf.
        """
        if name not in self.arrays:
            raise self.error(f"array {name!r} is missing")
        value = self.arrays[name]
        if value.dtype.kind not in "fi":
            raise self.error(f"array {name!r} is not numeric (dtype {value.dtype})")
        if value.shape != shape:
            raise self.error(f"array {name!r} has shape {value.shape}, expected {shape}")
        if not np.all(np.isfinite(value)):
            raise self.error(f"array {name!r} contains NaN or Inf")
        return value.astype(float)


def write_model_file(
    path: str | os.PathLike[str], class_name: str, metadata: dict[str, Any], arrays: dict[str, np.ndarray]
) -> None:
    """Write a model file (to a temporary name, then renamed over ``path``).

    Args:
        path: the file to write; no suffix is appended.
        class_name: the model class, recorded as the metadata's "class".
        metadata: JSON-serialisable fields written after format, version and class.
        arrays: float arrays by name (not "metadata").
    """
    header = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "class": class_name, **metadata}
    target = Path(path)
    temporary = target.with_name(target.name + ".tmp")
    with open(temporary, "wb") as stream:
        np.savez(stream, **{_METADATA_KEY: np.array(json.dumps(header))}, **arrays)
    os.replace(temporary, target)


def read_model_file(path: str | os.PathLike[str]) -> ModelFileContent:
    """Read a model file and check its container (archive, metadata, format, version, class name).

    Args:
        path: the file to read.

    Returns:
        Its content; the arrays and metadata fields are checked by the model that reads them.

    Raises:
        FileNotFoundError: no such file.
        ModelFileError: anything else wrong with the container.
    """
    name = os.fspath(path)
    if not os.path.isfile(name):
        raise FileNotFoundError(f"model file {name} does not exist")
    try:
        loaded = np.load(name, allow_pickle=False)
        if not isinstance(loaded, np.lib.npyio.NpzFile):  # a bare .npy array
            raise ModelFileError(f"model file {name}: not an .npz archive")
        with loaded:
            arrays = {key: loaded[key] for key in loaded.files}
    except ModelFileError:
        raise
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, KeyError) as error:
        raise ModelFileError(
            f"model file {name}: not a readable .npz archive (corrupted or truncated?): {error}"
        ) from None
    raw = arrays.pop(_METADATA_KEY, None)
    if raw is None:
        raise ModelFileError(f"model file {name}: the metadata entry is missing")
    if raw.dtype.kind != "U" or raw.ndim != 0:
        raise ModelFileError(f"model file {name}: the metadata entry is not a JSON string")
    try:
        metadata = json.loads(str(raw))
    except json.JSONDecodeError as error:
        raise ModelFileError(f"model file {name}: the metadata is not valid JSON: {error}") from None
    if not isinstance(metadata, dict):
        raise ModelFileError(f"model file {name}: the metadata is not a JSON object")
    if metadata.get("format") != FORMAT_NAME:
        raise ModelFileError(
            f"model file {name}: format is {metadata.get('format')!r}, expected {FORMAT_NAME!r}"
        )
    version = metadata.get("version")
    if version != FORMAT_VERSION or isinstance(version, bool):
        raise ModelFileError(
            f"model file {name}: format version {version!r} is not supported (this library reads "
            f"version {FORMAT_VERSION})"
        )
    class_name = metadata.get("class")
    if not isinstance(class_name, str):
        raise ModelFileError(f"model file {name}: the metadata has no class name")
    return ModelFileContent(path=name, class_name=class_name, metadata=metadata, arrays=arrays)

