"""
The planner's input checks: what of an odometry, goal or ellipse message it may use, and why not.

``planner_node`` hands every message here before storing it (issue 12); nothing here knows ROS,
so the rules are tested without it. The rules:

- **frames** (no tf here): odometry must be ``frame_id -> base_frame`` and a goal or a path
  in ``frame_id``; anything else is refused and counted (``rejected_odom_frame``,
  ``rejected_goal_frame``, ``rejected_path_frame``). Without accepted odometry the
  supervisor's no/stale odometry rule sends zero force.
- **paths**: every point finite (else ``rejected_path``); an empty path is accepted and
  clears the path and the goal (the supervisor brakes, ``no_goal``).
- **ellipse rows, so no obstacle is made to vanish**: a row whose shape is unusable (non-finite
  ``id``, ``stamp``, centre or ``theta``; non-finite, zero or negative radii) makes the WHOLE
  message refused (``rejected_ellipse_messages``, ``rows_unusable_shape`` += its bad rows): the
  last good message then ages out and the supervisor brakes (``stale_ellipses``). A row whose
  velocity (``vx``, ``vy``, ``omega``) is not finite is kept as a static ellipse grown by
  ``unknown_velocity_margin`` on both semi-axes (``rows_unusable_velocity``).
- **bounded cost**: the rows are checked with numpy on the whole table, and only the
  ``max_input_ellipses`` nearest to the vehicle (centre distance minus major semi-axis, a lower
  bound of the surface distance) become :class:`Track` objects; the others are counted
  (``ellipses_capped``, rows left out).

Every refusal is logged at once with its reason and then at most every ``LOG_PERIOD`` seconds
per kind (:class:`Throttle`), with the count so far.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
import math
import time
from typing import Callable, Sequence

from ellipsoid_common.track import (REQUIRED_TRACK_FIELDS, Track, TRACK_FIELDS,
                                    track_from_columns)
from ellipsoid_planner.config import PlannerNodeConfig
import numpy as np

SHAPE_FIELDS = ('id', 'stamp', 'cx', 'cy', 'r1', 'r2', 'theta')   # needed to place a row
VELOCITY_FIELDS = ('vx', 'vy', 'omega')
# The planner's /diagnostics counters (cumulative), in the order they are published.
COUNTERS = ('stale_ellipses', 'rejected_ellipse_messages', 'rows_unusable_shape',
            'rows_unusable_velocity', 'ellipses_capped', 'rejected_odom_frame',
            'rejected_goal_frame', 'rejected_odom', 'rejected_goal', 'bad_ellipses',
            'rejected_path_frame', 'rejected_path', 'stale_path', 'bridged_ellipses',
            'solver_failed_following_plan', 'solver_failed_brake')
# decisions counted once per control period
COUNTED_DECISIONS = ('stale_ellipses', 'stale_path', 'solver_failed_following_plan',
                     'solver_failed_brake')
LOG_PERIOD = 2.0   # [s] between repeats of one kind of refusal in the log
PATH_LOG_PERIOD = 10.0   # [s] between 'new path' lines (a global planner replans at ~1 Hz)


@dataclass(frozen=True)
class LogLine:
    """One line for the node's logger (``warn``: warning, else info)."""

    text: str
    warn: bool = True


@dataclass(frozen=True)
class Verdict:
    """What to store of one message (``None``: refused) and what to log about it."""

    value: object | None
    logs: tuple[LogLine, ...] = ()


@dataclass(frozen=True)
class EllipseRows:
    """The classification of one ellipse table (see the module docstring)."""

    tracks: tuple[Track, ...] | None   # None: the message is refused
    n_rows: int
    unusable_shape: int = 0
    unusable_velocity: int = 0
    capped: int = 0                    # rows left out by max_input_ellipses
    shape_reason: str = ''             # the first unusable row and why
    velocity_reason: str = ''


def _first_bad(rows: np.ndarray, names: Sequence[str], bad: np.ndarray) -> str:
    """Return ``'row k: name = value, ...'`` for the first row of ``bad`` (its odd values)."""
    k = int(np.flatnonzero(bad)[0])
    odd = [f'{name} = {value!r}' for name, value in zip(names, rows[k].tolist())
           if not math.isfinite(value) or (name in ('r1', 'r2') and value <= 0.0)]
    return f'row {k}: ' + ', '.join(odd)


def tracks_from_rows(fields: Sequence[str], rows: np.ndarray) -> list[Track]:
    """
    Build tracks from table rows whose required columns are finite.

    An optional column (variances, age) that is not finite takes the dataclass default: the
    planner does not use them, and ``int(nan)`` would raise.
    """
    index = [(name, i) for i, name in enumerate(fields) if name in TRACK_FIELDS]
    tracks = []
    for row in rows.tolist():
        tracks.append(track_from_columns({
            name: row[i] for name, i in index
            if name in REQUIRED_TRACK_FIELDS or math.isfinite(row[i])}))
    return tracks


def classify_rows(fields: Sequence[str], rows: np.ndarray, position: np.ndarray,
                  max_rows: int, velocity_margin: float) -> EllipseRows:
    """
    Check an ``/ellipses`` table and return the tracks the planner may use (module docstring).

    :param fields: the column names (every one of ``REQUIRED_TRACK_FIELDS`` present).
    :param rows: (n, len(fields)) values.
    :param position: the vehicle position (2,) [m] the nearest rows are kept for.
    :param max_rows: how many rows become tracks at most.
    :param velocity_margin: growth of an ellipse with a non-finite velocity [m].
    """
    column = {name: i for i, name in enumerate(fields)}
    shape = rows[:, [column[name] for name in SHAPE_FIELDS]]
    bad_shape = (~np.all(np.isfinite(shape), axis=1) | ~(shape[:, 4] > 0.0)
                 | ~(shape[:, 5] > 0.0))
    if bad_shape.any():
        return EllipseRows(None, len(rows), unusable_shape=int(bad_shape.sum()),
                           shape_reason=_first_bad(shape, SHAPE_FIELDS, bad_shape))
    velocity_columns = [column[name] for name in VELOCITY_FIELDS]
    bad_velocity = ~np.all(np.isfinite(rows[:, velocity_columns]), axis=1)
    velocity_reason = ''
    if bad_velocity.any():
        velocity_reason = _first_bad(rows[:, velocity_columns], VELOCITY_FIELDS, bad_velocity)
        rows = rows.copy()
        rows[np.ix_(bad_velocity, velocity_columns)] = 0.0
        rows[np.ix_(bad_velocity, [column['r1'], column['r2']])] += velocity_margin
    capped = max(len(rows) - max_rows, 0)
    if capped:
        reach = (np.hypot(rows[:, column['cx']] - position[0], rows[:, column['cy']] - position[1])
                 - rows[:, column['r2']])
        keep = np.sort(np.argsort(reach, kind='stable')[:max_rows])   # message order kept
        rows = rows[keep]
    return EllipseRows(tuple(tracks_from_rows(fields, rows)), len(rows) + capped,
                       unusable_velocity=int(bad_velocity.sum()), capped=capped,
                       velocity_reason=velocity_reason)


def odometry_frame_problem(frame_id: str, child_frame_id: str, rules: PlannerNodeConfig) -> str:
    """Return why odometry in ``frame_id -> child_frame_id`` is unusable ('' when it is fine)."""
    if frame_id == rules.frame_id and child_frame_id == rules.base_frame:
        return ''
    return (f'odometry {frame_id!r} -> {child_frame_id!r} is not {rules.frame_id!r} -> '
            f'{rules.base_frame!r} (no tf here)')


def goal_frame_problem(frame_id: str, rules: PlannerNodeConfig) -> str:
    """Return why a goal in ``frame_id`` is unusable ('' when it is in the fixed frame)."""
    if frame_id == rules.frame_id:
        return ''
    return f'goal frame {frame_id!r} is not {rules.frame_id!r} (no tf here)'


def path_frame_problem(frame_id: str, rules: PlannerNodeConfig) -> str:
    """Return why a path in ``frame_id`` is unusable ('' when it is in the fixed frame)."""
    if frame_id == rules.frame_id:
        return ''
    return f'path frame {frame_id!r} is not {rules.frame_id!r} (no tf here)'


class Throttle:
    """
    Say whether a line of some kind may be logged now: the first at once, then one per period.

    :param clock: the steady clock [s] (``time.monotonic``; a fake one in tests).
    """

    def __init__(self, clock: Callable[[], float] = time.monotonic):
        self._clock = clock
        self._next: dict[str, float] = {}    # kind -> time it may be logged again [s]

    def ready(self, kind: str, period: float) -> bool:
        """Tell whether a line of ``kind`` may be logged now (and if so, start its period)."""
        now = self._clock()
        if now < self._next.get(kind, -math.inf):
            return False
        self._next[kind] = now + period
        return True


class InputGuard:
    """
    The planner's input checks with their counters and throttled log lines.

    :param rules: the node config (frames, ``max_input_ellipses``, ``unknown_velocity_margin``);
        the node replaces ``rules`` when its parameters change.
    :param clock: the steady clock of the log throttle [s].
    """

    def __init__(self, rules: PlannerNodeConfig, clock: Callable[[], float] = time.monotonic):
        self.rules = rules
        self.counters: Counter[str] = Counter()
        self.decision = ''                   # the last control period's decision reason
        self._throttle = Throttle(clock)

    def _refuse(self, counter: str, text: str, amount: int = 1, kind: str = ''
                ) -> tuple[LogLine, ...]:
        """Count a refusal; return its log line when the throttle of its kind lets it through."""
        self.counters[counter] += amount
        if not self._throttle.ready(kind or counter, LOG_PERIOD):
            return ()
        return (LogLine(f'{text} ({self.counters[counter]} so far)'),)

    def odometry(self, frame_id: str, child_frame_id: str, state: np.ndarray) -> Verdict:
        """Return the state to store, or ``None`` for odometry in a wrong frame or not finite."""
        problem = odometry_frame_problem(frame_id, child_frame_id, self.rules)
        if problem:
            return Verdict(None, self._refuse('rejected_odom_frame', f'rejected {problem}'))
        if not np.all(np.isfinite(state)):
            return Verdict(None, self._refuse('rejected_odom', 'rejected non-finite odometry'))
        return Verdict(state)

    def goal(self, frame_id: str, goal: np.ndarray) -> Verdict:
        """Return the goal to store, or ``None`` for a goal in a wrong frame or not finite."""
        problem = goal_frame_problem(frame_id, self.rules)
        if problem:
            return Verdict(None, self._refuse('rejected_goal_frame', f'rejected {problem}'))
        if not np.all(np.isfinite(goal)):
            return Verdict(None, self._refuse('rejected_goal', 'rejected non-finite goal'))
        return Verdict(goal, (LogLine(f'new goal ({goal[0]:.2f}, {goal[1]:.2f})', False),))

    def path(self, frame_id: str, points: np.ndarray) -> Verdict:
        """
        Return the points (n, 2) to store, or ``None`` for a path in a wrong frame or not finite.

        An empty path is returned as it is: storing it clears the path and the goal.
        """
        problem = path_frame_problem(frame_id, self.rules)
        if problem:
            return Verdict(None, self._refuse('rejected_path_frame', f'rejected {problem}'))
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        if not np.all(np.isfinite(points)):
            bad = int(np.sum(~np.all(np.isfinite(points), axis=1)))
            return Verdict(None, self._refuse(
                'rejected_path', f'rejected path: {bad} of {len(points)} poses not finite'))
        if len(points) == 0:
            return Verdict(points, (LogLine('empty path: path and goal cleared, braking'),))
        if not self._throttle.ready('new_path', PATH_LOG_PERIOD):
            return Verdict(points)
        end = points[-1]
        return Verdict(points, (LogLine(f'new path: {len(points)} poses to ({end[0]:.2f}, '
                                        f'{end[1]:.2f})', False),))

    def layout_error(self, error: Exception) -> Verdict:
        """Refuse an ellipse message whose table layout is wrong (``TableFormatError``)."""
        self.counters['bad_ellipses'] += 1
        return Verdict(None, self._refuse('rejected_ellipse_messages',
                                          f'rejected ellipse message: {error}',
                                          kind='bad_ellipses'))

    def ellipses(self, fields: Sequence[str], rows: np.ndarray, position: np.ndarray
                 ) -> Verdict:
        """Return the tracks to store of an ellipse table, or ``None`` to refuse it."""
        rules = self.rules
        result = classify_rows(fields, rows, position, rules.max_input_ellipses,
                               rules.unknown_velocity_margin)
        if result.tracks is None:
            self.counters['rows_unusable_shape'] += result.unusable_shape
            return Verdict(None, self._refuse(
                'rejected_ellipse_messages', f'refused ellipse message: {result.unusable_shape}'
                f' of {result.n_rows} rows with an unusable shape ({result.shape_reason}); the '
                f'last good message ages out ({rules.ellipses_timeout} s)'))
        logs: tuple[LogLine, ...] = ()
        if result.unusable_velocity:
            logs += self._refuse(
                'rows_unusable_velocity', f'{result.unusable_velocity} ellipse row(s) with a '
                f'non-finite velocity ({result.velocity_reason}) kept as static, grown by '
                f'{rules.unknown_velocity_margin} m', result.unusable_velocity)
        if result.capped:
            logs += self._refuse(
                'ellipses_capped', f'ellipse message with {result.n_rows} rows: the '
                f'{rules.max_input_ellipses} nearest used (max_input_ellipses), rows left out',
                result.capped)
        return Verdict(result.tracks, logs)

    def bridged(self, count: int) -> tuple[LogLine, ...]:
        """
        Count the ellipses the supervisor shrank this period; return the log line when due.

        An ellipse holding the vehicle centre ``bridged_ellipse_depth`` deep bridged free space
        or covers its obstacle loosely (the vehicle cannot be inside an obstacle); it is shrunk
        to the vehicle, never dropped, and that is counted on ``/diagnostics`` and logged
        (throttled).
        """
        if count <= 0:
            return ()
        return self._refuse(
            'bridged_ellipses', f'{count} ellipse(s) shrunk to the vehicle this period: its '
            f'centre lay >= {self.rules.bridged_ellipse_depth} m inside (free space bridged '
            'or a loose fit; bridged_ellipse_depth)', count)

    def period(self, reason: str, message: str, warn: bool, throttle_s: float
               ) -> tuple[LogLine, ...]:
        """Record one control period's decision; return its log line when it is due."""
        self.decision = reason
        if reason in COUNTED_DECISIONS:
            self.counters[reason] += 1
        if not message or not self._throttle.ready(f'decision:{reason}', throttle_s):
            return ()
        return (LogLine(message, warn),)

    @property
    def refused_any(self) -> bool:
        """Tell whether any input was refused or braked on so far (a diagnostics warning)."""
        return any(self.counters[name] for name in COUNTERS)

    def diagnostics(self) -> dict[str, object]:
        """Return the counters and the last decision for ``/diagnostics``."""
        return {**{name: self.counters[name] for name in COUNTERS}, 'decision': self.decision}
