"""
What ``ellipsoid-nav replay`` produces: per-frame records, the summary, the output bag, PNGs.

:class:`ReplayResult` holds every replayed frame and gives the printed summary (frames,
ellipses per frame, ms per frame, coverage, velocity error against ground truth);
:class:`OutputBag` writes ``/ellipses``, ``/ellipses/markers`` (and ``/cmd_force``) at the
input messages' log times; :func:`write_png` draws the replay's snapshots and its track
timeline with ``run_plot``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from pathlib import Path
import statistics
from typing import Any, Iterable, Sequence

from ellipsoid_common.ellipse import ellipse_level
from ellipsoid_common.track import Track
from ellipsoid_nav.bag import BagWriter, make_qos_dict
from ellipsoid_nav.ellipse_array import encode_tracks
from ellipsoid_nav.marker_conversions import tracks_to_markers
from ellipsoid_nav.nav_conversions import force_to_wrench_stamped
import numpy as np

WARMUP_FRAMES = 5            # velocity errors are reported from this frame on
COVERAGE_TOL = 1e-6          # level-set slack when counting covered points


def covered_share(tracks: Sequence[Track], points: np.ndarray) -> float:
    """Return the share of ``points`` inside at least one track's ellipse (1.0 for none)."""
    if len(points) == 0:
        return 1.0
    inside = np.zeros(len(points), dtype=bool)
    for tr in tracks:
        level = ellipse_level(points[:, 0], points[:, 1], tr.cx, tr.cy, max(tr.r1, 1e-12),
                              max(tr.r2, 1e-12), tr.theta, math.cos, math.sin)
        inside |= level <= 1.0 + COVERAGE_TOL
    return float(inside.mean())


def percentile(values: Iterable[float], q: float) -> float:
    """Return ``np.percentile`` of ``values``, NaN for no values."""
    data = np.asarray(list(values), dtype=float)
    return float(np.percentile(data, q)) if data.size else float('nan')


@dataclass
class FrameRecord:
    """One replayed frame."""

    index: int
    log_time_ns: int
    stamp: float                  # [s] source header stamp (+ scan_time_offset_s for a scan)
    n_points: int
    tracks: list[Track]
    compute_ms: float
    coverage: float
    points: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 2)))
    plan: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 2)))  # MPC [m]


@dataclass
class ReplayResult:
    """What a replay produced; :meth:`summary` is what the CLI prints."""

    bag: str
    source_topic: str
    source_frame: str
    frames: list[FrameRecord] = field(default_factory=list)
    skipped: dict[str, int] = field(default_factory=dict)
    velocity_rows: list[list[float]] = field(default_factory=list)  # closed_loop columns
    mpc_ms: list[float] = field(default_factory=list)
    out_bag: str = ''
    png: str = ''
    timeline_png: str = ''
    recorded_counts: list[int] = field(default_factory=list)

    def skip(self, reason: str) -> None:
        """Count a source message that gave no frame, by reason."""
        self.skipped[reason] = self.skipped.get(reason, 0) + 1

    def velocity_errors(self, warmup_frames: int = WARMUP_FRAMES
                        ) -> tuple[np.ndarray, np.ndarray]:
        """Return per-track |v̂ − v| [m/s] and |ω̂ − ω| [rad/s] from frame ``warmup_frames`` on."""
        rows = np.asarray(self.velocity_rows, dtype=float).reshape(-1, 13)
        rows = rows[rows[:, 0] >= warmup_frames]
        return rows[:, 5], rows[:, 6]

    def summary(self) -> dict[str, Any]:
        """Return the key numbers of the replay (medians, p95, ranges)."""
        counts = [len(f.tracks) for f in self.frames]
        ms = [f.compute_ms for f in self.frames]
        coverage = [f.coverage for f in self.frames]
        out: dict[str, Any] = {
            'bag': self.bag, 'source': self.source_topic, 'source_frame': self.source_frame,
            'frames': len(self.frames), 'skipped': dict(self.skipped),
            'points_per_frame_median': (statistics.median([f.n_points for f in self.frames])
                                        if self.frames else 0),
            'ellipses_per_frame': {'mean': float(np.mean(counts)) if counts else 0.0,
                                   'min': min(counts, default=0), 'max': max(counts, default=0)},
            'ms_per_frame': {'median': percentile(ms, 50), 'p95': percentile(ms, 95)},
            'coverage': {'min': min(coverage, default=1.0),
                         'mean': float(np.mean(coverage)) if coverage else 1.0,
                         'frames_fully_covered': int(sum(c >= 1.0 for c in coverage))},
            'track_ids': len({t.id for f in self.frames for t in f.tracks}),
        }
        if self.velocity_rows:
            err_v, err_w = self.velocity_errors()
            out['velocity_error'] = {
                'after_frame': WARMUP_FRAMES, 'samples': int(err_v.size),
                'v_median': percentile(err_v, 50), 'v_p95': percentile(err_v, 95),
                'omega_median': percentile(err_w, 50), 'omega_p95': percentile(err_w, 95)}
        if self.mpc_ms:
            out['mpc_ms'] = {'median': percentile(self.mpc_ms, 50),
                             'p95': percentile(self.mpc_ms, 95)}
        if self.recorded_counts:
            out['recorded_ellipses_frames'] = len(self.recorded_counts)
        if self.out_bag:
            out['out_bag'] = self.out_bag
        if self.png:
            out['png'] = self.png
            out['timeline_png'] = self.timeline_png
        return out


def format_summary(summary: dict[str, Any]) -> str:
    """Return the human-readable lines of a replay summary."""
    e = summary['ellipses_per_frame']
    lines = [
        f"replay {summary['bag']}: {summary['frames']} frames of {summary['source']} "
        f"(frame {summary['source_frame'] or '?'}), skipped {summary['skipped'] or 'none'}",
        f"  ellipses per frame: mean {e['mean']:.2f}, min {e['min']}, max {e['max']}; "
        f"{summary['track_ids']} track ids",
        f"  ms per frame: median {summary['ms_per_frame']['median']:.1f}, "
        f"p95 {summary['ms_per_frame']['p95']:.1f}",
        f"  coverage per frame: min {summary['coverage']['min']:.3f}, mean "
        f"{summary['coverage']['mean']:.3f}, fully covered "
        f"{summary['coverage']['frames_fully_covered']}/{summary['frames']}",
    ]
    if 'velocity_error' in summary:
        v = summary['velocity_error']
        lines.append(f"  velocity error after frame {v['after_frame']} ({v['samples']} samples): "
                     f"|dv| median {v['v_median']:.3f} p95 {v['v_p95']:.3f} m/s, |dw| median "
                     f"{v['omega_median']:.3f} p95 {v['omega_p95']:.3f} rad/s")
    if 'mpc_ms' in summary:
        lines.append(f"  MPC ms: median {summary['mpc_ms']['median']:.1f}, "
                     f"p95 {summary['mpc_ms']['p95']:.1f}")
    if 'out_bag' in summary:
        lines.append(f"  wrote {summary['out_bag']}")
    if 'png' in summary:
        lines.append(f"  figure {summary['png']}, timeline {summary['timeline_png']}")
    return '\n'.join(lines)


class OutputBag:
    """The replay's output bag: ellipses, markers, optional force commands."""

    def __init__(self, path: str, planner: bool, overwrite: bool) -> None:
        self.writer = BagWriter(path, overwrite=overwrite,
                                custom_data={'ellipsoid_tools.replay': 'perception replay'})
        qos = [make_qos_dict('reliable', 'volatile', 5)]
        self.writer.add_topic('/ellipses', 'std_msgs/msg/Float64MultiArray', qos)
        self.writer.add_topic('/ellipses/markers', 'visualization_msgs/msg/MarkerArray', qos)
        if planner:
            self.writer.add_topic('/cmd_force', 'geometry_msgs/msg/WrenchStamped',
                                  [make_qos_dict('reliable', 'volatile', 10)])

    def write_frame(self, log_ns: int, tracks: list[Track], frame_id: str, header: Any) -> None:
        """Write one frame's ``/ellipses`` and ``/ellipses/markers`` (source stamp)."""
        self.writer.write_message('/ellipses', encode_tracks(tracks), log_ns)
        self.writer.write_message('/ellipses/markers',
                                  tracks_to_markers(tracks, frame_id, header.stamp), log_ns)

    def write_force(self, log_ns: int, force: np.ndarray, frame_id: str, header: Any) -> None:
        """Write one ``/cmd_force`` with the source stamp."""
        self.writer.write_message('/cmd_force',
                                  force_to_wrench_stamped(force, header.stamp, frame_id), log_ns)

    def close(self) -> str:
        """Finish the bag; return its path."""
        return str(self.writer.close())


def figure_title(result: ReplayResult, config: str) -> str:
    """Return the figures' title: the bag, the source topic and frame count, the config file."""
    return (f'replay of {Path(result.bag).name}: {result.source_topic} '
            f'({len(result.frames)} frames), config {Path(config).name}')


def write_png(result: ReplayResult, inputs: dict[str, Any], config: str, png: str,
              fixed_frame: str = 'odom') -> tuple[Path, Path]:
    """
    Draw the replay: snapshots where something happens, and the track timeline beside them.

    Both figures come from :func:`ellipsoid_tools.run_plot.write_run_figures` (the demo's
    too); return the snapshot PNG and the timeline PNG.
    """
    from ellipsoid_tools.run_plot import RunData, Snapshot, write_run_figures  # matplotlib
    truth, odom = inputs['truth'], inputs['odom']
    trajectory = np.array(sorted((t, *p) for t, p in zip(odom.stamps, odom.poses))) \
        if len(odom) else np.zeros((0, 4))
    frames = result.frames

    def outlines_at(t: float) -> list[np.ndarray]:
        return truth.outlines[int(np.argmin(np.abs(np.asarray(truth.outline_times) - t)))][0]

    def snapshot_at(index: int) -> Snapshot:
        frame = frames[index]
        return Snapshot(t=frame.stamp, points=frame.points, tracks=list(frame.tracks),
                        polygons=outlines_at(frame.stamp) if truth.outlines else [],
                        plan=frame.plan)

    data = RunData(snapshots=[], trajectory=trajectory, goal=inputs['goal'],
                   title=figure_title(result, config), frame_id=fixed_frame)
    return write_run_figures([(f.stamp, f.tracks) for f in frames], snapshot_at, data, png,
                             outlines_at if truth.outlines else None)
