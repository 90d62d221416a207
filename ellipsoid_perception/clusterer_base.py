"""
What every clusterer shares: its protocol, the input check and the label hygiene.

Every clusterer returns labels that are all >= 0 and contiguous ``0..K-1`` so the next stage can
fit one ellipse per label and every point stays covered: empty mixture components are dropped
and noise points (DBSCAN) become singleton clusters.
"""
from __future__ import annotations

from typing import Any, Protocol

import numpy as np


class Clusterer(Protocol):
    """What the pipeline needs from a clustering method."""

    def fit_predict(self, points: np.ndarray) -> np.ndarray:
        """
        Return one label per point: ints >= 0, contiguous ``0..K-1``.

        :param points: ``(n, 2)`` finite points [m].
        """

    def reset(self) -> None:
        """Forget any state carried between frames (warm starts)."""


def as_points(points: np.ndarray) -> np.ndarray:
    """Return ``points`` as a float ``(n, 2)`` array; raise ValueError for any other shape."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 2:
        raise ValueError(f'points must have shape (n, 2), got {points.shape}')
    return points


def n_unique(points: np.ndarray) -> int:
    """Return the number of distinct points."""
    return int(np.unique(points, axis=0).shape[0])


def contiguous_labels(labels: np.ndarray) -> np.ndarray:
    """
    Map labels to ``0..K-1``; each negative (noise) label becomes its own singleton cluster.

    :param labels: ``(n,)`` integer labels, negative for noise.
    """
    labels = np.asarray(labels, dtype=np.int64).copy()
    noise = labels < 0
    if noise.any():
        start = labels.max(initial=-1) + 1
        labels[noise] = start + np.arange(int(noise.sum()))
    _, inverse = np.unique(labels, return_inverse=True)
    return inverse.reshape(-1).astype(np.int64)


def labels_from_fit(log_resp: np.ndarray, weights: np.ndarray, min_weight: float
                    ) -> np.ndarray:
    """
    Return hard labels from responsibilities, ignoring components lighter than ``min_weight``.

    A point whose best component is dropped goes to its best remaining component; labels are
    made contiguous (empty components vanish).

    :param log_resp: ``(n, K)`` log responsibilities.
    :param weights: ``(K,)`` mixture weights.
    :param min_weight: lightest component kept.
    """
    keep = weights >= min_weight
    if keep.any() and not keep.all():
        log_resp = np.where(keep[None, :], log_resp, -np.inf)
    return contiguous_labels(np.argmax(log_resp, axis=1))


def single_threaded() -> Any:
    """
    Return a context limiting OpenMP/BLAS pools to one thread while scikit-learn runs.

    Same results; on a shared 2-core machine the OpenMP workers of sklearn's KMeans spin-wait
    and made the reference VB-GMM 10-40x slower (measured) and everything after it slower too.
    """
    from threadpoolctl import threadpool_limits
    return threadpool_limits(limits=1)
