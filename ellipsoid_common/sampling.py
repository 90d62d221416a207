"""
The one strided subsample of the project: at most ``max_points`` rows, spread over the whole.

Used for the perception input cap (``pipeline.clean_points``) and for the VB-GMM's coarse
object-finding sample (``clustering``). Strided, not random: a cloud's order is the sensor's
(scan order, or obstacle by obstacle), so every part of it keeps its share of points and the
result is deterministic.
"""
from __future__ import annotations

import numpy as np


def strided_subsample(points: np.ndarray, max_points: int) -> np.ndarray:
    """
    Return every k-th row, k = ceil(n / max_points), so that at most ``max_points`` remain.

    ``points`` itself is returned (no copy) when it already fits or when ``max_points`` <= 0
    (no cap). The first row is always kept.
    """
    n = points.shape[0]
    if max_points <= 0 or n <= max_points:
        return points
    return points[::-(-n // max_points)]
