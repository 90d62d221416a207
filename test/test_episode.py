"""The sim's episode machine (sim_world/episode.py): phases, watchdog, lockstep; no ROS."""
from dataclasses import replace
import math

import numpy as np
from numpy.testing import assert_allclose
import pytest
from sim_world.config import SimConfig
from sim_world.episode import (CLOCK, DELAY, DONE, Episode, FRAME, INFO, OUTCOME, REST,
                               RUNNING, STARTED, WAITING, WARNING)
from sim_world.scenario import ObstacleSpec, Scenario

PERIOD = 0.05   # sensor_dt at rtf 1 [s]


def scenario(time_limit_s: float = 8.0) -> Scenario:
    """Return one box off the way from (0, 0) to (3, 0)."""
    box = ObstacleSpec(id=1, kind='box', params={'length': 0.4, 'width': 0.4}, x=1.5, y=2.0,
                       n_points=40)
    return Scenario(name='one-box', obstacles=[box], start=(0.0, 0.0), goal=(3.0, 0.0),
                    time_limit_s=time_limit_s, goal_tolerance_m=0.3, vehicle_radius_m=0.2,
                    expected_ellipses=1, optimal_clusters=1)


def kinds(outputs) -> list[str]:
    """Return the kinds of a tick's outputs, in order."""
    return [output.kind for output in outputs]


def values(outputs, kind: str) -> list:
    """Return the values of one kind of output, in order."""
    return [output.value for output in outputs if output.kind == kind]


def connected() -> bool:
    """Stand for perception and planner being up."""
    return True


def disconnected() -> bool:
    """Stand for no peers yet."""
    return False


def started(config: SimConfig) -> tuple[Episode, list]:
    """Return an episode past its start (peers connected at once, no delay)."""
    episode = Episode(scenario(), replace(config, start_delay_s=0.0), now=0.0)
    episode.tick(0.0, connected)               # waiting -> delay
    return episode, episode.tick(0.01, connected)   # delay -> running


def test_it_waits_at_rest_for_the_peers_then_the_delay():
    episode = Episode(scenario(), SimConfig(start_delay_s=0.5), now=0.0)
    outputs = episode.tick(0.0, disconnected)
    assert episode.phase == WAITING and kinds(outputs) == [CLOCK, REST]
    assert values(outputs, CLOCK) == [0.0]
    assert episode.tick(0.01, disconnected) == []      # at rest once per frame period
    episode.tick(0.06, connected)
    assert episode.phase == DELAY
    assert FRAME not in kinds(episode.tick(0.3, connected)) and episode.phase == DELAY
    outputs = episode.tick(0.6, connected)
    assert episode.phase == RUNNING and episode.world.t == 0.0
    assert kinds(outputs)[-4:] == [STARTED, INFO, CLOCK, FRAME]
    assert values(outputs, FRAME)[0].t == 0.0 and values(outputs, STARTED) == ['one-box']


def test_a_wait_timeout_starts_without_peers_and_says_so():
    episode = Episode(scenario(), SimConfig(wait_timeout_s=1.0, start_delay_s=0.0), now=0.0)
    episode.tick(0.5, disconnected)
    assert episode.phase == WAITING
    outputs = episode.tick(1.2, disconnected)
    assert episode.phase == DELAY and any('starting anyway' in w for w in values(outputs,
                                                                                 WARNING))


def test_running_free_steps_every_tick_with_the_stored_force():
    episode, _ = started(SimConfig())
    episode.command(np.array([0.0, 4.0]), stamp_t=0.0, now=0.02)
    assert episode.world.t == 0.0                     # storing a command never steps
    outputs = episode.tick(0.03, connected)
    frame = values(outputs, FRAME)[0]
    assert frame.t == pytest.approx(PERIOD) and frame.state[3] > 0.0
    assert values(outputs, CLOCK) == [frame.t]        # /clock goes with the frame


@pytest.mark.parametrize('timing, acting_fraction', [('frame', 1.0), ('arrival', 0.6)])
def test_a_free_run_command_acts_from_its_arrival_with_arrival_timing(timing, acting_fraction):
    episode, _ = started(SimConfig(command_timing=timing))    # last step at wall 0.01 s
    episode.command(np.array([0.0, 4.0]), stamp_t=0.0, now=0.03)   # 40 % into the frame
    frame = values(episode.tick(0.06, connected), FRAME)[0]
    assert frame.t == pytest.approx(PERIOD)
    assert frame.state[3] == pytest.approx(4.0 * acting_fraction * PERIOD)   # 1 kg
    assert frame.state[1] == pytest.approx(0.5 * 4.0 * (acting_fraction * PERIOD) ** 2)
    frame = values(episode.tick(0.11, connected), FRAME)[0]    # then the whole next frame
    assert frame.state[3] == pytest.approx(4.0 * (acting_fraction + 1.0) * PERIOD)


def test_the_watchdog_zeroes_a_stale_command_and_warns_once_per_period():
    episode, _ = started(SimConfig(command_timeout_s=0.1, command_timeout_action='coast'))
    episode.command(np.array([5.0, 0.0]))
    warnings = []
    for k in range(6):                                # 0.3 s of sim time, 0.01 s of wall
        warnings += values(episode.tick(0.02 + 0.001 * k, connected), WARNING)
    assert episode.world.t == pytest.approx(0.3)
    assert_allclose(episode.current_force(), [0.0, 0.0])
    assert len(warnings) == 1 and 'zero force' in warnings[0]


def test_lockstep_steps_only_once_perception_and_planner_answered():
    config = SimConfig(lockstep=True, ready_topic='/ellipses', wait_for_subscribers=False)
    episode, outputs = started(config)
    assert values(outputs, FRAME)[0].t == 0.0
    assert CLOCK not in kinds(outputs)                # /clock is held for perception
    assert episode.tick(1.0, connected) == []         # no answer yet: nothing happens
    episode.answer(0.0, now=1.1)
    assert episode.gate.stage == 'perception'         # stored, not applied
    outputs = episode.tick(1.2, connected)            # t = 0: no command is awaited
    assert values(outputs, CLOCK) == [0.0] and values(outputs, FRAME)[0].t == pytest.approx(
        PERIOD)
    episode.answer(PERIOD, now=1.25)
    assert values(episode.tick(1.3, connected), CLOCK) == [pytest.approx(PERIOD)]
    assert FRAME not in kinds(episode.tick(1.35, connected))   # the planner has not answered
    episode.command(np.array([1.0, 0.0]), stamp_t=PERIOD - 0.01, now=1.36)   # an old frame's
    assert FRAME not in kinds(episode.tick(1.37, connected))
    episode.command(np.array([1.0, 0.0]), stamp_t=PERIOD, now=1.38)
    assert values(episode.tick(1.39, connected), FRAME)[0].t == pytest.approx(2 * PERIOD)
    assert episode.gate.timeouts == 0


def test_lockstep_gives_up_on_a_silent_stage_and_releases_the_clock():
    config = SimConfig(lockstep=True, ready_topic='/ellipses', wait_for_subscribers=False,
                       lockstep_timeout_s=0.5)
    episode, _ = started(config)
    assert episode.tick(0.3, connected) == []
    outputs = episode.tick(0.6, connected)
    assert any('lockstep: no perception answer' in w for w in values(outputs, WARNING))
    assert values(outputs, CLOCK)[0] == 0.0 and values(outputs, FRAME)[0].t == pytest.approx(
        PERIOD)
    assert episode.gate.timeouts == 1


def test_the_outcome_goes_out_once_and_the_run_exits_after_the_linger():
    config = SimConfig(exit_on_outcome=True, exit_linger_s=1.0, start_delay_s=0.0)
    episode = Episode(scenario(time_limit_s=0.2), config, now=0.0)
    outcomes = []
    now = 0.0
    while episode.phase != DONE:
        now += 0.01
        outcomes += values(episode.tick(now, connected), OUTCOME)
    assert len(outcomes) == 1 and outcomes[0]['status'] == 'timeout'
    assert outcomes[0]['lockstep'] is False and 'wall_s' in outcomes[0]
    assert episode.tick(now + 0.5, connected) == [] and not episode.finished
    episode.tick(now + 1.1, connected)
    assert episode.finished


def test_without_stop_on_outcome_a_new_episode_starts():
    config = SimConfig(stop_on_outcome=False, exit_linger_s=0.0, start_delay_s=0.0)
    episode = Episode(scenario(time_limit_s=0.1), config, now=0.0)
    now = 0.0
    while episode.phase != DONE:
        now += 0.01
        episode.tick(now, connected)
    outputs = episode.tick(now + 0.01, connected)
    assert episode.phase == RUNNING and episode.world.t == 0.0
    assert STARTED in kinds(outputs) and values(outputs, FRAME)[0].t == 0.0


def test_the_in_process_loop_steps_through_the_watchdog():
    episode = Episode(scenario(), SimConfig())
    assert episode.begin().t == 0.0 and episode.phase == RUNNING
    observation = episode.apply(np.array([2.0, 0.0]))
    assert observation.t == pytest.approx(PERIOD) and observation.state[2] > 0.0


def open_field() -> Scenario:
    """Return a scenario with its only obstacle and its goal far away (nothing ends a run)."""
    box = ObstacleSpec(id=1, kind='box', params={'length': 0.4, 'width': 0.4}, x=-50.0,
                       y=-50.0, n_points=10)
    return Scenario(name='open-field', obstacles=[box], start=(0.0, 0.0), goal=(90.0, 90.0),
                    time_limit_s=60.0, goal_tolerance_m=0.3, vehicle_radius_m=0.2,
                    expected_ellipses=1, optimal_clusters=1)


def run_then_lose_commands(action: str, velocity: tuple[float, float],
                           frames_after: int = 40) -> tuple[list[float], np.ndarray]:
    """
    Cruise at ``velocity`` [m/s] on commands, then stop commanding; return the lost run.

    The vehicle is put at cruise speed (fresh zero-force commands hold it), then the planner
    "dies". Returned: the sim times [s] and states of every frame from the watchdog's first
    stale frame (its state is the one the timeout action starts from) on.
    """
    config = SimConfig(command_timeout_s=0.1, command_timeout_action=action, start_delay_s=0.0)
    episode = Episode(open_field(), config, now=0.0)
    episode.tick(0.0, connected)
    episode.tick(0.01, connected)
    assert episode.phase == RUNNING
    episode.world.state[2:] = velocity
    now, last_command_t = 0.02, 0.0
    for _ in range(3):
        episode.command(np.zeros(2))
        last_command_t = episode.world.t
        episode.tick(now, connected)
        now += PERIOD
    times, states = [], []
    while len(times) < frames_after:
        if times or episode.world.t - last_command_t > config.command_timeout_s:
            times.append(episode.world.t)
            states.append(episode.world.state.copy())
        episode.tick(now, connected)
        now += PERIOD
    assert episode.phase == RUNNING and times[0] - last_command_t <= 0.1 + PERIOD + 1e-9
    return times, np.array(states)


@pytest.mark.parametrize('velocity', [(5.0, 0.0), (3.3, -2.1)], ids=['5 m/s', 'diagonal'])
def test_on_a_command_timeout_the_base_brakes_to_a_stop_within_u_max(velocity):
    config = SimConfig()
    a_max = config.max_force_n / config.mass_kg               # [m/s^2] per axis
    times, states = run_then_lose_commands('brake', velocity)
    t0 = times[0]
    assert_allclose(states[0, 2:], velocity)                  # cruising until then
    speeds = np.abs(states[:, 2:])
    assert np.all(np.diff(speeds, axis=0) <= 1e-12)           # never speeds up or reverses
    steps = np.abs(np.diff(states[:, 2:], axis=0))            # |dv| per frame, per axis
    assert np.all(steps <= a_max * PERIOD + 1e-9)             # at most u_max per axis
    for axis in (0, 1):
        v = abs(velocity[axis])
        stopped = [t for t, s in zip(times, speeds[:, axis]) if s < 1e-9]
        # Stopped within v m / u_max, rounded up to the frame the brake is computed in
        assert stopped and stopped[0] - t0 <= math.ceil(v / (a_max * PERIOD) - 1e-9) * PERIOD \
            + 1e-9
        assert stopped[0] - t0 <= v / a_max + PERIOD
        travel = abs(states[-1, axis] - states[0, axis])
        assert travel <= v * v / (2 * a_max) + a_max * PERIOD ** 2 / 8 + 1e-9
    assert np.all(speeds[-1] < 1e-9)                          # and stays at rest


def test_at_5_m_s_the_brake_takes_exactly_v_over_a_max():
    times, states = run_then_lose_commands('brake', (5.0, 0.0))
    stopped = next(t for t, s in zip(times, states) if abs(s[2]) < 1e-9)
    assert stopped - times[0] == pytest.approx(5.0 / 20.0)
    assert states[-1, 0] - states[0, 0] == pytest.approx(5.0 ** 2 / (2 * 20.0))


def test_coast_keeps_the_speed_after_a_command_timeout():
    times, states = run_then_lose_commands('coast', (5.0, 0.0))
    assert_allclose(states[:, 2:], np.tile([5.0, 0.0], (len(times), 1)), atol=1e-12)
    assert states[-1, 0] - states[0, 0] == pytest.approx(5.0 * (times[-1] - times[0]))


def test_the_brake_warning_says_so_and_unknown_actions_are_refused():
    episode, _ = started(SimConfig(command_timeout_s=0.1))
    episode.command(np.array([5.0, 0.0]))
    warnings = []
    for k in range(6):
        warnings += values(episode.tick(0.02 + 0.001 * k, connected), WARNING)
    assert len(warnings) == 1 and 'braking to a stop' in warnings[0]
    with pytest.raises(ValueError, match='command_timeout_action'):
        Episode(scenario(), SimConfig(command_timeout_action='drift'))
