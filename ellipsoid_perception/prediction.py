"""
Where the tracked obstacles will be over the next seconds, as points for a costmap.

A costmap (Nav2's obstacle or voxel layer) reacts to points, not to ellipses. This module turns
the tracks into the points that fill every predicted ellipse at ``t0 + k dt`` for
``k = 0 .. horizon / dt``, each track moved by its own motion estimate as the planner moves it
(DESIGN §6: centre ``c + v t``, angle ``theta + omega t``, constant shape). Interior points lie
on the fixed-frame lattice of pitch ``spacing`` (so successive predicted times share points and
the union is stored once) and the boundary is sampled at ``spacing / 2`` of arc: every point of
every predicted ellipse is then within ``spacing`` of a cloud point (the lattice point nearest
to it, or, when that one lies outside the ellipse, a boundary sample), which is what a costmap
cell of size ``spacing`` needs to be marked. ROS-free: ``ellipsoid_nav`` packs the result into
a ``sensor_msgs/PointCloud2``.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Iterable, Sequence

from ellipsoid_common.config_io import describe, validate_fields
from ellipsoid_common.ellipse import ellipse_level
from ellipsoid_common.track import Track
import numpy as np


@dataclass
class PredictionConfig:
    """``perception_node``'s predicted-obstacle cloud (the Nav2 costmap input)."""

    predicted_cloud_topic: str = describe(
        '/ellipses/predicted_points', 'PointCloud2 of the predicted ellipses, fixed frame '
        '(start-up only)', nonempty=True)
    prediction_horizon_s: float = describe(
        1.0, 'Predict the tracks this far ahead of the cloud stamp [s]; 0 = current ellipses '
        'only', low=0.0, high=10.0)
    prediction_dt_s: float = describe(0.1, 'Step between predicted times [s]', above=0.0,
                                      high=10.0)
    prediction_spacing_m: float = describe(
        0.05, 'Pitch of the points filling each predicted ellipse [m] (about the costmap '
        'resolution)', above=0.005, high=1.0)
    prediction_max_points: int = describe(
        200000, 'Cap on the cloud size; past it the farthest predicted times are dropped',
        low=1)

    def validate(self) -> None:
        """Raise ``ValueError`` on a field outside its rule."""
        validate_fields(self)

    def times(self) -> np.ndarray:
        """Return the predicted offsets ``k dt`` [s], 0 first, the horizon last (if reached)."""
        n = int(math.floor(self.prediction_horizon_s / self.prediction_dt_s + 1e-9))
        return np.arange(n + 1) * self.prediction_dt_s


def predicted_pose(track: Track, t: float) -> tuple[float, float, float]:
    """Return ``(cx, cy, theta)`` of ``track`` at absolute time ``t`` [s] (constant motion)."""
    age = t - track.stamp
    return (track.cx + track.vx * age, track.cy + track.vy * age,
            track.theta + track.omega * age)


def _usable(track: Track) -> bool:
    values = (track.stamp, track.cx, track.cy, track.r1, track.r2, track.theta, track.vx,
              track.vy, track.omega)
    return all(math.isfinite(v) for v in values) and track.r1 > 0.0 and track.r2 > 0.0


def lattice_inside(cx: float, cy: float, r1: float, r2: float, theta: float,
                   spacing: float) -> np.ndarray:
    """
    Return the integer lattice indices ``(m, 2)`` of the points ``spacing * (i, j)`` inside.

    The ellipse's bounding box bounds the search; ``ellipse_level <= 1`` keeps a point.
    """
    c, s = math.cos(theta), math.sin(theta)
    half_x = math.hypot(r2 * c, r1 * s)          # bounding-box half widths [m]
    half_y = math.hypot(r2 * s, r1 * c)
    ix = np.arange(math.ceil((cx - half_x) / spacing), math.floor((cx + half_x) / spacing) + 1)
    iy = np.arange(math.ceil((cy - half_y) / spacing), math.floor((cy + half_y) / spacing) + 1)
    gx, gy = np.meshgrid(ix, iy, indexing='ij')
    gx, gy = gx.ravel(), gy.ravel()
    inside = ellipse_level(gx * spacing, gy * spacing, cx, cy, r1, r2, theta) <= 1.0
    return np.column_stack([gx[inside], gy[inside]]).astype(np.int64)


def boundary_points(cx: float, cy: float, r1: float, r2: float, theta: float,
                    arc_step: float) -> np.ndarray:
    """Return ``(n, 2)`` points on the ellipse, consecutive ones at most ``arc_step`` apart."""
    # |dP/dphi| <= r2, so a parameter step of arc_step / r2 is at most arc_step of arc.
    n = max(8, int(math.ceil(2.0 * math.pi * r2 / arc_step)))
    phi = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    u, v = r2 * np.cos(phi), r1 * np.sin(phi)    # r2 along the theta axis
    c, s = math.cos(theta), math.sin(theta)
    return np.column_stack([cx + c * u - s * v, cy + s * u + c * v])


def predicted_ellipses(tracks: Iterable[Track], t0: float, times: Sequence[float]
                       ) -> list[tuple[float, int, tuple[float, float, float, float, float]]]:
    """
    Return ``(dt, track id, (cx, cy, r1, r2, theta))`` for every usable track and offset.

    Ordered by offset first, so a cap on the cloud drops the farthest times. A track with a
    non-finite value or a non-positive axis is skipped (it has no shape to predict).
    """
    usable = [track for track in tracks if _usable(track)]
    out = []
    for dt in times:
        for track in usable:
            cx, cy, theta = predicted_pose(track, t0 + float(dt))
            out.append((float(dt), track.id, (cx, cy, track.r1, track.r2, theta)))
    return out


def predicted_points(tracks: Iterable[Track], t0: float, config: PredictionConfig
                     ) -> np.ndarray:
    """
    Return the ``(n, 2)`` fixed-frame points [m] filling the predicted ellipses.

    :param tracks: the tracks of one frame (stamps in the fixed frame's clock).
    :param t0: the time the prediction starts from [s], normally the frame's stamp.
    :param config: horizon, step, spacing and size cap.
    """
    spacing = config.prediction_spacing_m
    lattice: list[np.ndarray] = []
    edges: list[np.ndarray] = []
    n_points = 0
    for _, _, shape in predicted_ellipses(tracks, t0, config.times()):
        inside = lattice_inside(*shape, spacing)
        edge = boundary_points(*shape, spacing / 2.0)
        if n_points + len(inside) + len(edge) > config.prediction_max_points:
            break
        lattice.append(inside)
        edges.append(edge)
        n_points += len(inside) + len(edge)
    if not lattice:
        return np.zeros((0, 2))
    return np.concatenate([unique_rows(np.concatenate(lattice)) * spacing, *edges])


def unique_rows(indices: np.ndarray) -> np.ndarray:
    """Return the distinct rows of an ``(n, 2)`` integer array (one int64 key per row)."""
    low = indices.min(axis=0)
    shifted = indices - low
    width = int(shifted[:, 1].max()) + 1
    keys = np.unique(shifted[:, 0] * width + shifted[:, 1])
    return np.column_stack([keys // width, keys % width]) + low
