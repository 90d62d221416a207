"""
What the vehicle perceives: every obstacle point (``map`` mode) or a 2D lidar (``lidar``).

``map`` is the paper's setting: the whole point map each frame, optionally with Gaussian noise
and dropout. ``lidar`` ray-casts beams from the sensor (``sensor_offset_x_m`` ahead of the
vehicle, see ``SimWorld.sensor_pose``) against the true polygons, so nearer obstacles hide
farther ones and the unknown-environment case is real. Angles of the lidar are in its sensor
frame, which has the orientation of ``odom`` (the point mass has no heading).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from sim_world import geometry
from sim_world.config import LidarConfig

FULL_CIRCLE = 2.0 * np.pi


def map_points(points: np.ndarray, rng: np.random.Generator, noise_std_m: float = 0.0,
               dropout_prob: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """
    Return ``(noisy_kept_points, kept_mask)`` for map mode.

    :param points: (M, 2) true points [m].
    :param rng: the world's seeded generator (noise and dropout are reproducible).
    :param noise_std_m: Gaussian std per coordinate [m].
    :param dropout_prob: probability a point is missing this frame.
    """
    keep = np.ones(points.shape[0], dtype=bool)
    if dropout_prob > 0.0:
        keep = rng.random(points.shape[0]) >= dropout_prob
    out = points[keep]
    if noise_std_m > 0.0:
        out = out + rng.normal(0.0, noise_std_m, size=out.shape)
    return out, keep


@dataclass
class LidarScan:
    """
    One sweep, shaped like ``sensor_msgs/LaserScan`` plus the returns as fixed-frame points.

    ``ranges[i]`` is the range [m] of beam ``i`` at ``angle_min + i * angle_increment``, or
    ``inf`` when nothing was hit within ``[range_min, range_max]`` (REP 117).
    """

    ranges: np.ndarray          # (B,) [m]
    angle_min: float            # [rad] in the sensor frame
    angle_max: float            # [rad]
    angle_increment: float      # [rad]
    range_min: float            # [m]
    range_max: float            # [m]
    points: np.ndarray          # (M, 2) finite returns in the fixed frame [m]
    point_obstacle_ids: np.ndarray   # (M,) id of the obstacle each return hit


def beam_angles(config: LidarConfig) -> tuple[np.ndarray, float]:
    """
    Return the (B,) beam angles [rad] and their increment for a lidar config.

    A full circle spaces B beams by 2 pi / B from -pi (no duplicate beam at +pi); a partial
    field of view puts the first and last beam on its edges.
    """
    if config.fov_rad >= FULL_CIRCLE - 1e-6:
        increment = FULL_CIRCLE / config.beams
        return -np.pi + increment * np.arange(config.beams), increment
    if config.beams == 1:
        return np.zeros(1), 0.0
    increment = config.fov_rad / (config.beams - 1)
    return -0.5 * config.fov_rad + increment * np.arange(config.beams), increment


class Lidar:
    """A 2D range sensor: beams from the sensor position against the obstacle polygons."""

    def __init__(self, config: LidarConfig):
        self.config = config
        self.angles, self.increment = beam_angles(config)

    def scan(self, origin: Sequence[float], polygons: Sequence[tuple[int, np.ndarray]],
             rng: np.random.Generator, heading: float = 0.0) -> LidarScan:
        """
        Cast every beam from ``origin`` [m] and return ranges and hit points.

        :param polygons: ``(obstacle_id, polygon)`` pairs at the scan time.
        :param rng: seeded generator for range noise.
        :param heading: vehicle yaw [rad]: beam angles are relative to it (base_link).
        """
        shapes = [poly for _, poly in polygons]
        seg_a, seg_b = geometry.polygons_to_segments(shapes)
        owner = np.concatenate([np.full(poly.shape[0], oid) for oid, poly in polygons]
                               ) if polygons else np.zeros(0, dtype=int)
        ranges, segment = geometry.cast_rays(origin, self.angles + heading, seg_a, seg_b)
        if self.config.range_noise_std_m > 0.0:
            finite = np.isfinite(ranges)
            ranges[finite] += rng.normal(0.0, self.config.range_noise_std_m, finite.sum())
        valid = (ranges >= self.config.min_range_m) & (ranges <= self.config.max_range_m)
        ranges = np.where(valid, ranges, np.inf)
        angles = self.angles[valid] + heading
        points = np.asarray(origin, dtype=float) + ranges[valid, None] * np.stack(
            [np.cos(angles), np.sin(angles)], axis=1)
        return LidarScan(ranges=ranges, angle_min=float(self.angles[0]),
                         angle_max=float(self.angles[-1]), angle_increment=float(self.increment),
                         range_min=self.config.min_range_m, range_max=self.config.max_range_m,
                         points=points.reshape(-1, 2),
                         point_obstacle_ids=owner[segment[valid]].astype(int))
