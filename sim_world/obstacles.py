"""
Rigid obstacle shapes and their constant-velocity motion.

Each shape is a polygon in the obstacle's own frame, whose origin is the reference point the
obstacle rotates about. Pose at time t: ``(x + vx t, y + vy t, theta + omega t)``. The points
sampled on the shape are fixed in that frame, so every point moves rigidly and its true velocity
is ``v + omega x r`` (``r`` from the reference point).

Kinds and their ``params`` (lengths [m]):

============  ==============================================  =====================  ========
kind          params                                          reference point        ellipses
============  ==============================================  =====================  ========
``box``       ``length`` (along local x), ``width``           centre                 1
``plus``      ``length``, ``width``, optional ``length2``     crossing of the bars   2
``l_shape``   ``leg_x``, ``leg_y``, ``width``                 outer corner           2
``regular``   ``sides``, ``radius`` (circumradius)            centre                 1
``polygon``   ``vertices`` (list of [x, y])                   local origin           1
============  ==============================================  =====================  ========

"ellipses" is the count a good identification should find (DESIGN §7): a convex shape is one
ellipse, a plus or an L is two (one per bar).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

from sim_world import geometry


def box_polygon(length: float, width: float) -> np.ndarray:
    """Return a rectangle ``length`` x ``width`` [m] centred on the origin, long side along x."""
    hx, hy = 0.5 * length, 0.5 * width
    return np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])


def plus_polygon(length: float, width: float, length2: float | None = None) -> np.ndarray:
    """Return two crossing bars (x bar ``length``, y bar ``length2``) as one 12-gon, CCW."""
    a1, a2, h = 0.5 * length, 0.5 * (length if length2 is None else length2), 0.5 * width
    return np.array([[a1, -h], [a1, h], [h, h], [h, a2], [-h, a2], [-h, h],
                     [-a1, h], [-a1, -h], [-h, -h], [-h, -a2], [h, -a2], [h, -h]])


def l_polygon(leg_x: float, leg_y: float, width: float) -> np.ndarray:
    """Return an L: legs along +x (``leg_x``) and +y (``leg_y``) from the outer corner (origin)."""
    w = width
    return np.array([[0.0, 0.0], [leg_x, 0.0], [leg_x, w], [w, w], [w, leg_y], [0.0, leg_y]])


def regular_polygon(sides: float, radius: float) -> np.ndarray:
    """Return a regular polygon with ``sides`` vertices on a circle of ``radius`` [m]."""
    n = int(round(sides))
    angles = 2.0 * np.pi * np.arange(n) / n
    return radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)


def free_polygon(vertices: list[list[float]]) -> np.ndarray:
    """Return the given vertices as a polygon array (simple, either orientation)."""
    return np.asarray(vertices, dtype=float).reshape(-1, 2)


SHAPE_BUILDERS: dict[str, Callable[..., np.ndarray]] = {
    'box': box_polygon,
    'plus': plus_polygon,
    'l_shape': l_polygon,
    'regular': regular_polygon,
    'polygon': free_polygon,
}
ELLIPSES_PER_KIND: dict[str, int] = {'box': 1, 'plus': 2, 'l_shape': 2, 'regular': 1,
                                     'polygon': 1}
SAMPLING_MODES = ('area', 'edges')


def shape_polygon(kind: str, params: Mapping[str, Any]) -> np.ndarray:
    """Build the local polygon of a shape kind; ``ValueError`` on unknown kinds or params."""
    if kind not in SHAPE_BUILDERS:
        raise ValueError(f'unknown obstacle kind {kind!r}; known: {sorted(SHAPE_BUILDERS)}')
    try:
        polygon = SHAPE_BUILDERS[kind](**dict(params))
    except TypeError as error:
        raise ValueError(f'bad params for {kind!r}: {error}') from None
    if polygon.shape[0] < 3 or geometry.polygon_area(polygon) <= 0.0:
        raise ValueError(f'{kind!r} with {dict(params)} is degenerate')
    return polygon


def sample_shape(polygon: np.ndarray, n_points: int, sampling: str) -> np.ndarray:
    """Return ``n_points`` local points on the shape: over its ``area`` or along its ``edges``."""
    if sampling == 'area':
        return geometry.sample_area(polygon, n_points)
    if sampling == 'edges':
        return geometry.sample_edges(polygon, n_points)
    raise ValueError(f'sampling must be one of {SAMPLING_MODES}, got {sampling!r}')


@dataclass
class RigidObstacle:
    """One obstacle at run time: local polygon and points plus constant-velocity motion."""

    obstacle_id: int
    local_polygon: np.ndarray   # (k, 2) [m], obstacle frame
    local_points: np.ndarray    # (n, 2) [m], obstacle frame
    x: float                    # reference point at t = 0 [m]
    y: float                    # [m]
    theta: float                # heading at t = 0 [rad]
    vx: float = 0.0             # [m/s]
    vy: float = 0.0             # [m/s]
    omega: float = 0.0          # [rad/s], counter-clockwise about the reference point

    @classmethod
    def from_spec(cls, spec: Any) -> 'RigidObstacle':
        """Build from an :class:`sim_world.scenario.ObstacleSpec`."""
        polygon = shape_polygon(spec.kind, spec.params)
        return cls(obstacle_id=spec.id, local_polygon=polygon,
                   local_points=sample_shape(polygon, spec.n_points, spec.sampling),
                   x=spec.x, y=spec.y, theta=spec.theta, vx=spec.vx, vy=spec.vy,
                   omega=spec.omega)

    @property
    def is_static(self) -> bool:
        """Tell whether the obstacle neither moves nor turns."""
        return self.vx == 0.0 and self.vy == 0.0 and self.omega == 0.0

    def pose(self, t: float) -> tuple[float, float, float]:
        """Return the pose ``(x, y, theta)`` [m, m, rad] at time ``t`` [s]."""
        return (self.x + self.vx * t, self.y + self.vy * t, self.theta + self.omega * t)

    def polygon(self, t: float) -> np.ndarray:
        """Return the outline in the fixed frame at time ``t`` [s], shape (k, 2)."""
        return geometry.transform(self.local_polygon, *self.pose(t))

    def points(self, t: float) -> np.ndarray:
        """Return the sampled points in the fixed frame at time ``t`` [s], shape (n, 2)."""
        return geometry.transform(self.local_points, *self.pose(t))

    def point_velocities(self, t: float) -> np.ndarray:
        """Return the true velocity (n, 2) [m/s] of every point: ``v + omega x (p - c)``."""
        x, y, _ = self.pose(t)
        rel = self.points(t) - np.array([x, y])
        return np.array([self.vx, self.vy]) + self.omega * np.stack([-rel[:, 1], rel[:, 0]],
                                                                    axis=1)

    @property
    def area(self) -> float:
        """Return the true area [m^2] of the shape (for the area-ratio metric, DESIGN §8)."""
        return geometry.polygon_area(self.local_polygon)
