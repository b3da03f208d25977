"""A folder of labelled ultrasound images in the BUSI layout: ``name.png`` + ``name_mask.png``.

The layout of the public Breast Ultrasound Images dataset (Al-Dhabyani et al. 2020), which the
simulator's ``render-dataset`` also writes:

- every image ``<name>.png`` has one or more masks beside it: ``<name>_mask.png`` and/or
  ``<name>_mask_<k>.png`` (BUSI gives one file per lesion); the label is their union;
- masks are 0 (background) / 255 (lesion); any value >= 128 counts as lesion;
- images may be grey, RGB or RGBA (converted to grey), of any size; each mask must have the size
  of its image;
- sub-folders are searched too (BUSI ships ``benign/``, ``malignant/``, ``normal/``); a sample's
  name is its path relative to the folder, without ``.png``.

Every problem (no pairs, an image without a mask, a mask without an image, an unreadable file, a
size mismatch, a 16-bit image) raises ValueError naming the file.
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

_MASK_RE = re.compile(r"^(?P<stem>.+)_mask(?:_(?P<k>\d+))?$")


@dataclass(frozen=True)
class LabelledImage:
    """One sample: ``image`` uint8 (H, W) grey, ``mask`` bool (H, W), ``name`` for messages.

    ``group``: samples of one group (e.g. the poses of one simulated scenario) go to the same side
    of a train / held-out split; empty means the sample is its own group.
    """

    name: str
    image: np.ndarray
    mask: np.ndarray
    group: str = ""


def find_pairs(folder: str | os.PathLike) -> list[tuple[Path, list[Path]]]:
    """(image path, [mask paths]) for every image under ``folder``, sorted by path."""
    root = Path(folder)
    if not root.is_dir():
        raise ValueError(f"{root}: not a folder of image/mask PNG pairs")
    images: dict[Path, list[Path]] = {}
    masks: list[tuple[Path, Path]] = []  # (mask path, image path it belongs to)
    for path in sorted(root.rglob("*")):
        if not path.is_file() or path.suffix.lower() != ".png":
            continue
        match = _MASK_RE.match(path.stem)
        if match:
            masks.append((path, path.with_name(match.group("stem") + path.suffix)))
        else:
            images[path] = []
    for mask_path, image_path in masks:
        if image_path not in images:
            raise ValueError(f"{mask_path}: mask without its image (expected {image_path.name} beside it)")
        images[image_path].append(mask_path)
    if not images:
        raise ValueError(f"{root}: no PNG images found (expected name.png + name_mask.png pairs)")
    for image_path, mask_paths in images.items():
        if not mask_paths:
            raise ValueError(f"{image_path}: image without a mask (expected {image_path.stem}_mask.png beside it)")
    return sorted(images.items())


def read_grey(path: Path) -> np.ndarray:
    """A PNG as uint8 (H, W) grey; RGB(A) is converted with the ITU-R 601 weights."""
    data = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if data is None:
        raise ValueError(f"{path}: unreadable image (not a valid PNG?)")
    if data.dtype != np.uint8:
        raise ValueError(f"{path}: {data.dtype} image; expected 8-bit grey or RGB")
    if data.ndim == 3 and data.shape[2] == 1:
        data = data[:, :, 0]
    elif data.ndim == 3 and data.shape[2] == 3:
        data = cv2.cvtColor(data, cv2.COLOR_BGR2GRAY)
    elif data.ndim == 3 and data.shape[2] == 4:
        data = cv2.cvtColor(data, cv2.COLOR_BGRA2GRAY)
    elif data.ndim != 2:
        raise ValueError(f"{path}: unsupported image shape {data.shape}")
    if data.size == 0:
        raise ValueError(f"{path}: empty image")
    return data


def load_pair(image_path: Path, mask_paths: list[Path], name: str) -> LabelledImage:
    """Read one image and the union of its masks.

    Args:
        image_path: the grey image file.
        mask_paths: its mask files (a pixel >= 128 in any of them is seroma); may be empty.
        name: the sample's name (for messages).

    Returns:
        The labelled sample: uint8 image (H, W) and bool mask (H, W).

    Raises:
        ValueError: a mask's size differs from its image's.
    """
    image = read_grey(image_path)
    mask = np.zeros(image.shape, dtype=bool)
    for mask_path in mask_paths:
        m = read_grey(mask_path)
        if m.shape != image.shape:
            raise ValueError(
                f"{mask_path}: mask size {m.shape[1]}x{m.shape[0]} differs from its image "
                f"{image_path.name} ({image.shape[1]}x{image.shape[0]})"
            )
        mask |= m >= 128
    return LabelledImage(name, image, mask)


def load_busi_folder(folder: str | os.PathLike) -> list[LabelledImage]:
    """Every labelled image under ``folder`` at its own size (see the module docstring)."""
    root = Path(folder)
    out = []
    for image_path, mask_paths in find_pairs(root):
        name = image_path.relative_to(root).with_suffix("").as_posix()
        out.append(load_pair(image_path, mask_paths, name))
    return out
