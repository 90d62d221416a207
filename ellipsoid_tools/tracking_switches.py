"""
Classify every id switch of ``bench tracking``'s sim lidar sequences by its cause.

A switch (``tracking_metrics.new_id_switches``) is a new track id on a true object after its
first seen frame, beyond the one id owed to each of its ellipse parts.
Each one is put in one class, from the tracker's state at that frame:

- ``late-first``: the object had no id before (seen, but no ellipse covered it yet);
- ``id-from-other``: the new id was an existing track last matched to another object (or to
  nothing: a false or unlabelled track);
- ``extra-piece>parts`` / ``extra-piece<=parts``: an old id is still on the object in this
  frame, so the new track is one more piece of it, beyond or within its ellipse-part count
  (``+coast`` when one of the object's former tracks was coasting then);
- ``gate``: the object's last track was alive but coasting (not matched this frame);
- ``old-on-other``: that track was matched this frame, to another object;
- ``old-dropped``: that track had been dropped (unseen longer than the coast time).

Run: ``python -m ellipsoid_tools.tracking_switches [--config YAML] [--rates 20 5] map-2 3 ...``
(a number is a random-suite seed); prints one line per switch with ``-v`` and the counts.
"""
from __future__ import annotations

import argparse
from collections import Counter, defaultdict
from typing import Any

from ellipsoid_perception.config import PerceptionConfig
from ellipsoid_tools import tracking_bench as tb
from ellipsoid_tools.tracking_metrics import match_tracks, new_id_switches, seen_frames
from ellipsoid_tools.tracking_sources import drive_reference, lidar_sequence, Sequence
import numpy as np
from sim_world.scenario import load_scenario


def run_with_states(method: str, sequence: Sequence) -> tuple[list, list[dict[int, dict]]]:
    """Return the outputs and, per frame, each live track's state (id -> seen, missed, xy)."""
    perception = tb.make_tracker(method)
    tracker = perception._tracker       # noqa: SLF001 (a diagnostic reads the tracker's state)
    outputs, states = [], []
    for frame in sequence.frames:
        outputs.append(list(perception.update(frame.points, frame.stamp,
                                              sensor_origin=frame.origin)))
        states.append({t.id: {'seen': t.seen_now, 'missed': t.missed, 'age': t.age,
                              'xy': np.array(t.kf.x[:2], dtype=float)}
                       for t in tracker._tracks})   # noqa: SLF001
    return outputs, states


def _matches(sequence: Sequence, outputs: list) -> list[dict[int, Any]]:
    """Return per frame: track id -> matched object (-1 false, None unlabelled)."""
    out = []
    for frame, tracks in zip(sequence.frames, outputs):
        matched, _ = match_tracks(tracks, frame.points, frame.owner)
        out.append({t.id: m for t, m in zip(tracks, matched)})
    return out


def _last_object(per_frame: list[dict[int, Any]], track_id: int, before: int) -> Any:
    for index in range(before - 1, -1, -1):
        if track_id in per_frame[index]:
            return per_frame[index][track_id]
    return 'never'


def _cause(ids: set[int], known: set[int], last_ids: set[int], new: int, obj_id: int,
           index: int, parts: int, per_frame: list, states: list) -> str:
    """Return the class of one switch (see the module docstring)."""
    if not known:
        return 'late-first'
    before = _last_object(per_frame, new, index)
    if before != 'never' and before != obj_id:
        return 'id-from-other'
    if ids & known:
        coasting = any(k in states[index] and not states[index][k]['seen']
                       for k in known - ids)
        return ('extra-piece>parts' if len(ids) > parts else 'extra-piece<=parts') + \
            ('+coast' if coasting else '')
    old = max(last_ids, key=lambda k: states[index - 1].get(k, {'age': 0})['age'])
    if old not in states[index]:
        return 'old-dropped'
    if not states[index][old]['seen']:
        return 'gate'
    return 'old-on-other'


def switch_events(sequence: Sequence, outputs: list, states: list) -> list[dict[str, Any]]:
    """Return one record (frame, object, new id, cause) per switch of ``outputs``."""
    per_frame = _matches(sequence, outputs)
    events = []
    for obj_id, frames in seen_frames(sequence).items():
        known: set[int] = set()
        last_ids: set[int] = set()
        for rank, index in enumerate(frames):
            ids = {t for t, m in per_frame[index].items() if m == obj_id}
            fresh = sorted(ids - known) if rank > 0 else []
            parts = sequence.objects[obj_id].parts
            owed = len(fresh) - new_id_switches(len(fresh), len(known), parts)
            for new in fresh[owed:]:        # a part's first id is owed, no switch
                events.append({'frame': index, 'object': obj_id, 'new': new,
                               'old': sorted(last_ids),
                               'cause': _cause(ids, known, last_ids, new, obj_id, index,
                                               parts, per_frame, states)})
            known |= ids
            last_ids = ids or last_ids
    return events


def main(argv: list[str] | None = None) -> int:
    """Print the switch classes of the named scenarios (maps or random seeds)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('scenarios', nargs='+', help='map names or random-suite seeds')
    parser.add_argument('--config', default='ours-lidar', help='method or perception YAML')
    parser.add_argument('--rates', nargs='*', type=float, default=[20.0, 5.0])
    parser.add_argument('-v', '--verbose', action='store_true', help='one line per switch')
    args = parser.parse_args(argv)
    totals: dict[float, Counter] = defaultdict(Counter)
    for name in args.scenarios:
        seed = int(name) if name.isdigit() else 0
        scenario = tb.suite_scenario(seed) if name.isdigit() else load_scenario(name)
        path, _ = drive_reference(scenario, PerceptionConfig.from_yaml(tb.CONFIGS['ours']))
        for rate in args.rates:
            sequence = lidar_sequence(scenario, path, rate, seed=seed)
            events = switch_events(sequence, *run_with_states(args.config, sequence))
            counts = Counter(e['cause'] for e in events)
            totals[rate].update(counts)
            print(f'{name} {rate:g} Hz: {len(events)} switches {dict(counts)}', flush=True)
            for event in events if args.verbose else ():
                print('   ', event)
    for rate, counts in totals.items():
        print(f'total {rate:g} Hz: {sum(counts.values())} {dict(counts.most_common())}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
