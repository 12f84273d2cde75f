"""Frames to the PNG bytes, base64 text and data URLs the VLM APIs take.

Images are downscaled (aspect kept) so the longer side is at most ``max_side``
pixels — 512 by default, which keeps a four-keyframe request small and is about
what the APIs resize to anyway. Smaller images are never upscaled.
"""

from __future__ import annotations

import base64
import io

import numpy as np
from numpy.typing import NDArray
from PIL import Image

from dfm2.monitor.buffer import Frame

DEFAULT_MAX_SIDE = 512
PNG_MIME = "image/png"


def _as_rgb(rgb: NDArray[np.uint8] | Frame, name: str) -> NDArray[np.uint8]:
    arr = np.asarray(rgb.rgb if isinstance(rgb, Frame) else rgb)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise ValueError(f"{name}: expected an (H, W, 3) image, got shape {arr.shape}")
    if arr.dtype != np.uint8:
        raise ValueError(f"{name}: expected dtype uint8, got {arr.dtype}")
    return np.ascontiguousarray(arr)


def to_png(
    rgb: NDArray[np.uint8] | Frame, max_side: int | None = DEFAULT_MAX_SIDE, *, name: str = "rgb"
) -> bytes:
    """PNG bytes of an (H, W, 3) uint8 image or a :class:`Frame`'s ``rgb``.

    max_side: downscale so max(H, W) ≤ max_side (None: keep the size).
    """
    if max_side is not None and max_side < 1:
        raise ValueError(f"max_side: must be ≥ 1 or None, got {max_side}")
    image = Image.fromarray(_as_rgb(rgb, name))
    if max_side is not None and max(image.size) > max_side:
        scale = max_side / max(image.size)
        size = (max(1, round(image.width * scale)), max(1, round(image.height * scale)))
        image = image.resize(size, Image.Resampling.LANCZOS)
    buf = io.BytesIO()
    image.save(buf, format="PNG", optimize=False)
    return buf.getvalue()


def to_base64(png: bytes) -> str:
    """Standard base64 (ASCII) of PNG bytes."""
    return base64.b64encode(png).decode("ascii")


def to_data_url(png: bytes) -> str:
    """``data:image/png;base64,...`` for OpenAI-style ``image_url`` parts."""
    return f"data:{PNG_MIME};base64,{to_base64(png)}"
