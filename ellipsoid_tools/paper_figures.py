"""
The PNG figures of the ``bench paper`` report: Map-2 motion errors, compute time, paths.

matplotlib is imported inside the functions that draw (it takes over a second to import and only
the report's last step needs it), with the non-interactive Agg backend.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from sim_world.scenario import load_scenario
from sim_world.show import draw_scenario


def _pyplot() -> Any:
    """Return ``matplotlib.pyplot`` on the Agg backend (heavy import, deferred to drawing)."""
    import matplotlib            # heavy (~1 s): imported only when a figure is drawn
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def plot_motion_errors(episode: Any, path: Path) -> None:
    """Write the Map-2 figure: |v̂ − v| (left) and |ω̂ − ω| (right) per frame."""
    plt = _pyplot()
    floor = 1e-4   # log axes: an exact zero is drawn at the floor
    rows = episode.velocity_errors
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), constrained_layout=True)
    for track_id in np.unique(rows[:, 2]) if rows.size else []:
        sel = rows[:, 2] == track_id
        axes[0].plot(rows[sel, 0] + 1, np.maximum(rows[sel, 5], floor), lw=0.8, alpha=0.6,
                     label=f'track {int(track_id)}')
        axes[1].plot(rows[sel, 0] + 1, np.maximum(rows[sel, 6], floor), lw=0.8, alpha=0.6)
    err_v, err_w = episode.frame_velocity_errors('mean')
    frames = np.arange(1, episode.n_frames + 1)
    axes[0].plot(frames, np.maximum(err_v, floor), 'k-', lw=1.8, label='mean over tracks')
    axes[1].plot(frames, np.maximum(err_w, floor), 'k-', lw=1.8)
    axes[0].axhline(0.3, color='tab:red', ls='--', lw=0.8, label='0.3 m/s target')
    axes[1].axhline(0.15, color='tab:red', ls='--', lw=0.8, label='0.15 rad/s target')
    axes[0].set(xlabel='frame', ylabel='|v̂ − v| [m/s]', title='linear velocity error (Map-2)')
    axes[1].set(xlabel='frame', ylabel='|ω̂ − ω| [rad/s]',
                title='angular velocity error (Map-2)')
    for ax in axes:
        ax.set_yscale('log')
        ax.set_xlim(0, min(episode.n_frames, 60) + 1)
        ax.grid(alpha=0.3, which='both')
    axes[1].legend(fontsize=7)
    axes[0].legend(fontsize=7)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_compute_time(episodes: dict[str, Any], path: Path) -> None:
    """Write the compute-time figure: perception ms per frame for each map (ours)."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), constrained_layout=True,
                             gridspec_kw={'width_ratios': [2, 1]})
    names = list(episodes)
    for name in names:
        ep = episodes[name]
        axes[0].plot(np.arange(1, ep.n_frames + 1), ep.perception_ms, lw=1,
                     label=f'{name} ({int(np.median(ep.n_points))} pts)')
    axes[0].set(xlabel='frame', ylabel='perception [ms]', title='perception time per frame (ours)')
    axes[0].set_yscale('log')
    axes[0].grid(alpha=0.3, which='both')
    axes[0].legend(fontsize=7)
    axes[1].boxplot([episodes[n].perception_ms for n in names], showfliers=True)
    axes[1].set_xticks(range(1, len(names) + 1), names, rotation=30)
    axes[1].set(ylabel='perception [ms]', title='distribution')
    axes[1].grid(alpha=0.3)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_trajectories(episodes: dict[str, Any], path: Path) -> None:
    """Write one panel per map: the scenario at t = 0 and the vehicle path of ours (blue)."""
    plt = _pyplot()
    names = list(episodes)
    fig, axes = plt.subplots(1, len(names), figsize=(3.6 * len(names), 3.6),
                             constrained_layout=True, squeeze=False)
    for ax, name in zip(axes[0], names):
        ep = episodes[name]
        try:
            draw_scenario(ax, load_scenario(name), 0.0)
        except Exception:   # noqa: BLE001 - a figure without the scenario drawing is still useful
            pass
        for snap in ep.snapshots:
            _draw_tracks(ax, snap.tracks, alpha=0.5)
        ax.plot(ep.trajectory[:, 1], ep.trajectory[:, 2], 'b-', lw=1.5)
        ax.set_title(f'{name}: {ep.status}'
                     + (f' {ep.time_to_goal_s:.2f} s' if ep.reached else ''), fontsize=9)
        ax.set_aspect('equal')
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _draw_tracks(ax: Any, tracks: list[Any], alpha: float) -> None:
    """Draw each track's ellipse outline (orange) on ``ax``."""
    from matplotlib.patches import Ellipse as EllipsePatch   # heavy; pyplot is loaded by now
    for track in tracks:
        ax.add_patch(EllipsePatch((track.cx, track.cy), 2 * track.r2, 2 * track.r1,
                                  angle=np.degrees(track.theta), fill=False, ec='tab:orange',
                                  lw=0.8, alpha=alpha))
