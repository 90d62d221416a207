"""
``ellipsoid-nav gif BAG -o docs/demo.gif``: an animated picture of a recorded run.

One GIF frame per picked instant of the bag (evenly spread over the run): the sensed points,
the true outlines (``/sim/ground_truth``), the tracked ellipses with 1 s velocity arrows, the
MPC's predicted path (``/planner/path`` nearest in time), the vehicle disc and its trajectory
so far, in the bag's fixed frame (axes in metres, legend, sim time in the title). The drawing of
one instant is :func:`ellipsoid_tools.world_plot.draw_world` (the demo's and the replay's PNG),
so the pictures agree; matplotlib's Pillow writer makes the GIF. No rclpy import: the bag is read
through :mod:`ellipsoid_nav.bag`.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from ellipsoid_nav.bag import open_bag
from ellipsoid_nav.nav_conversions import stamp_to_seconds
from ellipsoid_tools.run_plot import load_run, nearest_index, path_to_xy, PATH_TOPIC, RunData
from ellipsoid_tools.world_plot import draw_world, legend_handles, panel_title
import numpy as np

DEFAULT_FRAMES = 40
DEFAULT_FPS = 8.0           # [frames/s] of the GIF
DEFAULT_WIDTH_IN = 7.0      # [in] figure width
DEFAULT_DPI = 90
LEGEND_IN = 0.7             # [in] below the axes for the legend (three rows)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``gif`` options."""
    parser.add_argument('bag', type=Path, help='recorded bag directory (or .mcap file)')
    parser.add_argument('-o', '--output', type=Path, default=Path('docs/demo.gif'),
                        help='GIF to write (default: docs/demo.gif)')
    parser.add_argument('--frames', type=int, default=DEFAULT_FRAMES,
                        help=f'instants of the run to show (default {DEFAULT_FRAMES})')
    parser.add_argument('--fps', type=float, default=DEFAULT_FPS,
                        help=f'GIF frames per second (default {DEFAULT_FPS:g})')
    parser.add_argument('--dpi', type=int, default=DEFAULT_DPI,
                        help=f'resolution (default {DEFAULT_DPI}; size grows with its square)')
    parser.add_argument('--frame-id', default='',
                        help="frame named on the axes (default: the bag's cloud frame)")


def load_paths(bag_path: str | Path, topic: str = PATH_TOPIC
               ) -> tuple[list[float], list[np.ndarray], str]:
    """Return the path stamps [s], the (n, 2) paths [m] and their frame id from a bag."""
    reader = open_bag(bag_path)
    stamps: list[float] = []
    paths: list[np.ndarray] = []
    frame_id = ''
    if topic in reader.topics:
        for _, _, msg in reader.deserialized([topic]):
            stamps.append(stamp_to_seconds(msg.header.stamp))
            paths.append(path_to_xy(msg))
            frame_id = frame_id or msg.header.frame_id
    return stamps, paths, frame_id


def _attach_paths(data: RunData, paths: tuple[list[float], list[np.ndarray]]) -> None:
    """Give each snapshot without a plan the MPC path nearest in time from ``paths``."""
    stamps, lines = np.asarray(paths[0], dtype=float), paths[1]
    if not stamps.size:
        return
    for snap in data.snapshots:
        if not snap.plan.size:
            snap.plan = lines[nearest_index(stamps, snap.t)]


def view_extent(data: RunData, margin: float = 1.5) -> tuple[float, float, float, float]:
    """
    Return ``(x0, x1, y0, y1)`` [m]: the vehicle's trajectory, the goal and the first scene.

    Obstacles that leave this window later (Map-3's run off at 5 m/s) leave the picture
    instead of shrinking it.
    """
    chunks = [data.trajectory[:, 1:3]] if data.trajectory.size else []
    if data.goal is not None:
        chunks.append(np.asarray(data.goal, dtype=float).reshape(1, 2))
    if data.snapshots:
        first = data.snapshots[0]
        chunks += [first.points.reshape(-1, 2), *first.polygons]
    xy = np.vstack([c for c in chunks if c.size]) if any(c.size for c in chunks) \
        else np.zeros((1, 2))
    lo, hi = xy.min(axis=0) - margin, xy.max(axis=0) + margin
    return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])


def write_gif(data: RunData, paths: tuple[list[float], list[np.ndarray]], output: Path,
              frame_id: str, fps: float = DEFAULT_FPS, dpi: int = DEFAULT_DPI) -> Path:
    """Draw every snapshot of ``data`` as one GIF frame and write ``output``."""
    import matplotlib            # heavy: imported only when a picture is drawn
    matplotlib.use('Agg')
    from matplotlib.animation import PillowWriter
    import matplotlib.pyplot as plt

    data.frame_id = frame_id
    _attach_paths(data, paths)
    x0, x1, y0, y1 = view_extent(data)
    height = DEFAULT_WIDTH_IN * 0.88 * (y1 - y0) / max(x1 - x0, 1e-9) + LEGEND_IN + 1.0
    fig, ax = plt.subplots(figsize=(DEFAULT_WIDTH_IN, height))
    output.parent.mkdir(parents=True, exist_ok=True)
    fig.legend(handles=legend_handles(data), loc='lower center', fontsize=7, ncol=3,
               frameon=False)
    fig.subplots_adjust(left=0.1, right=0.98, top=0.92, bottom=LEGEND_IN / height + 0.08)
    writer = PillowWriter(fps=fps)
    with writer.saving(fig, str(output), dpi):
        for snap in data.snapshots:
            ax.clear()
            draw_world(ax, data, snap)
            ax.set_xlim(x0, x1)
            ax.set_ylim(y0, y1)
            ax.set_title(f'{data.title}: {panel_title(data, snap)}', fontsize=10)
            writer.grab_frame()
    plt.close(fig)
    return output


def make_gif(bag_path: str | Path, output: str | Path, n_frames: int = DEFAULT_FRAMES,
             fps: float = DEFAULT_FPS, dpi: int = DEFAULT_DPI, frame_id: str = '') -> Path:
    """Read a bag and write its GIF; return the GIF's path."""
    data = load_run(bag_path, n_instants=n_frames)
    if not data.snapshots:
        raise ValueError(f'{bag_path}: no /ellipses or cloud messages to draw')
    stamps, lines, path_frame = load_paths(bag_path)
    return write_gif(data, (stamps, lines), Path(output), frame_id or path_frame or 'odom',
                     fps=fps, dpi=dpi)


def run(args: argparse.Namespace) -> int:
    """Write the GIF of ``args.bag``; print its path and size."""
    if args.frames < 1 or args.fps <= 0 or args.dpi < 10:
        print('ellipsoid-nav gif: --frames >= 1, --fps > 0 and --dpi >= 10 are needed')
        return 2
    output = make_gif(args.bag, args.output, args.frames, args.fps, args.dpi, args.frame_id)
    print(f'{output}: {len(load_run_frames(output))} frames, '
          f'{output.stat().st_size / 1e6:.2f} MB')
    return 0


def load_run_frames(gif_path: str | Path) -> list:
    """Return the frames of a written GIF (Pillow images), to check what was written."""
    from PIL import Image, ImageSequence
    with Image.open(gif_path) as image:
        return [frame.copy() for frame in ImageSequence.Iterator(image)]
