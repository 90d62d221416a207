"""
THE drawing of "a frame of the world": one instant of a run on a matplotlib axes, and a figure.

One implementation for every picture of a run (``ellipsoid-nav replay --png``, the demo's PNG,
``ellipsoid-nav gif``), so they read the same way: axes in metres named after the fixed frame
(``x [m] (odom)``), equal aspect, the sensed points, the true outlines when the bag has them,
the tracked ellipses coloured by track id with the id written at the centre, velocity arrows
of :data:`VELOCITY_ARROW_S` seconds of motion, the robot disc with a heading tick, its
trajectory so far, the MPC's predicted path and the goal; a legend that says what each mark
is. Each panel's title gives the instant and why it was picked (:mod:`snapshot_choice`).

matplotlib is imported inside the drawing functions (it costs ~1 s), never at import time.
"""
from __future__ import annotations

import colorsys
from dataclasses import dataclass, field
import math
from pathlib import Path

from ellipsoid_common.track import Track
import numpy as np

VEHICLE_RADIUS = 0.2      # [m] (fixed cross-team constant)
VELOCITY_ARROW_S = 1.0    # [s] arrow length = velocity * this
HEADING_TICK = 2.0        # heading tick length in vehicle radii
POINTS_COLOR = '0.35'
ROBOT_COLOR = 'tab:blue'
PLAN_COLOR = 'darkorange'


@dataclass
class Snapshot:
    """What the run looked like at one instant ``t`` [s]."""

    t: float
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))   # (n, 2) [m]
    tracks: list[Track] = field(default_factory=list)
    polygons: list[np.ndarray] = field(default_factory=list)               # true outlines [m]
    plan: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))     # MPC path [m]
    caption: str = ''            # why this instant was picked ('' = evenly spaced)


@dataclass
class RunData:
    """Everything one figure shows; times on the run's own clock (sim time or bag stamps)."""

    snapshots: list[Snapshot]
    # (n, 3) t, x, y or (n, 4) t, x, y, yaw [s, m, m, rad]; the yaw column draws the heading
    trajectory: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    goal: np.ndarray | None = None                                           # (2,) [m]
    title: str = ''
    vehicle_radius: float = VEHICLE_RADIUS
    frame_id: str = 'odom'       # the fixed frame every position is in (named on the axes)
    t0: float | None = None      # [s] time shown as 0 (None: the first snapshot)

    def has_heading(self) -> bool:
        """Return True when the trajectory's yaw says something (it varies: not a point mass)."""
        traj = self.trajectory
        return traj.ndim == 2 and traj.shape[1] >= 4 and len(traj) > 0 \
            and bool(np.ptp(traj[:, 3]) > 1e-6)

    def start_time(self) -> float:
        """Return the time [s] printed as t = 0."""
        if self.t0 is not None:
            return self.t0
        return self.snapshots[0].t if self.snapshots else 0.0


def track_color(track_id: int) -> tuple[float, float, float]:
    """Return a stable colour per id (golden-ratio hue walk, like the RViz markers)."""
    hue = (track_id * 0.618033988749895) % 1.0
    return colorsys.hsv_to_rgb(hue, 0.75, 0.85)


def panel_letter(k: int) -> str:
    """Return the label of panel ``k`` ('a', 'b', ...): the timeline marks the same letters."""
    return chr(ord('a') + k % 26)


def ellipse_box(track: Track) -> np.ndarray:
    """Return the (2, 2) lower and upper corner [m] of the ellipse's axis-aligned box."""
    c, s = math.cos(track.theta), math.sin(track.theta)
    half = np.array([math.hypot(track.r2 * c, track.r1 * s),
                     math.hypot(track.r2 * s, track.r1 * c)])
    centre = np.array([track.cx, track.cy])
    return np.array([centre - half, centre + half])


def extent(data: RunData, margin: float = 1.0) -> tuple[float, float, float, float]:
    """Return ``(x0, x1, y0, y1)`` [m] holding the points, outlines, ellipses, arrows, poses."""
    chunks = [s.points for s in data.snapshots if s.points.size]
    chunks += [p for s in data.snapshots for p in s.polygons]
    chunks += [ellipse_box(tr) for s in data.snapshots for tr in s.tracks]
    chunks += [np.array([[tr.cx + tr.vx * VELOCITY_ARROW_S, tr.cy + tr.vy * VELOCITY_ARROW_S]])
               for s in data.snapshots for tr in s.tracks]      # the arrow tips
    if data.trajectory.size:
        chunks.append(data.trajectory[:, 1:3])
    if data.goal is not None:
        chunks.append(np.asarray(data.goal).reshape(1, 2))
    if not chunks:
        return -1.0, 1.0, -1.0, 1.0
    xy = np.vstack(chunks)
    lo, hi = xy.min(axis=0) - margin, xy.max(axis=0) + margin
    return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])


def pose_at(trajectory: np.ndarray, t: float) -> np.ndarray | None:
    """Return the last trajectory row at or before ``t`` (else the first), None when empty."""
    if not trajectory.size:
        return None
    done = trajectory[trajectory[:, 0] <= t + 1e-6]
    return done[-1] if done.size else trajectory[0]


def panel_title(data: RunData, snap: Snapshot, letter: str = '') -> str:
    """Return ``(a) t = 1.20 s, 3 ellipses: <why picked>``."""
    head = f'({letter}) ' if letter else ''
    text = f'{head}t = {snap.t - data.start_time():.2f} s, {len(snap.tracks)} ellipses'
    return f'{text}\n{snap.caption}' if snap.caption else text


def _draw_outlines(ax, polygons: list[np.ndarray]) -> None:
    from matplotlib.patches import Polygon   # heavy, optional
    for outline in polygons:      # true shapes: filled below, outlined above the points
        ax.add_patch(Polygon(outline, closed=True, facecolor='0.8', edgecolor='none',
                             zorder=1))
        ax.add_patch(Polygon(outline, closed=True, fill=False, edgecolor='black',
                             linewidth=1.1, zorder=4))


def _draw_tracks(ax, tracks: list[Track]) -> None:
    """Draw each ellipse in its id's colour, its id, and its velocity arrow."""
    from matplotlib.patches import Ellipse as EllipsePatch
    for tr in tracks:
        color = track_color(tr.id)
        ax.add_patch(EllipsePatch((tr.cx, tr.cy), 2 * tr.r2, 2 * tr.r1,
                                  angle=math.degrees(tr.theta), facecolor=(*color, 0.2),
                                  edgecolor=color, linewidth=1.6, zorder=3))
        if math.hypot(tr.vx, tr.vy) > 1e-3:
            ax.arrow(tr.cx, tr.cy, tr.vx * VELOCITY_ARROW_S, tr.vy * VELOCITY_ARROW_S,
                     color=color, width=0.02, head_width=0.15, length_includes_head=True,
                     zorder=4)
        ax.text(tr.cx, tr.cy, f'{tr.id}', fontsize=7, ha='center', va='center', zorder=5,
                bbox={'boxstyle': 'round,pad=0.1', 'facecolor': 'white', 'alpha': 0.6,
                      'edgecolor': 'none'})


def _draw_robot(ax, data: RunData, t: float) -> None:
    """Draw the whole trajectory faint, the part so far solid, the disc and its heading."""
    from matplotlib.patches import Circle
    traj = data.trajectory
    if not traj.size:
        return
    ax.plot(traj[:, 1], traj[:, 2], '-', color=ROBOT_COLOR, alpha=0.25, linewidth=1.0)
    done = traj[traj[:, 0] <= t + 1e-6]
    if done.size:
        ax.plot(done[:, 1], done[:, 2], '-', color=ROBOT_COLOR, linewidth=1.5)
    pose = pose_at(traj, t)
    ax.add_patch(Circle((pose[1], pose[2]), data.vehicle_radius, facecolor=ROBOT_COLOR,
                        edgecolor='navy', zorder=6))
    if data.has_heading():
        tick = HEADING_TICK * data.vehicle_radius
        ax.plot([pose[1], pose[1] + tick * math.cos(pose[3])],
                [pose[2], pose[2] + tick * math.sin(pose[3])], '-', color='navy',
                linewidth=2.0, zorder=7)
    ax.plot(traj[0, 1], traj[0, 2], 'o', color='tab:green', markersize=5, zorder=6)


def draw_world(ax, data: RunData, snap: Snapshot, letter: str = '') -> None:
    """Draw one instant of the run on a matplotlib axes (see the module docstring)."""
    _draw_outlines(ax, snap.polygons)
    if snap.points.size:
        ax.plot(snap.points[:, 0], snap.points[:, 1], '.', color=POINTS_COLOR,
                markersize=2.0, zorder=2)
    _draw_tracks(ax, snap.tracks)
    _draw_robot(ax, data, snap.t)
    if snap.plan.size:
        ax.plot(snap.plan[:, 0], snap.plan[:, 1], '--', color=PLAN_COLOR, linewidth=1.6,
                zorder=7)
    if data.goal is not None:
        ax.plot(data.goal[0], data.goal[1], '*', color='tab:red', markersize=12, zorder=6)
    ax.set_title(panel_title(data, snap, letter), fontsize=9)
    ax.set_xlabel(f'x [m] ({data.frame_id})')
    ax.set_ylabel(f'y [m] ({data.frame_id})')
    ax.set_aspect('equal')
    ax.grid(True, linewidth=0.3)


def legend_handles(data: RunData) -> list:
    """Return legend entries for what the figure shows (marks absent from every panel left out)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    snaps = data.snapshots
    color = track_color(1)
    handles = []
    if any(s.points.size for s in snaps):
        handles.append(Line2D([], [], marker='.', linestyle='none', color=POINTS_COLOR,
                              label='sensed points'))
    if any(s.polygons for s in snaps):
        handles.append(Patch(facecolor='0.8', edgecolor='black', label='true obstacle'))
    handles.append(Patch(facecolor=(*color, 0.2), edgecolor=color,
                         label='tracked ellipse, colour and number = track id'))
    handles.append(Line2D([], [], color=color, marker='>', markersize=5,
                          label=f'velocity: arrow = {VELOCITY_ARROW_S:g} s of motion'))
    if data.trajectory.size:
        heading = ', tick = heading' if data.has_heading() else ''
        handles.append(Line2D([], [], color=ROBOT_COLOR, marker='o',
                              label=f'robot ({data.vehicle_radius:g} m disc{heading}), '
                                    'path so far'))
        handles.append(Line2D([], [], color='tab:green', marker='o', linestyle='none',
                              label='start'))
    if any(s.plan.size for s in snaps):
        handles.append(Line2D([], [], color=PLAN_COLOR, linestyle='--',
                              label='MPC predicted path'))
    if data.goal is not None:
        handles.append(Line2D([], [], color='tab:red', marker='*', linestyle='none',
                              label='goal'))
    return handles


def _grid(n: int, aspect: float) -> tuple[int, int, float]:
    """Return rows, columns and panel width [in] for ``n`` panels of height/width ``aspect``."""
    n_cols = 2 if n > 1 and aspect > 0.45 else 1   # wide maps: one panel per row
    return int(math.ceil(n / n_cols)), n_cols, 5.5 if n_cols == 2 else 9.0


def plot_world(data: RunData, png_path: str | Path, dpi: int = 100) -> Path:
    """Write the figure (one lettered panel per snapshot, one legend) and return its path."""
    import matplotlib            # heavy (~1 s): imported only when a figure is drawn
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    x0, x1, y0, y1 = extent(data)
    aspect = (y1 - y0) / max(x1 - x0, 1e-9)      # panel height / width
    n_rows, n_cols, panel_w = _grid(max(len(data.snapshots), 1), aspect)
    legend_in = 0.7                               # [in] under the panels
    fig, axes = plt.subplots(n_rows, n_cols, squeeze=False, figsize=(
        panel_w * n_cols, (panel_w * aspect + 0.9) * n_rows + 0.5 + legend_in))
    for k, ax in enumerate(axes.ravel()):
        if k >= len(data.snapshots):
            ax.axis('off')
            continue
        draw_world(ax, data, data.snapshots[k], panel_letter(k))
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
    fig.suptitle(data.title or 'run', fontsize=10)
    fig.legend(handles=legend_handles(data), loc='lower center', ncol=3 if n_cols == 2 else 2,
               fontsize=8, frameon=False)
    fig.tight_layout(rect=(0.0, legend_in / fig.get_figheight(), 1.0, 1.0))
    png_path = Path(png_path)
    png_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png_path, dpi=dpi)
    plt.close(fig)
    return png_path
