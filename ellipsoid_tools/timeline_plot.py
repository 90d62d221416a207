"""
The timeline figure of a run: each track's id over time (top) and its speed (bottom).

It shows at a glance what snapshots cannot: continuity (one object under one id is one
unbroken horizontal line on top; fragmentation is a staircase of short lines) and phantom
motion (static structure is a flat band near 0 m/s at the bottom; a wall whose ellipse slides
with the view rises above the dashed "moving" threshold). Colours are the track-id colours of
the snapshot figure (:func:`world_plot.track_color`), and the snapshot instants are marked with
their panel letters, so the two figures are read together. ``ellipsoid-nav replay --png P``
writes it as ``P_timeline.png``; the demo next to its PNG.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Iterable, Sequence

from ellipsoid_common.track import Track
from ellipsoid_tools.world_plot import panel_letter, track_color
import numpy as np

# [m/s] the speed axis ends at the fastest sample, cut at this or 1.2 x the p95 speed when
# that is larger (one outlier must not flatten the band of static structure near 0)
SPEED_CAP_MPS = 3.0
GAP_FRAMES = 1.5        # a line breaks where an id is missing longer than this many frames


def timeline_rows(frames: Iterable[tuple[float, Sequence[Track]]]) -> np.ndarray:
    """Return (n, 3) rows ``t [s], track id, speed [m/s]``, one per track and frame."""
    rows = [(t, tr.id, math.hypot(tr.vx, tr.vy)) for t, tracks in frames for tr in tracks]
    return np.asarray(rows, dtype=float).reshape(-1, 3)


def _runs(t: np.ndarray, gap_s: float) -> list[slice]:
    """Return the slices of sorted times ``t`` without a gap longer than ``gap_s``."""
    breaks = np.flatnonzero(np.diff(t) > gap_s) + 1
    edges = [0, *breaks.tolist(), len(t)]
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:])]


def frame_period(rows: np.ndarray) -> float:
    """Return the median time [s] between distinct frame stamps (1.0 with fewer than 2)."""
    stamps = np.unique(rows[:, 0])
    return float(np.median(np.diff(stamps))) if stamps.size > 1 else 1.0


def speed_axis_top(speeds: np.ndarray) -> float:
    """Return the top [m/s] of the speed axis (see :data:`SPEED_CAP_MPS`)."""
    if not speeds.size:
        return SPEED_CAP_MPS
    cap = max(SPEED_CAP_MPS, 1.2 * float(np.percentile(speeds, 95)))
    return max(min(float(speeds.max()), cap), 0.5)


def _draw_tracks(ax_id, ax_v, rows: np.ndarray, t0: float, top: float) -> None:
    """Draw every id as lines (unbroken while seen) with a dot per frame (few artists)."""
    from matplotlib.collections import LineCollection
    gap_s = GAP_FRAMES * frame_period(rows)
    id_lines, speed_lines, line_colors = [], [], []
    for track_id in np.unique(rows[:, 1]):
        mine = rows[rows[:, 1] == track_id]
        mine = mine[np.argsort(mine[:, 0])]
        t, speed = mine[:, 0] - t0, np.minimum(mine[:, 2], top)
        for run in _runs(mine[:, 0], gap_s):
            id_lines.append(np.column_stack([t[run], mine[run, 1]]))
            speed_lines.append(np.column_stack([t[run], speed[run]]))
            line_colors.append(track_color(int(track_id)))
    ax_id.add_collection(LineCollection(id_lines, colors=line_colors, linewidths=3.0))
    ax_v.add_collection(LineCollection(speed_lines, colors=line_colors, linewidths=0.8,
                                       alpha=0.8))
    dot_colors = [track_color(int(i)) for i in rows[:, 1]]
    ax_id.scatter(rows[:, 0] - t0, rows[:, 1], c=dot_colors, s=4)
    ax_v.scatter(rows[:, 0] - t0, np.minimum(rows[:, 2], top), c=dot_colors, s=5)


def _mark_snapshots(axes, marks: Sequence[float], t0: float) -> None:
    """Draw a dotted vertical line per snapshot instant, labelled with its panel letter."""
    for k, t in enumerate(marks):
        for ax in axes:
            ax.axvline(t - t0, color='0.4', linestyle=':', linewidth=1.0)
        axes[0].annotate(f'({panel_letter(k)})', (t - t0, 0.98),
                         xycoords=('data', 'axes fraction'), ha='center', va='top',
                         fontsize=8, bbox={'boxstyle': 'round,pad=0.1', 'facecolor': 'white',
                                           'edgecolor': 'none'})


def plot_timeline(rows: np.ndarray, png_path: str | Path, title: str,
                  marks: Sequence[float] = (), t0: float | None = None,
                  dpi: int = 100) -> Path:
    """
    Write the timeline of ``rows`` (from :func:`timeline_rows`) to ``png_path``.

    :param marks: snapshot instants [s] (same clock as ``rows``), lettered (a), (b), ...
    :param t0: time [s] shown as 0 (default: the first row).
    """
    import matplotlib            # heavy: imported only when a figure is drawn
    matplotlib.use('Agg')
    from matplotlib.lines import Line2D
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    from ellipsoid_tools.tracking_metrics import MOVING_MPS
    if t0 is None:
        t0 = float(rows[:, 0].min()) if rows.size else 0.0
    fig, (ax_id, ax_v) = plt.subplots(2, 1, sharex=True, figsize=(9.0, 7.0))
    top = speed_axis_top(rows[:, 2])
    if rows.size:
        _draw_tracks(ax_id, ax_v, rows, t0, top)
    ax_v.axhline(MOVING_MPS, color='k', linestyle='--', linewidth=0.8)
    _mark_snapshots((ax_id, ax_v), marks, t0)
    n_ids = int(np.unique(rows[:, 1]).size) if rows.size else 0
    ax_id.set_title(f'{n_ids} track ids; one object under one id = one unbroken line',
                    fontsize=9)
    ax_id.set_ylabel('track id')
    ax_id.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax_v.set(ylabel='speed |v| [m/s]', xlabel='time since the first frame [s]',
             ylim=(0.0, top * 1.03))
    for ax in (ax_id, ax_v):
        ax.grid(True, linewidth=0.3)
    fig.legend(handles=[
        Line2D([], [], color=track_color(1), marker='.', label='one track (colour = its id, as '
               'in the snapshots); static structure lies flat near 0'),
        Line2D([], [], color='k', linestyle='--', label=f'{MOVING_MPS:g} m/s: "moving"'),
        Line2D([], [], color='0.4', linestyle=':', label='snapshot (a), (b), ...')],
        loc='lower center', ncol=2, fontsize=8, frameon=False)
    if rows.size and rows[:, 2].max() > top:
        ax_v.text(0.0, 1.01, f'speeds above {top:.1f} m/s drawn at the top',
                  transform=ax_v.transAxes, fontsize=7, va='bottom')
    fig.suptitle(title, fontsize=10)
    fig.subplots_adjust(left=0.08, right=0.98, top=0.86, bottom=0.17, hspace=0.25)
    png_path = Path(png_path)
    png_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png_path, dpi=dpi)
    plt.close(fig)
    return png_path


def timeline_path(png_path: str | Path) -> Path:
    """Return where the timeline of the snapshot figure ``png_path`` goes (``X_timeline.png``)."""
    path = Path(png_path)
    return path.with_name(f'{path.stem}_timeline{path.suffix or ".png"}')
