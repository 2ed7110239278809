"""A rendered frame turned into what a pixel agent sees: grayscale, shrunk to size×size, uint8. NumPy only.

Gymnasium's ``ResizeObservation`` needs OpenCV (cv2), which tinyrl does not install; an area resize is
two small matrix products, so we write it here. Each output pixel is the mean of the input pixels it
covers, fractional pixels at its edges weighted by how much of them it covers (what OpenCV's
INTER_AREA does when shrinking): with A_h (size, H) and A_w (size, W) the weights,

    out = A_h · image · A_wᵀ            (size, H) (H, W) (W, size) -> (size, size), per channel

A frame can be cropped first (``crop_box``: fractions of its height and width, so that the part of a wide
scene where the agent is gets the pixels). It is then squeezed to a square whatever its aspect ratio
(BipedalWalker renders 600×400), as DrQ-v2's 84×84 frames are. Grayscale is luma with gymnasium's
``GrayscaleObservation`` weights (ITU-R BT.709): 0.2125 R + 0.7154 G + 0.0721 B, taken before
resizing, and the result rounded once, at the end.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

LUMA = np.array([0.2125, 0.7154, 0.0721], np.float32)


@lru_cache(maxsize=16)            # the same two sizes every frame: computed once (about 1 ms each)
def area_weights(n_in: int, n_out: int) -> np.ndarray:
    """(n_out, n_in), read-only: row o averages the input pixels under [o·r, (o + 1)·r), r = n_in / n_out, each
    weighted by the length of its overlap with that interval; every row sums to 1."""
    edges = np.arange(n_out + 1) * (n_in / n_out)                          # (n_out + 1,) in input pixels
    left, right = edges[:-1, None], edges[1:, None]                        # (n_out, 1) each
    pixel = np.arange(n_in)[None, :]                                       # (1, n_in): pixel p covers [p, p + 1)
    overlap = np.clip(np.minimum(right, pixel + 1) - np.maximum(left, pixel), 0.0, None)   # (n_out, n_in)
    weights = (overlap / (n_in / n_out)).astype(np.float32)
    weights.flags.writeable = False                                        # shared by every caller
    return weights


def resize_area(image: np.ndarray, size: int) -> np.ndarray:
    """(H, W) or (H, W, C) float32 -> (size, size) or (size, size, C) float32, by area averaging."""
    rows, cols = area_weights(image.shape[0], size), area_weights(image.shape[1], size)
    if image.ndim == 2:
        return rows @ image @ cols.T                                       # (size, H)(H, W)(W, size)
    return np.stack([rows @ image[..., c] @ cols.T for c in range(image.shape[2])], axis=-1)   # per channel


def crop_box(height: int, width: int, crop: tuple[float, float, float, float]) -> tuple[slice, slice]:
    """(top, bottom, left, right) fractions -> the rows and columns they keep of a (height, width) image:
    rows [round(top·H), round(bottom·H)), columns [round(left·W), round(right·W)), at least one of each."""
    top, bottom, left, right = crop
    r0, c0 = min(round(top * height), height - 1), min(round(left * width), width - 1)   # a crop at the edge
    return (slice(r0, max(r0 + 1, round(bottom * height))), slice(c0, max(c0 + 1, round(right * width))))


def to_frame(rgb: np.ndarray, size: int, grayscale: bool,
             crop: tuple[float, float, float, float] | None = None) -> np.ndarray:
    """A rendered (H, W, 3) uint8 image -> (size, size, 1) uint8 (grayscale) or (size, size, 3), of its
    ``crop`` (``crop_box``) when one is given."""
    if crop is not None:
        rgb = rgb[crop_box(rgb.shape[0], rgb.shape[1], crop)]           # a view: cropped before any arithmetic
    image = rgb.astype(np.float32)
    image = image @ LUMA if grayscale else image                           # (H, W, 3) @ (3,) -> (H, W)
    small = resize_area(image, size)
    small = small[..., None] if grayscale else small                       # channels last: (size, size, C)
    return np.clip(np.rint(small), 0, 255).astype(np.uint8)
