"""
The classic reference tracker: DBSCAN clusters, nearest-neighbour centroids, alpha-beta filter.

This is what users of a 2D laser compare with (issue 16): DBSCAN (eps 0.3 m, a few samples),
each cluster's centroid associated greedily to the nearest predicted track within a 0.5 m gate,
and an alpha-beta filter (alpha 0.5, beta 0.2) on the centroid. It outputs the same ``Track``
rows as ``EllipsoidPerception`` so the same metrics apply: the ellipse is the cluster covariance
ellipse scaled to cover the cluster's points (``r1 <= r2``, ``theta`` of ``r2``); omega is 0.
DBSCAN noise points belong to no cluster and are not covered (a classic tracker drops them).
"""
from __future__ import annotations

from dataclasses import dataclass

from ellipsoid_common.ellipse import Ellipse
from ellipsoid_common.track import Track
import numpy as np
from sklearn.cluster import DBSCAN


@dataclass
class ClassicConfig:
    """The reference tracker's few knobs (defaults: issue 16)."""

    eps_m: float = 0.3            # DBSCAN neighbourhood radius [m]
    min_samples: int = 3          # DBSCAN core-point count (a cluster has at least this many)
    gate_m: float = 0.5           # association gate on centroid vs prediction [m]
    alpha: float = 0.5            # position gain
    beta: float = 0.2             # velocity gain
    max_missed_frames: int = 2    # a track unmatched this many frames in a row is dropped
    min_radius_m: float = 0.05    # floor of both semi-axes [m] (single-line clusters)


@dataclass
class _State:
    track_id: int
    position: np.ndarray          # filtered centroid [m]
    velocity: np.ndarray          # [m/s]
    stamp: float                  # last update [s]
    age: int = 1
    missed: int = 0


def covering_ellipse(points: np.ndarray, min_radius_m: float) -> Ellipse:
    """Return the covariance ellipse of ``points`` about their centroid, grown to cover them."""
    centre = points.mean(axis=0)
    cov = np.cov(points.T) if len(points) > 1 else np.zeros((2, 2))
    values, vectors = np.linalg.eigh(cov + 1e-9 * np.eye(2))
    radii = np.sqrt(np.maximum(values, 1e-12))          # ascending: minor, major
    local = (points - centre) @ vectors / radii
    scale = np.sqrt(max(float(np.max(np.sum(local ** 2, axis=1))), 1e-12)) * (1.0 + 1e-9)
    r1, r2 = np.maximum(radii * scale, min_radius_m)
    theta = float(np.arctan2(vectors[1, 1], vectors[0, 1]))
    return Ellipse.from_axes(centre[0], centre[1], float(r2), float(r1), theta)


class ClassicTracker:
    """Points in, tracked ellipses out, with the ``EllipsoidPerception.update`` signature."""

    def __init__(self, config: ClassicConfig | None = None) -> None:
        self.config = config or ClassicConfig()
        self._tracks: list[_State] = []
        self._next_id = 1
        self.last_stats: dict[str, float] = {}

    def reset(self) -> None:
        """Drop every track."""
        self._tracks, self._next_id = [], 1

    def _clusters(self, points: np.ndarray) -> list[np.ndarray]:
        if len(points) < self.config.min_samples:
            return []
        labels = DBSCAN(eps=self.config.eps_m, min_samples=self.config.min_samples
                        ).fit_predict(points)
        return [points[labels == label] for label in range(int(labels.max()) + 1)]

    def _associate(self, centroids: np.ndarray, stamp: float) -> dict[int, int]:
        """Return cluster index -> track index, greedily nearest first within the gate."""
        if not self._tracks or not len(centroids):
            return {}
        predicted = np.array([s.position + s.velocity * max(stamp - s.stamp, 0.0)
                              for s in self._tracks])
        dist = np.linalg.norm(centroids[:, None, :] - predicted[None, :, :], axis=2)
        pairs: dict[int, int] = {}
        for flat in np.argsort(dist, axis=None):
            cluster, track = np.unravel_index(flat, dist.shape)
            if dist[cluster, track] > self.config.gate_m:
                break
            if cluster not in pairs and track not in pairs.values():
                pairs[int(cluster)] = int(track)
        return pairs

    def _correct(self, state: _State, measured: np.ndarray, stamp: float) -> None:
        """Alpha-beta step from the last update to ``stamp`` with the measured centroid."""
        dt = stamp - state.stamp
        predicted = state.position + state.velocity * max(dt, 0.0)
        residual = measured - predicted
        state.position = predicted + self.config.alpha * residual
        if dt > 1e-9:
            state.velocity = state.velocity + self.config.beta * residual / dt
        state.stamp, state.age, state.missed = stamp, state.age + 1, 0

    def update(self, points: np.ndarray, stamp: float) -> list[Track]:
        """Return the tracks matched or born in the frame of ``points`` (n, 2) at ``stamp``."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        points = points[np.all(np.isfinite(points), axis=1)]
        clusters = self._clusters(points)
        centroids = np.array([c.mean(axis=0) for c in clusters]).reshape(-1, 2)
        pairs = self._associate(centroids, stamp)
        output: list[Track] = []
        touched = set(pairs.values())
        for index, cluster in enumerate(clusters):
            if index in pairs:
                state = self._tracks[pairs[index]]
                self._correct(state, centroids[index], stamp)
            else:
                state = _State(self._next_id, centroids[index].copy(), np.zeros(2), stamp)
                self._next_id += 1
                self._tracks.append(state)
                touched.add(len(self._tracks) - 1)
            e = covering_ellipse(cluster, self.config.min_radius_m)
            output.append(Track(state.track_id, stamp, e.cx, e.cy, e.r1, e.r2, e.theta,
                                float(state.velocity[0]), float(state.velocity[1]), 0.0,
                                age=state.age))
        for index, state in enumerate(self._tracks):
            if index not in touched:
                state.missed += 1
        self._tracks = [s for s in self._tracks if s.missed <= self.config.max_missed_frames]
        return output
