"""
Tracking metrics against per-point truth: identity, velocity, static structure, coverage.

A track is matched, in each frame, to the object owning most of the labelled points inside its
ellipse; a track with no point inside is a false track; a track whose points are all
unlabelled is neither. An object is *seen* in a frame when it has ``MIN_SEEN_POINTS`` points.

- identity (objects with ``identity``): an object of ``parts`` ellipses (a plus has 2) counts
  as ``parts`` truth units. ``ids_per_part`` = distinct track ids ever matched / parts
  (1 is ideal: fragmentation shows as > 1); ``switches_per_part_100f`` = new ids after the
  object's first seen frame, beyond the ``parts`` ids it is owed (a part first seen later
  starts its own track: no switch), per part and 100 seen frames; ``idf1`` over the whole
  sequence with a one-to-one assignment of track ids to truth units (unit frames = seen
  frames); and, per
  object, the share of its seen frames covered by its most frequent id and its longest run.
- velocity (moving objects, tracks aged >= ``MIN_AGE``): RMSE of ``(vx, vy)`` against the rigid
  velocity at the ellipse centre (``closed_loop.rigid_velocity_at``) and of omega.
- static structure (static objects, aged >= ``MIN_AGE``): speed median / p90 and the share of
  track-frames faster than ``MOVING_MPS``; also static tracks "moving" per frame.
- per frame: false tracks (no point inside), extra tracks (matched to an object beyond its
  part count: a wall cut into pieces), coverage (share of the points inside some ellipse).
"""
from __future__ import annotations

from collections import defaultdict
from typing import Any

from ellipsoid_common.ellipse import ellipse_level
from ellipsoid_common.track import Track
from ellipsoid_tools.closed_loop import rigid_velocity_at
from ellipsoid_tools.tracking_sources import Sequence
import numpy as np
from scipy.optimize import linear_sum_assignment

MIN_SEEN_POINTS = 3
MIN_AGE = 5
MOVING_MPS = 0.3
INSIDE_LEVEL = 1.0 + 1e-6


def inside_matrix(tracks: list[Track], points: np.ndarray) -> np.ndarray:
    """Return (tracks, points) bool: point inside the track's ellipse."""
    if not tracks or not len(points):
        return np.zeros((len(tracks), len(points)), dtype=bool)
    return np.array([ellipse_level(points[:, 0], points[:, 1], t.cx, t.cy, max(t.r1, 1e-9),
                                   max(t.r2, 1e-9), t.theta) <= INSIDE_LEVEL for t in tracks])


def match_tracks(tracks: list[Track], points: np.ndarray, owner: np.ndarray
                 ) -> tuple[list[int | None], np.ndarray]:
    """
    Return per track its object id (-1 false track, None only unlabelled) and the inside mask.

    Ties go to the lowest object id.
    """
    inside = inside_matrix(tracks, points)
    matched: list[int | None] = []
    for row in inside:
        if not np.any(row):
            matched.append(-1)
            continue
        owners = owner[row]
        owners = owners[owners >= 0]
        if not owners.size:
            matched.append(None)
            continue
        ids, counts = np.unique(owners, return_counts=True)
        matched.append(int(ids[np.argmax(counts)]))
    return matched, inside


def _percentile(values: list[float], q: float) -> float:
    data = np.asarray(values, dtype=float)
    data = data[np.isfinite(data)]
    return float(np.percentile(data, q)) if data.size else float('nan')


def _rmse(values: list[float]) -> float:
    data = np.asarray(values, dtype=float)
    data = data[np.isfinite(data)]
    return float(np.sqrt(np.mean(data ** 2))) if data.size else float('nan')


def _longest_run(flags: list[bool]) -> int:
    best = run = 0
    for flag in flags:
        run = run + 1 if flag else 0
        best = max(best, run)
    return best


def new_id_switches(new_ids: int, known_ids: int, parts: int) -> int:
    """
    Return how many of an object's ``new_ids`` in a frame are id switches.

    An object of ``parts`` ellipses is owed ``parts`` ids: the first id of a part seen only
    later (a plus whose second bar was hidden behind the first) starts that part's track and
    is no switch; every id beyond the object's ``parts`` is one.
    """
    return max(0, new_ids - max(0, parts - known_ids))


def seen_frames(sequence: Sequence) -> dict[int, list[int]]:
    """Return, per object whose ids count, the indices of the frames it is seen in."""
    seen: dict[int, list[int]] = defaultdict(list)
    for index, frame in enumerate(sequence.frames):
        ids, counts = np.unique(frame.owner[frame.owner >= 0], return_counts=True)
        for obj_id, count in zip(ids, counts):
            obj = sequence.objects.get(int(obj_id))
            if obj is not None and obj.identity and count >= MIN_SEEN_POINTS:
                seen[int(obj_id)].append(index)
    return seen


def identity_metrics(sequence: Sequence, matches: list[list[tuple[int, int]]]) -> dict:
    """Return the identity metrics from per-frame ``(track_id, object_id)`` matches."""
    seen = seen_frames(sequence)
    per_frame: dict[int, dict[int, set[int]]] = defaultdict(lambda: defaultdict(set))
    for index, pairs in enumerate(matches):
        for track_id, obj_id in pairs:
            if obj_id in seen:
                per_frame[obj_id][index].add(track_id)
    units, n_parts, part_frames, switches, distinct = [], 0, 0, 0, 0
    main_share, longest = {}, {}
    for obj_id, frames in seen.items():
        parts = sequence.objects[obj_id].parts
        n_parts += parts
        part_frames += parts * len(frames)
        known: set[int] = set()
        counts: dict[int, int] = defaultdict(int)
        for rank, index in enumerate(frames):
            ids = per_frame[obj_id].get(index, set())
            if rank > 0:
                switches += new_id_switches(len(ids - known), len(known), parts)
            known |= ids
            for track_id in ids:
                counts[track_id] += 1
        distinct += len(known)
        best = max(counts, key=counts.get) if counts else None
        main_share[obj_id] = counts[best] / len(frames) if best is not None else 0.0
        longest[obj_id] = _longest_run([best in per_frame[obj_id].get(i, ()) for i in frames])
        units += [(obj_id, len(frames))] * parts
    idtp, id_total = _idf1_counts(units, matches, seen)
    counts = {'parts': n_parts, 'distinct': distinct, 'switches': switches,
              'part_frames': part_frames, 'idtp': idtp, 'id_total': id_total}
    return {**identity_from_counts(counts), 'counts': counts, 'main_id_share': main_share,
            'longest_run': longest, 'seen_frames': {k: len(v) for k, v in seen.items()}}


def identity_from_counts(counts: dict[str, float]) -> dict[str, float]:
    """Return ids per part, switches per part and 100 frames, IDF1 from (summed) counts."""
    nan = float('nan')
    return {'ids_per_part': counts['distinct'] / counts['parts'] if counts['parts'] else nan,
            'switches_per_part_100f': 100.0 * counts['switches'] / counts['part_frames']
            if counts['part_frames'] else nan,
            'idf1': 2.0 * counts['idtp'] / counts['id_total'] if counts['id_total'] else nan}


def _idf1_counts(units: list[tuple[int, int]], matches: list[list[tuple[int, int]]],
                 seen: dict[int, list[int]]) -> tuple[float, float]:
    """
    Return (IDTP, truth + hypothesis frames) of IDF1 = 2 IDTP / that.

    Track ids are assigned one-to-one to truth units (parts) maximising the frames they share.
    """
    track_frames: dict[int, int] = defaultdict(int)
    together: dict[tuple[int, int], int] = defaultdict(int)
    seen_sets = {obj_id: set(frames) for obj_id, frames in seen.items()}
    for index, pairs in enumerate(matches):
        for track_id, obj_id in pairs:
            if obj_id not in seen:
                continue       # a track on unidentified structure (real bag) is no hypothesis
            track_frames[track_id] += 1
            if index in seen_sets[obj_id]:
                together[(obj_id, track_id)] += 1
    if not units or not track_frames:
        return 0.0, float(sum(n for _, n in units) + sum(track_frames.values()))
    track_ids = sorted(track_frames)
    gain = np.array([[together.get((obj_id, t), 0) for t in track_ids] for obj_id, _ in units])
    rows, cols = linear_sum_assignment(-gain)
    idtp = float(gain[rows, cols].sum())
    truth_total = float(sum(n for _, n in units))
    hyp_total = float(sum(track_frames.values()))
    return idtp, truth_total + hyp_total


def _extra_tracks(pairs: list[tuple[int, int]], sequence: Sequence, frame: Any) -> int:
    """Return the tracks on identity objects beyond their part count (over-segmentation)."""
    per_object: dict[int, int] = defaultdict(int)
    for _, obj_id in pairs:
        per_object[obj_id] += 1
    return sum(max(0, n - sequence.objects[obj_id].parts) for obj_id, n in per_object.items()
               if obj_id in sequence.objects and sequence.objects[obj_id].identity)


def evaluate(sequence: Sequence, outputs: list[list[Track]], ms: list[float]) -> dict[str, Any]:
    """Return every metric of one method on one sequence (see the module docstring)."""
    matches: list[list[tuple[int, int]]] = []
    err_v, err_w, static_speed, coverage, static_moving = [], [], [], [], []
    false_tracks, extra_tracks = [], []
    for frame, tracks in zip(sequence.frames, outputs):
        matched, inside = match_tracks(tracks, frame.points, frame.owner)
        pairs, moving_here = [], 0
        for track, obj_id in zip(tracks, matched):
            if obj_id is None or obj_id < 0:
                continue
            pairs.append((track.id, obj_id))
            obj = sequence.objects.get(obj_id)
            if obj is None or track.age < MIN_AGE:
                continue
            speed = float(np.hypot(track.vx, track.vy))
            if obj.static:
                static_speed.append(speed)
                moving_here += speed > MOVING_MPS
            elif obj_id in frame.states:
                state = frame.states[obj_id]    # omega nan: unknown (real bag), v only
                truth = rigid_velocity_at(track.center, np.nan_to_num(state, nan=0.0))
                if np.all(np.isfinite(state[4:6])):
                    err_v.append(float(np.hypot(track.vx - truth[0], track.vy - truth[1])))
                err_w.append(float(track.omega - state[6]))
        matches.append(pairs)
        false_tracks.append(sum(m == -1 for m in matched))
        extra_tracks.append(_extra_tracks(pairs, sequence, frame))
        static_moving.append(moving_here)
        coverage.append(float(inside.any(axis=0).mean()) if len(frame.points) else 1.0)
    result = identity_metrics(sequence, matches)
    result.update({
        'frames': len(sequence.frames), 'v_rmse': _rmse(err_v), 'omega_rmse': _rmse(err_w),
        'v_samples': len(err_v), 'static_median': _percentile(static_speed, 50),
        'static_p90': _percentile(static_speed, 90),
        'static_moving_share': float(np.mean(np.asarray(static_speed) > MOVING_MPS))
        if static_speed else float('nan'),
        'static_moving_per_frame': float(np.mean(static_moving)) if static_moving else 0.0,
        'static_samples': len(static_speed),
        'false_per_frame': float(np.mean(false_tracks)) if false_tracks else 0.0,
        'extra_per_frame': float(np.mean(extra_tracks)) if extra_tracks else 0.0,
        'coverage': float(np.mean(coverage)) if coverage else float('nan'),
        'ms_median': _percentile(ms, 50), 'ms_p95': _percentile(ms, 95),
        'raw': {'err_v': err_v, 'err_w': err_w, 'static_speed': static_speed,
                'static_moving': static_moving, 'false_tracks': false_tracks,
                'extra_tracks': extra_tracks,
                'coverage': coverage, 'ms': list(map(float, ms))}})
    return result


def pool(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Return the metrics of several sequences pooled (samples joined, counts summed)."""
    raw: dict[str, list[float]] = defaultdict(list)
    counts: dict[str, float] = defaultdict(float)
    for result in results:
        for key, values in result['raw'].items():
            raw[key].extend(values)
        for key, value in result['counts'].items():
            counts[key] += value
    speed = np.asarray(raw['static_speed'], dtype=float)
    return {**identity_from_counts(counts), 'sequences': len(results),
            'frames': sum(r['frames'] for r in results), 'v_rmse': _rmse(raw['err_v']),
            'omega_rmse': _rmse(raw['err_w']), 'v_samples': len(raw['err_v']),
            'static_median': _percentile(raw['static_speed'], 50),
            'static_p90': _percentile(raw['static_speed'], 90),
            'static_moving_share': float(np.mean(speed > MOVING_MPS)) if speed.size
            else float('nan'),
            'static_moving_per_frame': float(np.mean(raw['static_moving'])),
            'false_per_frame': float(np.mean(raw['false_tracks'])),
            'extra_per_frame': float(np.mean(raw['extra_tracks'])),
            'coverage': float(np.mean(raw['coverage'])),
            'ms_median': _percentile(raw['ms'], 50), 'ms_p95': _percentile(raw['ms'], 95)}
