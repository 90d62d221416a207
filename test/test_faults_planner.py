"""
Fault injection on a real ``planner_node`` process (issue 12).

Degraded input never drives the robot into anything.

One planner process serves the whole file (restarted when a fault killed it); the test plays
robot and perception in lockstep on ``/clock`` (:class:`fault_graph.PlannerLoop`): a 1 kg point
mass integrates ``/cmd_force`` and the TRUE obstacles are discs moving in the test, so the
clearance measured is the robot's, whatever the planner was told. Rows of the issue's table:

- ``/ellipses`` stop while an obstacle moves toward the robot -> brake, resume when they return;
- an ``/ellipses`` row with an unusable shape (NaN, negative, zero radii) or velocity (NaN);
- a goal 1e4 m away (bounded period), 1e9 m away (the node survives);
- 10 000 ellipses per message (bounded period);
- odometry in another frame (``map``, another robot's child frame), and a goal in ``map``;
- a valid list parameter (``q_diag``) set at run time.
"""
from __future__ import annotations

import math

from ellipsoid_common.track import Track, TRACK_FIELDS, track_to_row
from ellipsoid_nav.ellipse_array import encode_table, encode_tracks
from ellipsoid_nav.nav_conversions import state_to_odometry
from fault_graph import (assert_clear, brakes_from, Disc, DT, Peer, perfect_perception,
                         PlannerLoop, seconds_msg, start_graph)
import numpy as np
import pytest
from rclpy.parameter import Parameter

BRAKE_PERIODS = 5        # the brake must be on within this many periods of the deadline


@pytest.fixture(scope='module')
def loop(tmp_path_factory):
    """Yield one lockstep loop round one planner_node process for the whole module."""
    graph = start_graph(tmp_path_factory.mktemp('planner_faults'), use_sim_time=True)
    peer = Peer('planner_fault_peer')
    try:
        planner_loop = PlannerLoop(peer, graph)
        planner_loop.ensure_planner()
        yield planner_loop
    finally:
        graph.stop()
        peer.close()


def ellipses_timeout(loop: PlannerLoop) -> float:
    """Return the planner's freshness limit of ``/ellipses`` [s] (a few frame periods)."""
    value = loop.peer.get_parameter('planner_node', 'ellipses_timeout', loop.watch)
    assert value is not None and 0.0 < value <= 0.5, f'ellipses_timeout = {value!r}'
    return float(value)


# ----------------------------------------------------------------------------- stale ellipses

# Perception dies at 0.6 s; then an obstacle standing beside the robot's line steps onto it
# and stays there, at (6, 0), by 1.5 s: only a robot that stopped is clear of it.
PERCEPTION_DIES_T = 0.6     # [s] of the run
CROSSER = Disc(6.0, 3.0, 0.5, vy=-5.0, start_t=0.9, stop_t=1.5)
GOAL = (12.0, 0.0)


def test_ellipses_stop_while_an_obstacle_approaches_the_robot_brakes(loop):
    """Perception dies: the planner brakes within its timeout, the robot keeps clear."""
    timeout = ellipses_timeout(loop)
    alive = perfect_perception([CROSSER])
    run = loop.run(4.0, [0.0, 0.0, 0.0, 0.0], GOAL, [CROSSER],
                   ellipses=lambda t, stamp: alive(t, stamp) if t < PERCEPTION_DIES_T else None)
    assert_clear(run)
    late = brakes_from(run, PERCEPTION_DIES_T + timeout + BRAKE_PERIODS * DT)
    assert not late, f'not braking after the ellipses stopped: {late[:5]}\n' + run.describe()
    values = loop.counter('stale_ellipses')
    assert values.get('decision') == 'stale_ellipses', values


def test_planning_resumes_when_the_ellipses_return(loop):
    """Perception is back after 1 s of silence: the robot braked, then drives on by itself."""
    timeout = ellipses_timeout(loop)
    back_t = 1.6
    alive = perfect_perception([CROSSER])

    def flaky(t: float, stamp: float):
        return alive(t, stamp) if t < PERCEPTION_DIES_T or t >= back_t else None

    run = loop.run(4.0, [0.0, 0.0, 0.0, 0.0], GOAL, [CROSSER], ellipses=flaky)
    assert_clear(run)
    late = brakes_from(run, PERCEPTION_DIES_T + timeout + BRAKE_PERIODS * DT, back_t)
    assert not late, f'not braking while the ellipses were missing: {late[:5]}\n' + \
        run.describe()
    i_back = run.first_index(back_t)
    progress = run.states[-1][0] - run.states[i_back][0]
    assert progress > 0.5, f'did not drive on after the ellipses returned\n{run.describe()}'
    loop.counter('stale_ellipses')


# ----------------------------------------------------------------------------- unusable rows

STATIC_AHEAD = Disc(4.0, 0.0, 0.5)          # dead ahead of the robot, between it and the goal
ASIDE = Disc(0.0, -5.0, 0.5)                 # a good row elsewhere in the same message
GOOD_ROWS_UNTIL_T = 0.0      # [s] of the run: good rows while the robot is held, then bad
BAD_SHAPES = {'nan_radius': {'r1': math.nan, 'r2': math.nan},
              'negative_radius': {'r1': -0.5, 'r2': -0.5},
              'zero_radius': {'r1': 0.0, 'r2': 0.0}}


@pytest.mark.parametrize('case', sorted(BAD_SHAPES))
def test_row_with_unusable_shape_never_makes_the_obstacle_vanish(loop, case):
    """The row ahead goes bad as the robot sets off: messages refused, the robot stops short."""
    def ellipses(t: float, stamp: float):
        changes = BAD_SHAPES[case] if t >= GOOD_ROWS_UNTIL_T else {}
        return encode_tracks([ASIDE.track(1, t, stamp),
                              STATIC_AHEAD.track(2, t, stamp, **changes)])

    run = loop.run(4.0, [0.0, 0.0, 0.0, 0.0], (8.0, 0.0), [STATIC_AHEAD, ASIDE],
                   ellipses=ellipses)
    assert_clear(run, f'{case}: ')
    loop.counter('rows_unusable_shape')
    loop.counter('rejected_ellipse_messages')


def test_row_with_nan_velocity_is_kept_as_a_static_obstacle(loop):
    """A NaN velocity on the row ahead: the obstacle stays (static, grown); the robot avoids."""
    def ellipses(t: float, stamp: float):
        return encode_tracks([STATIC_AHEAD.track(1, t, stamp, vx=math.nan, vy=math.nan)])

    run = loop.run(5.0, [0.0, 0.0, 0.0, 0.0], (8.0, 0.0), [STATIC_AHEAD],
                   ellipses=ellipses, until=lambda s: s[0] > 6.0)
    assert_clear(run)
    loop.counter('rows_unusable_velocity')


# ----------------------------------------------------------------------------- bounded cost

ON_THE_WAY = Disc(5.0, 0.0, 0.5)     # within 50 m, on the line to a far goal: the guide works
MAX_PERIOD_S = 0.5                   # wall time to answer one period [s] (normal: ~0.02 s)


def test_goal_1e4_m_away_keeps_the_control_period(loop):
    """The guide's grid is bounded by a window: every period is answered in time."""
    run = loop.run(2.0, [0.0, 0.0, 0.0, 0.0], (1e4, 0.0), [ON_THE_WAY],
                   give_up_latency_s=MAX_PERIOD_S)
    slowest = max(run.latencies)
    assert slowest < MAX_PERIOD_S, f'a period took {slowest:.2f} s\n' + run.describe()
    assert_clear(run)
    assert run.states[-1][0] > 0.3, 'no progress toward the goal\n' + run.describe()


def test_goal_1e9_m_away_does_not_kill_the_planner(loop):
    """A goal a million kilometres away: the node survives and answers every period."""
    run = loop.run(1.0, [0.0, 0.0, 0.0, 0.0], (1e9, 0.0), [ON_THE_WAY],
                   give_up_latency_s=MAX_PERIOD_S)
    assert loop.planner.running
    assert np.all(np.isfinite(run.forces)), run.describe()
    assert max(run.latencies) < MAX_PERIOD_S, run.describe()
    assert_clear(run)


def many_ellipses(n: int, near: Disc) -> callable:
    """Return an ``/ellipses`` source of ``near`` plus ``n`` small far ellipses (20-45 m)."""
    rng = np.random.default_rng(12)
    radius, angle = rng.uniform(20.0, 45.0, n), rng.uniform(0.0, 2.0 * math.pi, n)
    rows = np.zeros((n + 1, len(TRACK_FIELDS)))
    rows[0] = track_to_row(near.track(1, 0.0, 0.0))
    far = [Track(id=i + 2, stamp=0.0, cx=float(radius[i] * math.cos(angle[i])),
                 cy=float(radius[i] * math.sin(angle[i])), r1=0.1, r2=0.1, theta=0.0)
           for i in range(n)]
    rows[1:] = [track_to_row(t) for t in far]
    stamp_column = TRACK_FIELDS.index('stamp')

    def ellipses(t: float, stamp: float):
        rows[:, stamp_column] = stamp
        return encode_table('ellipses', TRACK_FIELDS, rows)
    return ellipses


def test_10000_ellipses_per_message_keep_the_control_period(loop):
    """10 000 rows at 20 Hz: capped nearest first, every period answered in time."""
    run = loop.run(1.5, [0.0, 0.0, 0.0, 0.0], (8.0, 0.0), [STATIC_AHEAD],
                   ellipses=many_ellipses(10000, STATIC_AHEAD), give_up_latency_s=MAX_PERIOD_S)
    slowest, median = max(run.latencies), float(np.median(run.latencies))
    assert median < 0.15 and slowest < MAX_PERIOD_S, \
        f'periods took {median * 1e3:.0f} ms (median), {slowest * 1e3:.0f} ms (max)\n' + \
        run.describe()
    assert_clear(run)
    loop.counter('ellipses_capped')


# ----------------------------------------------------------------------------- frames

# The robot truly drives along y = 0 into WALL; the wrong-frame odometry says it is 2 m to the
# left, on a free line to the goal (8, 2).
WALL = Disc(3.5, 0.0, 0.5)
FRAME_FAULTS = {'odom_in_map': ('map', 'base_link'),
                'odom_of_another_robot': ('odom', 'robot2/base_link')}


@pytest.mark.parametrize('case', sorted(FRAME_FAULTS))
def test_odometry_in_the_wrong_frame_is_rejected(loop, case):
    """Odometry in another frame is refused and counted: the robot never drives on it."""
    frame, child = FRAME_FAULTS[case]

    def odometry(t: float, stamp: float, state: np.ndarray):
        shifted = state + np.array([0.0, 2.0, 0.0, 0.0])
        return state_to_odometry(shifted, seconds_msg(stamp), frame, child)

    # Held longer than odom_timeout: what the planner had of the previous test is gone.
    run = loop.run(3.0, [0.0, 0.0, 0.0, 0.0], (8.0, 2.0), [WALL], odometry=odometry,
                   hold_s=0.75)
    assert_clear(run, f'{case}: ')
    loop.counter('rejected_odom_frame')


def test_goal_in_the_wrong_frame_is_rejected(loop):
    """A goal in ``map`` is refused and counted: the robot does not set off toward it."""
    at_rest = [0.0, 0.0, 0.0, 0.0]
    loop.run(0.0, at_rest, (0.0, 0.0), [ASIDE])      # first a valid goal: where it stands
    run = loop.run(2.0, at_rest, (6.0, 0.0), [ASIDE], goal_frame='map')
    moved = float(np.hypot(*(run.states[-1][0:2])))
    assert moved < 0.1, f'drove {moved:.2f} m toward a goal in map\n' + run.describe()
    loop.counter('rejected_goal_frame')


# ----------------------------------------------------------------------------- parameters

def test_list_parameter_set_at_run_time(loop):
    """``q_diag [2, 2, 1, 1]`` over set_parameters is accepted; bad lists are refused."""
    peer, watch = loop.peer, loop.watch
    try:
        good = peer.set_parameters('planner_node', [
            Parameter('q_diag', Parameter.Type.DOUBLE_ARRAY, [2.0, 2.0, 1.0, 1.0])], watch)[0]
        assert good.successful, good.reason
        assert list(peer.get_parameter('planner_node', 'q_diag', watch)) == [2.0, 2.0, 1.0, 1.0]
        for bad in ([1.0, math.nan, 1.0, 1.0], [1.0, 1.0], [1.0, -1.0, 1.0, 1.0]):
            result = peer.set_parameters('planner_node', [
                Parameter('q_diag', Parameter.Type.DOUBLE_ARRAY, bad)], watch)[0]
            assert not result.successful and 'q_diag' in result.reason, (bad, result.reason)
        assert list(peer.get_parameter('planner_node', 'q_diag', watch)) == [2.0, 2.0, 1.0, 1.0]
        # The node plans on with the new weights.
        run = loop.run(1.0, [0.0, 0.0, 0.0, 0.0], (5.0, 0.0), [ASIDE])
        assert run.states[-1][0] > 0.3, run.describe()
    finally:
        peer.set_parameters('planner_node', [
            Parameter('q_diag', Parameter.Type.DOUBLE_ARRAY, [1.0, 1.0, 1.0, 1.0])], watch)
