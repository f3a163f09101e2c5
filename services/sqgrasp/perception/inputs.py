"""A locate request's encoded images -> arrays, with the reason when one is wrong.

- image: PNG or JPEG, any colour mode (converted to RGB);
- depth: a single-channel PNG (16-bit as Spot's hand depth camera gives, or 8-bit), z along
  the optical axis in units of ``depth_scale`` metres (default 0.001: millimetres), 0 where
  the sensor has no reading;
- mask: a single-channel PNG, non-zero where the object may be.

The depth image and the mask must have the colour image's size (registered to it).
"""

from __future__ import annotations

import io

import numpy as np
from numpy.typing import NDArray
from PIL import Image, UnidentifiedImageError

from ..core.errors import InvalidInput

_FORMATS = {"image": ("PNG", "JPEG"), "depth": ("PNG",), "mask": ("PNG",)}
MAX_PIXELS = 8192 * 8192  # as Intrinsics allows
DEFAULT_DEPTH_SCALE = 0.001  # metres per depth unit: millimetres, as Spot's hand camera


def _open(data: bytes, what: str) -> Image.Image:
    if not data:
        raise InvalidInput(f"{what}: empty")
    try:
        im = Image.open(io.BytesIO(data))
        if im.width * im.height > MAX_PIXELS:
            raise InvalidInput(f"{what}: {im.width}x{im.height} px is over {MAX_PIXELS} pixels")
        if im.format not in _FORMATS[what]:
            raise InvalidInput(f"{what}: {im.format} given; send {' or '.join(_FORMATS[what])}")
        im.load()
    except (UnidentifiedImageError, OSError, Image.DecompressionBombError) as err:
        raise InvalidInput(f"{what}: not a readable {' or '.join(_FORMATS[what])}: {err}") from None
    return im


def decode_image(data: bytes) -> NDArray[np.uint8]:
    """(h, w, 3) uint8 RGB of PNG/JPEG bytes."""
    return np.asarray(_open(data, "image").convert("RGB"), dtype=np.uint8)


def _same_size(im: Image.Image, shape: tuple[int, int], what: str) -> None:
    if (im.height, im.width) != shape:
        raise InvalidInput(
            f"{what}: {im.width}x{im.height} px, the image is {shape[1]}x{shape[0]}: it must be "
            "registered to the colour image"
        )


def decode_depth(data: bytes, shape: tuple[int, int], scale: float) -> NDArray[np.float64]:
    """(h, w) z-depth [m] of a single-channel PNG in units of ``scale`` metres."""
    if not (np.isfinite(scale) and 0 < scale <= 1.0):
        raise InvalidInput(f"depth_scale must be in (0, 1] metres per unit, got {scale!r}")
    im = _open(data, "depth")
    if im.mode not in ("I;16", "I;16B", "I;16L", "I", "L"):
        raise InvalidInput(
            f"depth: a single-channel PNG (16-bit or 8-bit) needed, got mode {im.mode}"
        )
    _same_size(im, shape, "depth")
    return np.asarray(im, dtype=np.float64) * scale


def decode_mask(data: bytes, shape: tuple[int, int]) -> NDArray[np.bool_]:
    """(h, w) bool, True where a single-channel PNG is non-zero."""
    im = _open(data, "mask")
    if im.mode not in ("1", "L", "I;16", "I"):
        raise InvalidInput(f"mask: a single-channel PNG needed, got mode {im.mode}")
    _same_size(im, shape, "mask")
    return np.asarray(im) != 0


def encode_depth_png(depth_m: NDArray[np.float64], scale: float = DEFAULT_DEPTH_SCALE) -> bytes:
    """A 16-bit PNG of (h, w) depth [m] in units of ``scale`` (the inverse of decode_depth)."""
    units = np.clip(np.round(np.asarray(depth_m) / scale), 0, 65535).astype(np.uint16)
    buf = io.BytesIO()
    Image.fromarray(units).save(buf, format="PNG")
    return buf.getvalue()
