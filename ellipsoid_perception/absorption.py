"""
Absorb the pieces the clustering cut off a tracked object into that track's measurement.

On a laser the mixture and the free-space splits cut one obstacle differently from frame to
frame: a plus whose arms hide each other, a wall seen past an occluder, a box side seen edge-on
come out as one more ellipse than the frame before. The tracker matches one of them to the
object's track; every other one started a new track, and that new id is an id switch
(``python -m ellipsoid_tools.tracking_switches``: ``extra-piece``, most switches at 5 Hz).

A measurement the assignment left over whose points lie on the carried last points of a track
matched this frame (at least ``absorb_min_share`` of them within ``registration_gate_m``: the
track held those points a frame ago) is such a piece: its points join that track's measurement,
which becomes the covering ellipse of both (Khachiyan, so every point stays covered), and no
track starts. Two guards keep an absorption from gluing two objects:

- the piece must be in the same segment as the track's measurement (the pipeline passes each
  ellipse's segment; an unsegmented frame absorbs nothing): the range-adaptive segmentation
  never joins a person to the wall behind it, so neither does this;
- the covering ellipse may exceed neither of the track's last semi-axes by more than
  ``absorb_max_growth_m``: the joined points are where the track already was.

The rule is :class:`~ellipsoid_perception.association.AssociationConfig` ``absorb_*`` (off by
default); :meth:`~ellipsoid_perception.tracking.Tracker.update` calls :func:`absorb_pieces`
right after the assignment.
"""
from __future__ import annotations

from ellipsoid_perception.association import AssociationConfig
from ellipsoid_perception.mvee import mvee
from ellipsoid_perception.track_geometry import canonical
import numpy as np

Measurement = tuple[float, float, float, float, float]   # cx, cy [m], r1 <= r2 [m], theta


def piece_owners(overlap: np.ndarray, pairs: list[tuple[int, int]],
                 segments: list[int] | None, min_share: float) -> dict[int, int]:
    """
    Return, per left-over measurement that is a piece of a matched track, the main measurement.

    A left-over measurement ``m`` belongs to the matched track ``t`` it shares the largest
    overlap with, if that overlap is at least ``min_share`` and ``m`` lies in the segment of
    the measurement ``t`` matched. Without segments nothing is absorbed: an unsegmented
    frame's ellipses may already bridge two objects (closed-loop Map-5 in lidar sensing,
    unsegmented, collided with the absorption on).

    :param overlap: (T, M) share of each measurement's points near each track's carried
        points.
    :param pairs: the assignment's (track row, measurement) pairs.
    :param segments: the segment of each measurement (None: not segmented, none joins).
    :returns: ``{piece measurement: measurement of its track}``.
    """
    if min_share <= 0.0 or not pairs or overlap is None or segments is None:
        return {}
    rows = np.array([t for t, _ in pairs])
    mains = np.array([m for _, m in pairs])
    left = np.setdiff1d(np.arange(overlap.shape[1]), mains)
    owners: dict[int, int] = {}
    for piece in left:
        shares = overlap[rows, piece].copy()
        shares[[segments[m] != segments[piece] for m in mains]] = 0.0
        best = int(np.argmax(shares))
        if shares[best] >= min_share:
            owners[int(piece)] = int(mains[best])
    return owners


def covering_measurement(point_sets: list[np.ndarray]) -> Measurement:
    """Return the covering ellipse (Khachiyan, Table I tolerance) of the joined point sets."""
    return canonical(mvee(np.vstack(point_sets)))


def absorb_pieces(measurements: list[Measurement], point_sets: list[np.ndarray | None],
                  pairs: list[tuple[int, int]], overlap: np.ndarray | None,
                  track_axes: dict[int, tuple[float, float]], segments: list[int] | None,
                  config: AssociationConfig
                  ) -> tuple[list[Measurement], list[np.ndarray | None], set[int]]:
    """
    Return the measurements and point sets with the pieces joined, and the absorbed pieces.

    :param track_axes: ``{main measurement: (r1, r2) of its track's last shape [m]}``.
    :returns: the measurements and point sets (a main one replaced by the covering ellipse
        and the joined points), and the indices of the absorbed pieces (they start no track).
    """
    owners = piece_owners(overlap, pairs, segments, config.absorb_min_share)
    if not owners:
        return measurements, point_sets, set()
    measurements, point_sets = list(measurements), list(point_sets)
    absorbed: set[int] = set()
    for main in sorted(set(owners.values())):
        pieces = [p for p, m in owners.items() if m == main and point_sets[p] is not None]
        if not pieces or point_sets[main] is None:
            continue
        joined = [point_sets[main]] + [point_sets[p] for p in pieces]
        union = covering_measurement(joined)
        r1, r2 = track_axes[main]
        if union[2] > r1 + config.absorb_max_growth_m or \
                union[3] > r2 + config.absorb_max_growth_m:
            continue
        measurements[main] = union
        point_sets[main] = np.vstack(joined)
        absorbed.update(pieces)
    return measurements, point_sets, absorbed
