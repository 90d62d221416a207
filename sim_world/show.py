"""
``ellipsoid-nav show SCENARIO``: draw a scenario (true shapes, points, start, goal, motion).

:func:`draw_scenario` is reusable: demo, replay and benchmark pictures call it to draw the
ground truth under their own ellipses and paths.
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

from sim_world.obstacles import RigidObstacle
from sim_world.scenario import load_scenario, Scenario

SHAPE_COLOR = '0.45'
POINT_COLOR = 'tab:blue'
MOTION_COLOR = 'tab:red'


def _draw_rotation(ax: Any, x: float, y: float, omega: float, radius: float) -> None:
    """Draw a curved arrow of ~1 s of turning (capped at 300 deg) about (x, y)."""
    sweep = max(-300.0, min(300.0, math.degrees(omega)))
    start = 20.0
    angles = np.radians(np.linspace(start, start + sweep, 40))
    xs, ys = x + radius * np.cos(angles), y + radius * np.sin(angles)
    ax.plot(xs, ys, color=MOTION_COLOR, lw=1.2, zorder=4)
    ax.annotate('', xy=(xs[-1], ys[-1]), xytext=(xs[-3], ys[-3]), zorder=4,
                arrowprops={'arrowstyle': '->', 'color': MOTION_COLOR, 'lw': 1.2})


def draw_scenario(ax: Any, scenario: Scenario, t: float = 0.0, *, points: bool = True,
                  motion: bool = True, ghost_dt: float = 0.5, labels: bool = True,
                  start_goal: bool = True) -> None:
    """
    Draw the true obstacle polygons of ``scenario`` at time ``t`` [s] on a matplotlib axis.

    :param points: also scatter the sampled obstacle points.
    :param motion: velocity arrows (length = 1 s of travel), rotation arcs and a dashed
        outline of each moving obstacle ``ghost_dt`` seconds later.
    :param labels: write each obstacle's id.
    :param start_goal: mark the vehicle start (disc of the vehicle radius) and the goal
        (circle of the goal tolerance).
    """
    from matplotlib.patches import Circle, Polygon

    for spec in scenario.obstacles:
        obstacle = RigidObstacle.from_spec(spec)
        ax.add_patch(Polygon(obstacle.polygon(t), closed=True, facecolor=SHAPE_COLOR,
                             edgecolor='0.2', alpha=0.35, lw=1.0, zorder=1))
        if points:
            pts = obstacle.points(t)
            ax.scatter(pts[:, 0], pts[:, 1], s=2.0, color=POINT_COLOR, zorder=2, linewidths=0)
        x, y, _ = obstacle.pose(t)
        if motion and not obstacle.is_static:
            if ghost_dt > 0.0:
                ax.add_patch(Polygon(obstacle.polygon(t + ghost_dt), closed=True, fill=False,
                                     edgecolor=MOTION_COLOR, ls='--', lw=0.8, alpha=0.7,
                                     zorder=1))
            if obstacle.vx or obstacle.vy:
                ax.annotate('', xy=(x + obstacle.vx, y + obstacle.vy), xytext=(x, y), zorder=4,
                            arrowprops={'arrowstyle': '->', 'color': MOTION_COLOR, 'lw': 1.5})
            if obstacle.omega:
                extent = float(np.linalg.norm(obstacle.local_polygon, axis=1).max())
                _draw_rotation(ax, x, y, obstacle.omega, 0.45 * extent)
        if labels:
            ax.text(x, y, str(obstacle.obstacle_id), fontsize=7, ha='center', va='center',
                    zorder=5)
    if start_goal:
        ax.add_patch(Circle(scenario.start, scenario.vehicle_radius_m, color='tab:green',
                            zorder=6))
        ax.add_patch(Circle(scenario.goal, scenario.goal_tolerance_m, fill=False,
                            edgecolor='tab:green', lw=1.5, zorder=6))
        ax.plot(*scenario.goal, marker='*', color='tab:green', ms=10, zorder=6)
    if scenario.bounds:
        ax.set_xlim(scenario.bounds[0], scenario.bounds[2])
        ax.set_ylim(scenario.bounds[1], scenario.bounds[3])
    ax.set_aspect('equal')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``show`` options to its sub-parser."""
    parser.add_argument('scenario', help='map-1 .. map-5 or a scenario YAML file')
    parser.add_argument('-o', '--output', default='',
                        help='PNG to write (default: <scenario name>.png)')
    parser.add_argument('-t', '--time', type=float, default=0.0,
                        help='sim time to draw the obstacles at [s]')
    parser.add_argument('--ghost', type=float, default=0.5,
                        help='dashed outline of moving obstacles this much later [s] (0: none)')
    parser.add_argument('--no-points', action='store_true', help='do not draw the points')
    parser.add_argument('--dpi', type=int, default=120)


def run(args: argparse.Namespace) -> int:
    """Draw the scenario to a PNG; return 0, or 2 when the scenario cannot be loaded."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    try:
        scenario = load_scenario(args.scenario)
    except (FileNotFoundError, ValueError) as error:
        print(f'ellipsoid-nav show: {error}')
        return 2
    output = Path(args.output or f'{scenario.name}.png')
    fig, ax = plt.subplots(figsize=(9, 6))
    draw_scenario(ax, scenario, args.time, points=not args.no_points, ghost_dt=args.ghost)
    moving = sum(not spec.is_static for spec in scenario.obstacles)
    ax.set_title(f'{scenario.name}: {scenario.n_points} points, {len(scenario.obstacles)} '
                 f'obstacles ({moving} moving), {scenario.expected_ellipses} ellipses expected, '
                 f't = {args.time:g} s', fontsize=9)
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.grid(True, lw=0.3)
    fig.tight_layout()
    output.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(output, dpi=args.dpi)
    plt.close(fig)
    print(f'wrote {output}')
    return 0
