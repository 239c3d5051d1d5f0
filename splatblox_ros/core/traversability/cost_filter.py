"""The cost image's median filter (``MapperConfig.cost_median_px``): the median of the known pixels
of each square, unknown (NaN) pixels taking no part.

Where a square holds no unknown pixel this is the plain median (cv2's, or scipy's beyond 5 px);
the few pixels next to unknown ones go through a numba kernel that sorts their square's known
costs. Both replicate the border, so the two parts agree exactly.
"""

from __future__ import annotations

import cv2
import numpy as np
from numba import njit
from scipy import ndimage


@njit(cache=True, nogil=True)
def _insert(buf: np.ndarray, n: int, x: np.float32) -> int:
    """Insert ``x`` into the sorted ``buf[0:n]``; returns the new length."""
    k = n
    while k > 0 and buf[k - 1] > x:
        buf[k] = buf[k - 1]
        k -= 1
    buf[k] = x
    return n + 1


@njit(cache=True, nogil=True)
def _known_median_at(img: np.ndarray, size: int, vs: np.ndarray, us: np.ndarray, out: np.ndarray) -> None:
    """``out[v, u]`` for each (vs[i], us[i]): the median of the known pixels of its square (border
    replicated), its own cost counted once more when their number is even (a tie goes to it)."""
    h, w = img.shape
    r = size // 2
    buf = np.empty(size * size + 1, np.float32)
    for i in range(vs.size):
        v, u = vs[i], us[i]
        own = img[v, u]
        n = 0
        for dv in range(-r, r + 1):
            vv = min(max(v + dv, 0), h - 1)
            for du in range(-r, r + 1):
                x = img[vv, min(max(u + du, 0), w - 1)]
                if x == x:  # known
                    n = _insert(buf, n, x)
        if n % 2 == 0:
            n = _insert(buf, n, own)
        out[v, u] = buf[n // 2]


def median_cost_image(cost_image: np.ndarray, size_px: int) -> np.ndarray:
    """Median of the known pixels of each ``size_px`` square of a cost image.

    Args:
        cost_image: [H, W] float32 cost in [0, 1], NaN unknown.
        size_px: odd square side [px]; <= 1 returns the image unchanged.
    Returns:
        [H, W] float32; NaN where ``cost_image`` is NaN. A known pixel takes the median of the known
        costs of its square (borders replicated), with its own cost counted once more when their
        number is even, so a tie goes to the pixel's own cost (a pixel with no known neighbour
        keeps it). Unknown pixels neither lower nor raise a known one: next to the
        sky an object's outline keeps its cost, and an unsure region cannot turn ground into an
        obstacle.
    """
    if size_px <= 1:
        return cost_image
    size = int(size_px)
    img = np.ascontiguousarray(cost_image, dtype=np.float32)
    unknown = np.isnan(img)
    x = np.where(unknown, np.float32(0.0), img) if unknown.any() else img
    if size <= 5:  # cv2's float32 median supports 3 and 5 (border: replicate)
        out = cv2.medianBlur(x, size)
    else:
        out = ndimage.median_filter(x, size=size, mode="nearest")
    if unknown.any():
        near = cv2.dilate(unknown.view(np.uint8), np.ones((size, size), np.uint8), borderType=cv2.BORDER_REPLICATE)
        vs, us = np.nonzero(near.astype(bool) & ~unknown)
        _known_median_at(img, size, vs.astype(np.int64), us.astype(np.int64), out)
        out[unknown] = np.nan
    return out
