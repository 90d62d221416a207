"""The planner's input checks (ellipsoid_planner/input_guard.py): pure, no rclpy, no IPOPT."""
import math
import time

from ellipsoid_common.track import Track, TRACK_FIELDS, track_to_row
from ellipsoid_planner.config import PlannerNodeConfig
from ellipsoid_planner.input_guard import (classify_rows, COUNTERS, InputGuard, LOG_PERIOD,
                                           Throttle)
import numpy as np
from numpy.testing import assert_allclose
import pytest

FIELDS = list(TRACK_FIELDS)
AHEAD = Track(id=7, stamp=1.0, cx=2.0, cy=0.0, r1=0.5, r2=0.5, theta=0.0, vx=-1.0)
BESIDE = Track(id=8, stamp=1.0, cx=0.0, cy=3.0, r1=0.2, r2=0.4, theta=0.5)


class FakeClock:
    """A steady clock the test moves by hand [s]."""

    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def table(*tracks, **column_values) -> np.ndarray:
    """Return the rows of ``tracks``; ``column_values`` overwrite a column of row 0."""
    rows = np.array([track_to_row(t) for t in tracks], dtype=float)
    for name, value in column_values.items():
        rows[0, FIELDS.index(name)] = value
    return rows


@pytest.fixture
def guard():
    """Return a guard with the default rules on a fake clock (and the clock)."""
    clock = FakeClock()
    return InputGuard(PlannerNodeConfig(), clock), clock


@pytest.mark.parametrize('name,value', [
    ('cx', math.nan), ('cy', math.inf), ('r1', math.nan), ('r2', math.inf), ('r1', 0.0),
    ('r2', -0.5), ('theta', math.nan), ('stamp', math.nan), ('id', math.nan)])
def test_one_unusable_shape_refuses_the_whole_message(guard, name, value):
    guard, _ = guard
    verdict = guard.ellipses(FIELDS, table(AHEAD, BESIDE, **{name: value}), np.zeros(2))
    assert verdict.value is None                      # the last good message ages out
    assert guard.counters['rejected_ellipse_messages'] == 1
    assert guard.counters['rows_unusable_shape'] == 1
    assert len(verdict.logs) == 1 and verdict.logs[0].warn
    assert f'{name} = ' in verdict.logs[0].text and 'row 0' in verdict.logs[0].text


def test_every_unusable_row_is_counted():
    rows = table(AHEAD, BESIDE, AHEAD, r1=-1.0)
    rows[2, FIELDS.index('theta')] = math.nan
    result = classify_rows(FIELDS, rows, np.zeros(2), 100, 0.5)
    assert result.tracks is None and result.unusable_shape == 2 and result.n_rows == 3


@pytest.mark.parametrize('name', ['vx', 'vy', 'omega'])
def test_unusable_velocity_keeps_the_row_static_and_grown(guard, name):
    guard, _ = guard
    verdict = guard.ellipses(FIELDS, table(AHEAD, BESIDE, **{name: math.nan}), np.zeros(2))
    ahead, beside = verdict.value                     # nothing vanished
    assert (ahead.vx, ahead.vy, ahead.omega) == (0.0, 0.0, 0.0)
    assert_allclose([ahead.r1, ahead.r2], [1.0, 1.0])   # 0.5 + unknown_velocity_margin
    assert (ahead.id, ahead.cx, ahead.cy) == (7, 2.0, 0.0)
    assert beside == BESIDE                           # the good row is untouched
    assert guard.counters['rows_unusable_velocity'] == 1
    assert guard.counters['rejected_ellipse_messages'] == 0
    (line,) = verdict.logs
    assert 'non-finite velocity' in line.text and f'{name} = nan' in line.text


def test_the_margin_comes_from_the_rules():
    guard = InputGuard(PlannerNodeConfig(unknown_velocity_margin=1.25))
    (ahead,) = guard.ellipses(FIELDS, table(AHEAD, vx=math.inf), np.zeros(2)).value
    assert_allclose([ahead.r1, ahead.r2], [1.75, 1.75])


def test_non_finite_optional_columns_take_their_defaults(guard):
    guard, _ = guard
    (track,) = guard.ellipses(FIELDS, table(AHEAD, age=math.nan, var_vx=math.inf),
                              np.zeros(2)).value
    assert (track.age, track.var_vx, track.vx) == (1, 0.0, -1.0)


def test_good_rows_pass_unchanged_in_message_order(guard):
    guard, _ = guard
    verdict = guard.ellipses(FIELDS, table(BESIDE, AHEAD), np.zeros(2))
    assert verdict.value == (BESIDE, AHEAD) and verdict.logs == ()
    assert not guard.refused_any
    assert guard.ellipses(FIELDS, np.zeros((0, len(FIELDS))), np.zeros(2)).value == ()


def many_ellipses(n: int, seed: int = 0) -> np.ndarray:
    """Return ``n`` random ellipse rows within 50 m of the origin."""
    rng = np.random.default_rng(seed)
    rows = np.zeros((n, len(FIELDS)))
    rows[:, FIELDS.index('id')] = np.arange(n)
    rows[:, FIELDS.index('stamp')] = 1.0
    rows[:, [FIELDS.index('cx'), FIELDS.index('cy')]] = rng.uniform(-50.0, 50.0, (n, 2))
    rows[:, FIELDS.index('r1')] = 0.2
    rows[:, FIELDS.index('r2')] = rng.uniform(0.2, 1.0, n)
    rows[:, FIELDS.index('age')] = 1
    return rows


def test_ten_thousand_ellipses_keep_the_nearest_within_a_bounded_time():
    guard = InputGuard(PlannerNodeConfig())                  # max_input_ellipses = 100
    rows = many_ellipses(10_000)
    position = np.array([10.0, -5.0])
    start = time.perf_counter()
    verdict = guard.ellipses(FIELDS, rows, position)
    elapsed_ms = 1e3 * (time.perf_counter() - start)
    assert len(verdict.value) == 100
    assert guard.counters['ellipses_capped'] == 9_900
    reach = (np.hypot(rows[:, 2] - position[0], rows[:, 3] - position[1]) - rows[:, 5])
    nearest = set(np.argsort(reach)[:100].tolist())
    assert {t.id for t in verdict.value} == nearest
    ids = [t.id for t in verdict.value]
    assert ids == sorted(ids)                                 # message order kept
    # Building 10 000 Track objects took ~160-280 ms here; the cap keeps it a few ms.
    assert elapsed_ms < 60.0, elapsed_ms


@pytest.mark.parametrize('frame,child,accepted', [
    ('odom', 'base_link', True), ('map', 'base_link', False), ('odom', 'robot_2', False),
    ('', '', False)])
def test_odometry_in_another_frame_is_refused(guard, frame, child, accepted):
    guard, _ = guard
    state = np.array([1.0, 2.0, 0.0, 0.0])
    verdict = guard.odometry(frame, child, state)
    assert (verdict.value is not None) == accepted
    assert guard.counters['rejected_odom_frame'] == (0 if accepted else 1)
    if not accepted:
        assert repr(frame) in verdict.logs[0].text and "'odom' -> 'base_link'" in \
            verdict.logs[0].text


def test_the_expected_frames_come_from_the_rules():
    guard = InputGuard(PlannerNodeConfig(frame_id='world', base_frame='robot_2'))
    assert guard.odometry('world', 'robot_2', np.zeros(4)).value is not None
    assert guard.odometry('odom', 'base_link', np.zeros(4)).value is None
    assert guard.goal('world', np.zeros(2)).value is not None
    assert guard.goal('odom', np.zeros(2)).value is None


@pytest.mark.parametrize('frame', ['map', '', 'base_link'])
def test_a_goal_in_another_frame_is_refused(guard, frame):
    guard, _ = guard
    verdict = guard.goal(frame, np.array([5.0, 0.0]))
    assert verdict.value is None and guard.counters['rejected_goal_frame'] == 1
    assert 'goal frame' in verdict.logs[0].text


def test_non_finite_odometry_and_goals_are_still_refused(guard):
    guard, _ = guard
    assert guard.odometry('odom', 'base_link', np.array([np.nan, 0, 0, 0])).value is None
    assert guard.goal('odom', np.array([np.inf, 0.0])).value is None
    assert (guard.counters['rejected_odom'], guard.counters['rejected_goal']) == (1, 1)


def test_a_refusal_is_logged_at_once_then_throttled(guard):
    guard, clock = guard
    logs = [guard.odometry('map', 'base_link', np.zeros(4)).logs for _ in range(5)]
    assert [len(line) for line in logs] == [1, 0, 0, 0, 0]
    assert '(1 so far)' in logs[0][0].text
    clock.t += LOG_PERIOD
    (again,) = guard.odometry('map', 'base_link', np.zeros(4)).logs
    assert '(6 so far)' in again.text
    # another kind of refusal has its own throttle: its first one is logged at once
    assert len(guard.goal('map', np.zeros(2)).logs) == 1


def test_throttle_lets_one_line_per_period_per_kind():
    clock = FakeClock()
    throttle = Throttle(clock)
    assert throttle.ready('a', 1.0) and not throttle.ready('a', 1.0)
    assert throttle.ready('b', 1.0)
    clock.t += 1.0
    assert throttle.ready('a', 1.0)


def test_layout_errors_count_as_rejected_messages(guard):
    guard, _ = guard
    verdict = guard.layout_error(ValueError('expected 2 layout dims, got 1'))
    assert verdict.value is None and 'layout dims' in verdict.logs[0].text
    assert (guard.counters['bad_ellipses'], guard.counters['rejected_ellipse_messages']) == (1, 1)


def test_periods_count_stale_ellipses_and_keep_the_last_decision(guard):
    guard, _ = guard
    assert guard.period('stale_ellipses', 'stale', True, 2.0)[0].text == 'stale'
    assert guard.period('stale_ellipses', 'stale', True, 2.0) == ()     # throttled
    guard.period('ok', '', False, 5.0)
    values = guard.diagnostics()
    assert values['stale_ellipses'] == 2 and values['decision'] == 'ok'
    assert set(COUNTERS) | {'decision'} == set(values)
    for key in ('stale_ellipses', 'rejected_ellipse_messages', 'rows_unusable_shape',
                'rows_unusable_velocity', 'ellipses_capped', 'rejected_odom_frame',
                'rejected_goal_frame', 'decision'):
        assert key in values


def test_shrunk_bridged_ellipses_are_counted_and_logged_once_per_period(guard):
    guard, clock = guard
    assert guard.bridged(0) == ()
    first = guard.bridged(2)
    assert len(first) == 1 and 'shrunk' in first[0].text and first[0].warn
    assert guard.bridged(1) == ()            # throttled, but still counted
    assert guard.diagnostics()['bridged_ellipses'] == 3 and guard.refused_any
    clock.t += LOG_PERIOD + 0.1
    assert len(guard.bridged(1)) == 1
