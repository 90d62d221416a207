"""
Semi-automatic person labels for the real Neato person-follower bag, and their check plot.

``python -m ellipsoid_tools.tracking_labels BAG OUT.csv [--plot PNG]`` writes one row per
``/projected_stable_scan`` frame: ``stamp, x, y`` of the followed person in ``odom`` [s, m, m],
or ``absent``. The rule (documented in ``data/labels/README.md``):

1. cluster the frame's points (single linkage at ``LINK_M``: DBSCAN eps, one sample);
2. the person is a cluster whose centroid is ``FRONT_MIN_M``..``FRONT_MAX_M`` from the robot
   and within ``FRONT_HALF_ANGLE_RAD`` of its heading (a follower keeps its target ahead);
3. while a label exists, keep the candidate nearest to the last label within ``GATE_MPS`` times
   the time since it (a walking person); nothing in the gate within ``REACQUIRE_S`` of the last
   label means ``absent`` (better no label than a jump to another object); later, (re)acquire
   the nearest candidate in front;
4. the label is the centroid of the points within ``PERSON_RADIUS_M`` of the chosen cluster's
   centroid (both legs, whether or not the linkage joined them);
5. a frame without such a cluster is ``absent``;
6. the person moves: a run of labels (no gap of ``REACQUIRE_S``) that never spans more than
   ``RUN_MIN_SPAN_M`` is a static object seen ahead while turning, and becomes ``absent``.

The labels are then checked by eye on the plot (every frame's points, the labels over time,
the robot path) and by their speed: a label that jumps faster than a person walks is reported.
"""
from __future__ import annotations

import argparse
import csv
from pathlib import Path

from ellipsoid_tools.tracking_sources import bag_frames
import numpy as np
from sklearn.cluster import DBSCAN

LINK_M = 0.3                 # cluster linkage [m]
FRONT_MIN_M = 0.2            # nearest person centroid to the robot [m]
FRONT_MAX_M = 1.6            # farthest [m]
FRONT_HALF_ANGLE_RAD = 1.0   # +- about the heading [rad]
GATE_MPS = 1.5               # fastest plausible label motion [m/s]
GATE_MIN_M = 0.25            # gate floor for consecutive frames [m]
REACQUIRE_S = 1.0            # a label lost for less than this is not re-acquired elsewhere [s]
PERSON_RADIUS_M = 0.4        # the label is the centroid of the points this near the cluster [m]
RUN_MIN_SPAN_M = 0.2         # a label run that spans less did not move [m]
MIN_DT_S = 0.05              # shortest stamp gap a label speed is computed over [s]
TOPIC = '/projected_stable_scan'


def _candidates(points: np.ndarray, robot: np.ndarray) -> np.ndarray:
    """Return the centroids (k, 2) of the clusters in front of the robot."""
    if len(points) == 0:
        return np.zeros((0, 2))
    labels = DBSCAN(eps=LINK_M, min_samples=1).fit_predict(points)
    centroids = np.array([points[labels == k].mean(axis=0) for k in range(labels.max() + 1)])
    offset = centroids - robot[:2]
    distance = np.hypot(offset[:, 0], offset[:, 1])
    bearing = np.angle(np.exp(1j * (np.arctan2(offset[:, 1], offset[:, 0]) - robot[2])))
    front = (distance >= FRONT_MIN_M) & (distance <= FRONT_MAX_M) & \
        (np.abs(bearing) <= FRONT_HALF_ANGLE_RAD)
    return centroids[front]


def label_frames(frames: list[tuple[float, np.ndarray, np.ndarray]]
                 ) -> list[tuple[float, np.ndarray | None]]:
    """Return ``(stamp, person xy or None)`` per frame by the rule of the module docstring."""
    labels: list[tuple[float, np.ndarray | None]] = []
    last, last_stamp = None, 0.0
    for stamp, points, robot in frames:
        candidates = _candidates(points, robot)
        chosen = None
        if len(candidates) and last is not None:
            gaps = np.linalg.norm(candidates - last, axis=1)
            gate = max(GATE_MIN_M, GATE_MPS * (stamp - last_stamp))
            if gaps.min() <= gate:
                chosen = candidates[int(np.argmin(gaps))]
        recent = last is not None and stamp - last_stamp < REACQUIRE_S
        if chosen is None and len(candidates) and not recent:
            chosen = candidates[int(np.argmin(np.linalg.norm(candidates - robot[:2], axis=1)))]
        if chosen is not None:
            near = np.linalg.norm(points - chosen, axis=1) <= PERSON_RADIUS_M
            chosen = points[near].mean(axis=0)
            last, last_stamp = chosen, stamp
        labels.append((stamp, chosen))
    return _drop_still_runs(labels)


def _drop_still_runs(labels: list[tuple[float, np.ndarray | None]]
                     ) -> list[tuple[float, np.ndarray | None]]:
    """Mark ``absent`` every run of labels that never moved ``RUN_MIN_SPAN_M`` (rule 6)."""
    runs: list[list[int]] = []
    last_stamp = -np.inf
    for index, (stamp, xy) in enumerate(labels):
        if xy is None:
            continue
        if not runs or stamp - last_stamp >= REACQUIRE_S:
            runs.append([])
        runs[-1].append(index)
        last_stamp = stamp
    out = list(labels)
    for run in runs:
        xy = np.array([labels[i][1] for i in run])
        span = float(np.max(np.linalg.norm(xy[:, None] - xy[None], axis=2)))
        if span < RUN_MIN_SPAN_M:
            for i in run:
                out[i] = (labels[i][0], None)
    return out


def write_labels(labels: list[tuple[float, np.ndarray | None]], path: str | Path) -> None:
    """Write the CSV: ``stamp,x,y`` [s, m, m] with ``absent`` in x and y for missing frames."""
    with open(path, 'w', newline='', encoding='utf-8') as handle:
        writer = csv.writer(handle)
        writer.writerow(['stamp', 'x', 'y'])
        for stamp, xy in labels:
            cells = ['absent', 'absent'] if xy is None else [f'{xy[0]:.3f}', f'{xy[1]:.3f}']
            writer.writerow([f'{stamp:.6f}', *cells])


def read_labels(path: str | Path) -> list[tuple[float, np.ndarray | None]]:
    """Read the CSV written by :func:`write_labels`."""
    with open(path, encoding='utf-8') as handle:
        rows = list(csv.DictReader(handle))
    return [(float(r['stamp']), None if r['x'] == 'absent'
             else np.array([float(r['x']), float(r['y'])])) for r in rows]


def label_at(labels: list[tuple[float, np.ndarray | None]], stamp: float,
             max_dt_s: float = 0.1) -> np.ndarray | None:
    """Return the label nearest to ``stamp`` (None when absent or farther than ``max_dt_s``)."""
    stamps = np.array([s for s, _ in labels])
    index = int(np.argmin(np.abs(stamps - stamp)))
    return labels[index][1] if abs(stamps[index] - stamp) <= max_dt_s else None


def label_speeds(labels: list[tuple[float, np.ndarray | None]]) -> np.ndarray:
    """
    Return the speed [m/s] between consecutive present labels (nan across absences).

    Pairs closer than ``MIN_DT_S`` give nan: the bag has frames 10 ms apart whose stamps
    jitter more than the person moves, so their quotient says nothing.
    """
    speeds = []
    for (t0, a), (t1, b) in zip(labels[:-1], labels[1:]):
        ok = a is not None and b is not None and t1 - t0 >= MIN_DT_S
        speeds.append(float(np.linalg.norm(b - a) / (t1 - t0)) if ok else float('nan'))
    return np.asarray(speeds)


def plot_labels(frames: list, labels: list, path: str | Path) -> None:
    """Save the check plot: points, labels coloured by time, robot path; and label speed."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    t0 = frames[0][0]
    fig, (ax, ax_t) = plt.subplots(1, 2, figsize=(14, 6))
    for stamp, points, _ in frames:
        ax.scatter(points[:, 0], points[:, 1], s=2, color='0.7')
    present = np.array([(s - t0, *xy) for s, xy in labels if xy is not None])
    robot = np.array([r for _, _, r in frames])
    ax.plot(robot[:, 0], robot[:, 1], 'g-', label='robot path (odom)')
    sc = ax.scatter(present[:, 1], present[:, 2], c=present[:, 0], s=14, cmap='viridis',
                    label='person label')
    fig.colorbar(sc, ax=ax, label='time since first frame [s]')
    ax.set(xlabel='x [m] (odom)', ylabel='y [m] (odom)', aspect='equal',
           title='person labels on all points (grey)')
    ax.legend(loc='upper right')
    times = np.array([s - t0 for s, _ in labels])
    distance = [np.nan if xy is None else float(np.linalg.norm(xy - r[:2]))
                for (_, xy), (_, _, r) in zip(labels, frames)]
    ax_t.plot(times, distance, 'o-', ms=3, label='label distance to robot [m]')
    ax_t.plot(times[1:], label_speeds(labels), 'x-', ms=3, label='label speed [m/s]')
    ax_t.set(xlabel='time since first frame [s]', ylabel='[m] / [m/s]',
             title=f'{sum(xy is None for _, xy in labels)} of {len(labels)} frames absent')
    ax_t.grid(True)
    ax_t.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Label the bag, write the CSV and optionally the check plot."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('bag')
    parser.add_argument('out')
    parser.add_argument('--plot', default='', help='check PNG')
    args = parser.parse_args(argv)
    frames = bag_frames(args.bag, TOPIC)
    labels = label_frames(frames)
    write_labels(labels, args.out)
    if args.plot:
        plot_labels(frames, labels, args.plot)
    speeds = label_speeds(labels)
    print(f'{len(labels)} frames, {sum(xy is None for _, xy in labels)} absent, label speed '
          f'median {np.nanmedian(speeds):.2f} max {np.nanmax(speeds):.2f} m/s')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
