"""Image steps shared by the preps: reading, top crop, resize with K, centred crop."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ..errors import InputError
from ..geometry import crop_intrinsics, scale_intrinsics
from .pairs import centre_crop_offset

__all__ = ["read_image", "prepare_image"]


def read_image(path: str | Path) -> np.ndarray:
    """An RGB uint8 image; a missing or undecodable file is an :class:`InputError`."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "missing image")
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)  # None also when it cannot be read
    if bgr is None:
        raise InputError(path, "cannot read or decode image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def prepare_image(image: np.ndarray, K: np.ndarray, params: Mapping[str, Any], split: str,
                   top_crop: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Cut ``top_crop`` rows, resize by the preset factor, crop centrally to the stored size."""
    if top_crop:
        image = image[top_crop:]
        K = crop_intrinsics(K, 0, top_crop)
    H, W = image.shape[:2]
    s = params["resize"]
    w, h = int(round(W * s)), int(round(H * s))
    image = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)
    K = scale_intrinsics(K, w / W, h / H)
    out_hw = params["crop_hw"] if split == "test" else params["store_hw"]
    if h < out_hw[0] or w < out_hw[1]:
        raise ValueError(f"resized image {h}x{w} is smaller than the crop {out_hw[0]}x{out_hw[1]}")
    dy, dx = centre_crop_offset((h, w), tuple(out_hw))
    image = np.ascontiguousarray(image[dy : dy + out_hw[0], dx : dx + out_hw[1]])
    return image, crop_intrinsics(K, dx, dy)
