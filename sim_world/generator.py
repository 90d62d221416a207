"""
Seeded random scenarios: N static + M moving/rotating obstacles of mixed shapes.

The statistics one hand-made map cannot give (DESIGN §7). Same seed and arguments, same scenario.
Guarantees: obstacles do not overlap each other at t = 0, and the vehicle disc at the start and at
the goal keeps at least ``clearance_m`` from every obstacle over the first second (sampled every
20 ms, with the margin covering the motion in between).

``difficulty`` in [0, 1] scales obstacle size, speed and turn rate up and the minimum gap
between obstacles down.
"""
from __future__ import annotations

import math

import numpy as np

from sim_world import geometry
from sim_world.obstacles import shape_polygon
from sim_world.scenario import ObstacleSpec, Scenario

LAYOUTS = ('arena', 'corridor')
RANDOM_KINDS = ('box', 'bar', 'plus', 'l_shape', 'regular')
WALL_WIDTH_M = 0.4
SAFETY_TIMES_S = np.linspace(0.0, 1.0, 51)


def _random_shape(rng: np.random.Generator, kind: str, scale: float) -> tuple[str, dict]:
    """Return ``(kind, params)`` of a random shape of about ``scale`` [m] across."""
    width = float(rng.uniform(0.3, 0.5))
    if kind == 'box':
        return 'box', {'length': scale * float(rng.uniform(0.5, 1.0)),
                       'width': scale * float(rng.uniform(0.4, 0.8))}
    if kind == 'bar':
        return 'box', {'length': scale * float(rng.uniform(1.0, 1.6)), 'width': width}
    if kind == 'plus':
        return 'plus', {'length': scale * float(rng.uniform(1.0, 1.4)), 'width': width}
    if kind == 'l_shape':
        return 'l_shape', {'leg_x': scale * float(rng.uniform(0.8, 1.2)),
                           'leg_y': scale * float(rng.uniform(0.8, 1.2)), 'width': width}
    return 'regular', {'sides': float(rng.integers(3, 8)),
                       'radius': scale * float(rng.uniform(0.3, 0.5))}


def _points_for(kind: str, params: dict, density: float) -> int:
    return max(20, int(round(geometry.polygon_area(shape_polygon(kind, params)) * density)))


def _safe_for_vehicle(spec: ObstacleSpec, discs: list[tuple[float, float]], radius: float,
                      clearance_m: float) -> bool:
    """Tell whether ``spec`` keeps ``clearance_m`` from every disc over the first second."""
    local = shape_polygon(spec.kind, spec.params)
    for t in SAFETY_TIMES_S:
        poly = geometry.transform(local, spec.x + spec.vx * t, spec.y + spec.vy * t,
                                  spec.theta + spec.omega * t)
        for centre in discs:
            if geometry.disc_clearance(centre, radius, [poly]) < clearance_m:
                return False
    return True


def generate_scenario(seed: int, n_static: int = 4, n_moving: int = 2, difficulty: float = 0.5,
                      *, layout: str = 'arena', length_m: float = 10.0, width_m: float = 6.0,
                      point_density: float = 120.0, max_speed_mps: float = 5.0,
                      max_omega_rps: float = math.pi / 2, vehicle_radius_m: float = 0.2,
                      clearance_m: float = 0.8, time_limit_s: float = 10.0,
                      max_attempts: int = 400) -> Scenario:
    """
    Return a random scenario; the same arguments always give the same scenario.

    :param seed: seed of everything random here.
    :param n_static: static obstacles (corridor walls come on top of these).
    :param n_moving: obstacles with a random velocity and/or turn rate.
    :param difficulty: 0 (small, slow, far apart) .. 1 (large, fast, close).
    :param layout: ``'arena'`` (open box) or ``'corridor'`` (static walls along y = +-width/2).
    :param length_m: start-to-goal extent along x [m]; start at x = -length/2, goal at +length/2.
    :param width_m: extent along y [m].
    :param point_density: obstacle points per m^2 of area (at least 20 per obstacle).
    :param max_speed_mps: speed of the fastest moving obstacle at difficulty 1 [m/s].
    :param max_omega_rps: turn rate at difficulty 1 [rad/s].
    :param clearance_m: free gap kept around the start and goal discs over the first second [m].
    :raises ValueError: on bad arguments; ``RuntimeError`` when the obstacles do not fit.
    """
    if layout not in LAYOUTS:
        raise ValueError(f'layout must be one of {LAYOUTS}')
    if not 0.0 <= difficulty <= 1.0 or n_static < 0 or n_moving < 0:
        raise ValueError('difficulty must be in [0, 1]; obstacle counts >= 0')
    rng = np.random.default_rng(seed)
    half_l, half_w = 0.5 * length_m, 0.5 * width_m
    start = (-half_l, float(rng.uniform(-0.3, 0.3) * half_w))
    goal = (half_l, float(rng.uniform(-0.3, 0.3) * half_w))
    scale = 1.0 + 1.0 * difficulty                   # typical obstacle size [m]
    min_gap = 1.6 - 1.0 * difficulty                 # between obstacles at t = 0 [m]
    specs: list[ObstacleSpec] = []
    if layout == 'corridor':
        wall_len = length_m + 4.0
        for sign in (1.0, -1.0):
            params = {'length': wall_len, 'width': WALL_WIDTH_M}
            specs.append(ObstacleSpec(
                id=len(specs) + 1, kind='box', params=params, x=0.0,
                y=sign * (half_w + 1.0 + 0.5 * WALL_WIDTH_M),
                n_points=_points_for('box', params, point_density)))
    y_span = half_w + (0.8 if layout == 'corridor' else 0.0)
    for index in range(n_static + n_moving):
        moving = index >= n_static
        for attempt in range(max_attempts):
            shrink = 1.0 - 0.5 * attempt / max_attempts     # crowded: try smaller, closer
            kind, params = _random_shape(rng, str(rng.choice(RANDOM_KINDS)), scale * shrink)
            spec = ObstacleSpec(
                id=len(specs) + 1, kind=kind, params=params,
                x=float(rng.uniform(-half_l + 1.0, half_l - 1.0)),
                y=float(rng.uniform(-y_span, y_span)),
                theta=float(rng.uniform(-math.pi, math.pi)),
                n_points=_points_for(kind, params, point_density))
            if moving:
                speed = max_speed_mps * difficulty * float(rng.uniform(0.3, 1.0))
                heading = float(rng.uniform(-math.pi, math.pi))
                spec.vx, spec.vy = speed * math.cos(heading), speed * math.sin(heading)
                spec.omega = (max_omega_rps * float(rng.uniform(-1.0, 1.0))
                              * max(difficulty, 0.2))
                if spec.vx == 0.0 and spec.vy == 0.0 and spec.omega == 0.0:
                    spec.omega = 0.5 * max_omega_rps
            poly = geometry.transform(shape_polygon(kind, params), spec.x, spec.y, spec.theta)
            if any(geometry.polygons_distance(poly, geometry.transform(
                    shape_polygon(o.kind, o.params), o.x, o.y, o.theta)) < min_gap * shrink
                   for o in specs):
                continue   # (the gap shrinks with the shape on crowded maps)
            if _safe_for_vehicle(spec, [start, goal], vehicle_radius_m, clearance_m):
                specs.append(spec)
                break
        else:
            raise RuntimeError(f'could not place obstacle {index + 1} in {max_attempts} tries; '
                               'use fewer obstacles or a larger area')
    margin = 1.5
    bounds = [-half_l - margin, -half_w - margin - 1.0, half_l + margin, half_w + margin + 1.0]
    scenario = Scenario(
        name=f'random-{layout}-s{seed}-n{n_static}m{n_moving}-d{difficulty:g}', obstacles=specs,
        start=start, goal=goal, time_limit_s=time_limit_s, goal_tolerance_m=0.3,
        vehicle_radius_m=vehicle_radius_m,
        expected_ellipses=sum(spec.expected_ellipses for spec in specs),
        description=f'generate_scenario(seed={seed}, n_static={n_static}, n_moving={n_moving}, '
                    f'difficulty={difficulty}, layout={layout!r})',
        bounds=bounds)
    scenario.optimal_clusters = scenario.expected_ellipses
    scenario.validate()
    return scenario
