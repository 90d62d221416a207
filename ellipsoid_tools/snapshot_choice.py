"""
Which instants of a run a figure shows: the frames where something happens, and why.

Evenly spaced snapshots mostly show nothing; a person looking at a run wants the moments that
tell its story. :func:`choose_snapshots` picks, from every frame of a run (its tracks and the
robot position), the frame of the **minimum clearance** (robot disc to the true outlines when
the bag has them, else to the tracked ellipses), the frame where the most **new track ids
appear** (a lost or fragmented track), the frame of the **fastest track** and the frame of the
**largest velocity jump** of one id between two consecutive frames (phantom motion; both from
a track's fifth frame on and from 0.3 m/s, below which it is filter noise); frames
that coincide share one panel with both reasons. Free panels go to the start, the end and
then evenly spaced frames. Data only (no matplotlib): the replay and the demo figures and the
tests use the same choice.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Callable, Iterator, Sequence

from ellipsoid_common.track import Track
import numpy as np
from sim_world.geometry import disc_clearance

ELLIPSE_VERTICES = 72        # polygon of an ellipse for the clearance (5 deg steps)
# A track's first velocities are its filter converging from rest: speeds and jumps count
# once the id has been seen this many frames (the velocity errors of replay and bench
# tracking also start at a track's 5th frame).
SETTLE_FRAMES = 5
# [m/s] a slower track or a smaller velocity change of one id between two frames is filter
# noise, not an event (bench tracking's "moving" threshold, tracking_metrics.MOVING_MPS)
EVENT_MPS = 0.3
DEFAULT_PANELS = 4


@dataclass
class FrameFacts:
    """What the choice needs of one frame."""

    t: float                                   # [s]
    tracks: list[Track]
    robot_xy: np.ndarray | None = None         # (2,) [m] robot centre, None when unknown
    outlines: list[np.ndarray] = field(default_factory=list)   # true shapes [m], if known


@dataclass
class Pick:
    """One chosen frame: its index in the run and why it was chosen."""

    index: int
    reasons: list[str]

    @property
    def caption(self) -> str:
        """Return the reasons as one line (the panel's caption)."""
        return '; '.join(self.reasons)


def ellipse_polygon(track: Track, n: int = ELLIPSE_VERTICES) -> np.ndarray:
    """Return the (n, 2) boundary [m] of the track's ellipse (r2 along ``theta``)."""
    phi = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    c, s = math.cos(track.theta), math.sin(track.theta)
    u, v = track.r2 * np.cos(phi), track.r1 * np.sin(phi)
    return np.column_stack([track.cx + c * u - s * v, track.cy + s * u + c * v])


def frame_clearance(frame: FrameFacts, radius: float) -> tuple[float, str]:
    """
    Return the robot disc's gap [m] to the nearest obstacle and which one it is.

    To the true outlines when the frame has them, else to the tracked ellipses (what the
    planner sees; a negative gap there is an ellipse over the robot). ``inf`` without a robot
    position or obstacles.
    """
    if frame.robot_xy is None:
        return math.inf, ''
    if frame.outlines:
        return disc_clearance(frame.robot_xy, radius, frame.outlines), 'the true outlines'
    gaps = [(disc_clearance(frame.robot_xy, radius, [ellipse_polygon(tr)]), tr.id)
            for tr in frame.tracks]
    if not gaps:
        return math.inf, ''
    gap, track_id = min(gaps)
    return gap, f'ellipse {track_id}' + (', over the robot' if gap < 0.0 else '')


def min_clearance_pick(frames: Sequence[FrameFacts], radius: float) -> Pick | None:
    """Return the frame of the smallest robot clearance, None without robot or obstacles."""
    gaps = [frame_clearance(f, radius) for f in frames]
    finite = [k for k, (gap, _) in enumerate(gaps) if math.isfinite(gap)]
    if not finite:
        return None
    k = min(finite, key=lambda i: gaps[i][0])
    return Pick(k, [f'min clearance {gaps[k][0]:.2f} m (to {gaps[k][1]})'])


def new_id_pick(frames: Sequence[FrameFacts]) -> Pick | None:
    """Return the frame after the first where the most ids appear, None when none does."""
    seen = {tr.id for tr in frames[0].tracks} if frames else set()
    best: tuple[int, list[int]] | None = None
    for k in range(1, len(frames)):
        ids = sorted({tr.id for tr in frames[k].tracks} - seen)
        seen.update(ids)
        if ids and (best is None or len(ids) > len(best[1])):
            best = (k, ids)
    if best is None:
        return None
    k, ids = best
    return Pick(k, [f'new id{"s" if len(ids) > 1 else ""} {", ".join(map(str, ids))}'])


def settled_tracks(frames: Sequence[FrameFacts]
                   ) -> Iterator[tuple[int, Track, tuple[float, float, float] | None]]:
    """
    Yield ``(frame index, track, its previous (t, vx, vy) or None)`` of settled tracks.

    A track is settled from its :data:`SETTLE_FRAMES`-th frame on: before that its velocity
    is the filter starting from rest, not something that happens in the world.
    """
    last: dict[int, tuple[float, float, float]] = {}     # id -> t, vx, vy
    seen: dict[int, int] = {}                            # id -> frames so far
    for k, frame in enumerate(frames):
        for tr in frame.tracks:
            seen[tr.id] = seen.get(tr.id, 0) + 1
            if seen[tr.id] >= SETTLE_FRAMES:
                yield k, tr, last.get(tr.id)
            last[tr.id] = (frame.t, tr.vx, tr.vy)


def fastest_pick(frames: Sequence[FrameFacts]) -> Pick | None:
    """Return the frame of the fastest settled track, None when none reaches :data:`EVENT_MPS`."""
    best: tuple[float, int, int] | None = None
    for k, tr, _ in settled_tracks(frames):
        speed = math.hypot(tr.vx, tr.vy)
        if speed >= EVENT_MPS and (best is None or speed > best[0]):
            best = (speed, k, tr.id)
    if best is None:
        return None
    speed, k, track_id = best
    return Pick(k, [f'fastest track: id {track_id} at {speed:.2f} m/s'])


def velocity_jump_pick(frames: Sequence[FrameFacts]) -> Pick | None:
    """
    Return the frame of a settled id's largest velocity change since its previous frame.

    None when no change reaches :data:`EVENT_MPS`.
    """
    best: tuple[float, int, int, float] | None = None    # |dv|, frame, id, dt
    for k, tr, previous in settled_tracks(frames):
        if previous is None:
            continue
        t_prev, vx, vy = previous
        jump = math.hypot(tr.vx - vx, tr.vy - vy)
        if jump >= EVENT_MPS and (best is None or jump > best[0]):
            best = (jump, k, tr.id, frames[k].t - t_prev)
    if best is None:
        return None
    jump, k, track_id, dt = best
    return Pick(k, [f'largest velocity jump: id {track_id}, {jump:.2f} m/s in {dt:.2f} s'])


def _merge(picks: list[Pick]) -> dict[int, Pick]:
    """Return the picks by frame index, the reasons of picks of one frame joined."""
    merged: dict[int, Pick] = {}
    for pick in picks:
        if pick.index in merged:
            merged[pick.index].reasons += pick.reasons
        else:
            merged[pick.index] = Pick(pick.index, list(pick.reasons))
    return merged


def _fill(merged: dict[int, Pick], n_frames: int, n_panels: int) -> None:
    """Give free panels to the start, the end, then to evenly spaced frames."""
    fillers = [(0, 'start'), (n_frames - 1, 'end')]
    fillers += [(int(round(p)), 'evenly spaced')
                for p in np.linspace(0, n_frames - 1, num=n_panels + 2)[1:-1]]
    for index, reason in fillers:
        if len(merged) >= n_panels:
            return
        merged.setdefault(index, Pick(index, [reason]))


def choose_snapshots(frames: Sequence[FrameFacts], radius: float,
                     n_panels: int = DEFAULT_PANELS) -> list[Pick]:
    """Return up to ``n_panels`` picks in time order (see the module docstring)."""
    if not frames or n_panels < 1:
        return []
    finders: list[Callable[[], Pick | None]] = [
        lambda: min_clearance_pick(frames, radius), lambda: new_id_pick(frames),
        lambda: fastest_pick(frames), lambda: velocity_jump_pick(frames)]
    events = [p for p in (find() for find in finders) if p is not None]
    merged = _merge(events)
    while len(merged) > n_panels:      # more distinct events than panels: drop the last kinds
        events.pop()
        merged = _merge(events)
    _fill(merged, len(frames), n_panels)
    return [merged[k] for k in sorted(merged)]
