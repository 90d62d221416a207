"""
A PNG of one run: true shapes, points, estimated ellipses at a few instants, the trajectory.

Input is a :class:`RunData` (what the run looked like at a few instants), built either from a
recorded bag (:func:`load_run`, used by ``ellipsoid-nav demo``) or directly by
``ellipsoid-nav replay`` from its own outputs. Each panel is one instant: the true obstacle
outlines (``/sim/ground_truth``), the sensed points, the tracked ellipses with id and velocity
arrow (1 s of motion), the vehicle disc and the trajectory so far over the whole trajectory.

No rclpy import: bag reading goes through :mod:`ellipsoid_nav.bag`.
"""
from __future__ import annotations

import colorsys
from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import Iterable, Sequence

from ellipsoid_common.track import Track
from ellipsoid_nav.bag import open_bag
from ellipsoid_nav.ellipse_array import decode_tracks, TableFormatError
from ellipsoid_nav.nav_conversions import stamp_to_seconds
from ellipsoid_nav.sensor_conversions import cloud_to_xy, CloudRejected
from ellipsoid_perception.pipeline import clean_points
import numpy as np

VEHICLE_RADIUS = 0.2      # [m] (fixed cross-team constant)
VELOCITY_ARROW_S = 1.0    # arrow length = velocity * this [s]
DEFAULT_INSTANTS = 4


@dataclass
class Snapshot:
    """What the run looked like at one instant ``t`` [s]."""

    t: float
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))   # (n, 2) [m]
    tracks: list[Track] = field(default_factory=list)
    polygons: list[np.ndarray] = field(default_factory=list)               # true outlines [m]


@dataclass
class RunData:
    """Everything one figure shows; times on the run's own clock (sim time or bag stamps)."""

    snapshots: list[Snapshot]
    trajectory: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (n, 3) t, x, y
    goal: np.ndarray | None = None                                           # (2,) [m]
    title: str = ''
    vehicle_radius: float = VEHICLE_RADIUS


def pick_instants(times: Sequence[float], n_instants: int = DEFAULT_INSTANTS) -> list[int]:
    """Return indices of ``n_instants`` times spread evenly from first to last (no repeats)."""
    if len(times) == 0:
        return []
    order = np.argsort(np.asarray(times, dtype=float))
    picks = np.linspace(0, len(order) - 1, num=min(n_instants, len(order)))
    return sorted({int(order[int(round(p))]) for p in picks})


def nearest_index(times: np.ndarray, t: float) -> int:
    """Index of the time in ``times`` closest to ``t`` (``times`` need not be sorted)."""
    return int(np.argmin(np.abs(np.asarray(times, dtype=float) - t)))


# ----------------------------------------------------------------------------- from a bag

def markers_to_polygons(msg) -> list[np.ndarray]:
    """Return the LINE_STRIP / LINE_LIST outlines of a ``/sim/ground_truth`` MarkerArray."""
    polygons = []
    for marker in msg.markers:
        if marker.type not in (marker.LINE_STRIP, marker.LINE_LIST) or not marker.points:
            continue
        polygons.append(np.array([[p.x, p.y] for p in marker.points], dtype=float))
    return polygons


def markers_stamp(msg) -> float | None:
    """Stamp [s] of the first marker of an array, None when empty."""
    for marker in msg.markers:
        return stamp_to_seconds(marker.header.stamp)
    return None


def load_run(bag_path: str | Path, n_instants: int = DEFAULT_INSTANTS,
             cloud_topic: str = '/obstacles/points', ellipses_topic: str = '/ellipses',
             odom_topic: str = '/odom', max_points: int = 20000) -> RunData:
    """Read what a figure needs from a recorded bag (missing topics are simply left out)."""
    reader = open_bag(bag_path)
    wanted = [cloud_topic, ellipses_topic, odom_topic, '/goal_pose', '/sim/ground_truth']
    available = [t for t in wanted if t in reader.topics]
    clouds: list[tuple[float, object]] = []
    frames: list[tuple[float, list[Track]]] = []
    truth: list[tuple[float, list[np.ndarray]]] = []
    odom: list[tuple[float, float, float]] = []
    goal = None
    for topic, log_ns, msg in reader.deserialized(available):
        if topic == cloud_topic:
            clouds.append((stamp_to_seconds(msg.header.stamp), msg))
        elif topic == ellipses_topic:
            try:
                tracks = decode_tracks(msg)
            except TableFormatError:
                continue
            t = tracks[0].stamp if tracks else log_ns * 1e-9
            frames.append((t, tracks))
        elif topic == odom_topic:
            p = msg.pose.pose.position
            odom.append((stamp_to_seconds(msg.header.stamp), p.x, p.y))
        elif topic == '/goal_pose':
            goal = np.array([msg.pose.position.x, msg.pose.position.y])
        elif topic == '/sim/ground_truth':
            stamp = markers_stamp(msg)
            polygons = markers_to_polygons(msg)
            if stamp is not None and polygons:
                truth.append((stamp, polygons))
    # Empty frames carry no stamp: give them the stamp of the cloud received just before.
    times = [t for t, _ in frames] if frames else [t for t, _ in clouds]
    snapshots = []
    for index in pick_instants(times, n_instants):
        t = times[index]
        snap = Snapshot(t=t, tracks=frames[index][1] if frames else [])
        if clouds:
            cloud = clouds[nearest_index(np.array([c[0] for c in clouds]), t)][1]
            try:
                snap.points = clean_points(cloud_to_xy(cloud), max_points)[0]
            except CloudRejected:
                pass
        if truth:
            snap.polygons = truth[nearest_index(np.array([g[0] for g in truth]), t)][1]
        snapshots.append(snap)
    trajectory = np.array(sorted(odom)) if odom else np.zeros((0, 3))
    return RunData(snapshots=snapshots, trajectory=trajectory, goal=goal,
                   title=Path(bag_path).name)


# ----------------------------------------------------------------------------- drawing

def _track_color(track_id: int) -> tuple[float, float, float]:
    """Return a stable colour per id (golden-ratio hue walk, like the RViz markers)."""
    hue = (track_id * 0.618033988749895) % 1.0
    return colorsys.hsv_to_rgb(hue, 0.75, 0.85)


def _extent(data: RunData, margin: float = 1.0) -> tuple[float, float, float, float]:
    chunks = [s.points for s in data.snapshots if s.points.size]
    chunks += [p for s in data.snapshots for p in s.polygons]
    if data.trajectory.size:
        chunks.append(data.trajectory[:, 1:3])
    if data.goal is not None:
        chunks.append(np.asarray(data.goal).reshape(1, 2))
    for snap in data.snapshots:
        for tr in snap.tracks:   # the ellipse's own axis-aligned bounding box
            c, s = math.cos(tr.theta), math.sin(tr.theta)
            half = np.array([math.hypot(tr.r2 * c, tr.r1 * s), math.hypot(tr.r2 * s, tr.r1 * c)])
            chunks.append(np.array([[tr.cx, tr.cy] - half, [tr.cx, tr.cy] + half]))
    if not chunks:
        return -1.0, 1.0, -1.0, 1.0
    xy = np.vstack(chunks)
    lo, hi = xy.min(axis=0) - margin, xy.max(axis=0) + margin
    return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])


def draw_snapshot(ax, data: RunData, snap: Snapshot) -> None:
    """Draw one instant on a matplotlib axes."""
    from matplotlib.patches import Circle, Ellipse as EllipsePatch, Polygon   # heavy, optional

    for outline in snap.polygons:      # true shapes: filled below, outlined above the points
        ax.add_patch(Polygon(outline, closed=True, facecolor='0.8', edgecolor='none',
                             zorder=1))
        ax.add_patch(Polygon(outline, closed=True, fill=False, edgecolor='black',
                             linewidth=1.1, zorder=4))
    if snap.points.size:
        ax.plot(snap.points[:, 0], snap.points[:, 1], '.', color='0.35', markersize=1.5,
                zorder=2)
    for tr in snap.tracks:
        color = _track_color(tr.id)
        ax.add_patch(EllipsePatch((tr.cx, tr.cy), 2 * tr.r2, 2 * tr.r1,
                                  angle=math.degrees(tr.theta), facecolor=(*color, 0.2),
                                  edgecolor=color, linewidth=1.6, zorder=3))
        speed = math.hypot(tr.vx, tr.vy)
        if speed > 1e-3:
            ax.arrow(tr.cx, tr.cy, tr.vx * VELOCITY_ARROW_S, tr.vy * VELOCITY_ARROW_S,
                     color=color, width=0.02, head_width=0.15, length_includes_head=True,
                     zorder=4)
        ax.text(tr.cx, tr.cy, f'{tr.id}', fontsize=7, ha='center', va='center', zorder=5)
    traj = data.trajectory
    if traj.size:
        ax.plot(traj[:, 1], traj[:, 2], '-', color='tab:blue', alpha=0.25, linewidth=1.0)
        done = traj[traj[:, 0] <= snap.t + 1e-6]
        if done.size:
            ax.plot(done[:, 1], done[:, 2], '-', color='tab:blue', linewidth=1.5)
            ax.add_patch(Circle((done[-1, 1], done[-1, 2]), data.vehicle_radius,
                                facecolor='tab:blue', edgecolor='navy', zorder=6))
        ax.plot(traj[0, 1], traj[0, 2], 'o', color='tab:green', markersize=5, zorder=6)
    if data.goal is not None:
        ax.plot(data.goal[0], data.goal[1], '*', color='tab:red', markersize=12, zorder=6)
    t0 = data.snapshots[0].t if data.snapshots else 0.0
    ax.set_title(f't = {snap.t - t0:.2f} s, {len(snap.tracks)} ellipses', fontsize=9)
    ax.set_aspect('equal')
    ax.grid(True, linewidth=0.3)


def plot_run(data: RunData, png_path: str | Path, dpi: int = 110) -> Path:
    """Write the figure (one panel per snapshot) to ``png_path`` and return the path."""
    import matplotlib            # heavy (~1 s): imported only when a figure is drawn
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    n = max(len(data.snapshots), 1)
    x0, x1, y0, y1 = _extent(data)
    aspect = (y1 - y0) / max(x1 - x0, 1e-9)      # panel height / width
    n_cols = 2 if n > 1 and aspect > 0.45 else 1  # wide maps: one panel per row
    n_rows = int(math.ceil(n / n_cols))
    panel_w = 5.5 if n_cols == 2 else 9.0        # [in]
    fig, axes = plt.subplots(n_rows, n_cols, squeeze=False,
                             figsize=(panel_w * n_cols, (panel_w * aspect + 0.7) * n_rows + 0.5))
    for k, ax in enumerate(axes.ravel()):
        if k >= len(data.snapshots):
            ax.axis('off')
            continue
        draw_snapshot(ax, data, data.snapshots[k])
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
    fig.suptitle(data.title or 'run', fontsize=11)
    fig.tight_layout()
    png_path = Path(png_path)
    png_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png_path, dpi=dpi)
    plt.close(fig)
    return png_path


def plot_bag(bag_path: str | Path, png_path: str | Path,
             n_instants: int = DEFAULT_INSTANTS, **kwargs) -> Path:
    """Read a bag and write its run figure (what ``ellipsoid-nav demo`` leaves next to a bag)."""
    data = load_run(bag_path, n_instants=n_instants, **kwargs)
    return plot_run(data, png_path)


def snapshots_from_frames(frames: Iterable[tuple[float, np.ndarray, list[Track]]],
                          n_instants: int = DEFAULT_INSTANTS) -> list[Snapshot]:
    """Pick ``n_instants`` of ``(t, points, tracks)`` frames as snapshots (for replay)."""
    frames = list(frames)
    picks = pick_instants([f[0] for f in frames], n_instants)
    return [Snapshot(t=frames[i][0], points=frames[i][1], tracks=list(frames[i][2]))
            for i in picks]
