"""
The lidar-sensing section of ``bench paper`` (ellipsoid_tools/paper_lidar.py), on short episodes.

Real (5-frame) lidar episodes, so the section reads the fields a full run gives it; the quick
run's section itself is checked in test_paper_quick.py.
"""
import argparse
import dataclasses

from ellipsoid_tools.paper_lidar import lidar_section, lidar_tasks
from ellipsoid_tools.paper_tasks import (bench_sim_config, DEFAULT_PROFILE, plan_for,
                                         PROFILE_LABELS, run_task, Task, TaskResult)
import pytest


def _quick_plan():
    return plan_for(argparse.Namespace(quick=True))


def test_the_quick_plan_runs_ours_in_lidar_sensing_on_two_maps_and_three_seeds():
    tasks = lidar_tasks(_quick_plan())
    assert {t.sensing for t in tasks} == {'lidar'} and {t.method for t in tasks} == {'vbgmm'}
    assert sorted(t.scenario for t in tasks if t.seed < 0) == ['map-1', 'map-3']
    assert len([t for t in tasks if t.seed >= 0]) == 3
    assert {t.profile for t in tasks} == {DEFAULT_PROFILE}


def test_the_bench_lidar_is_the_tracking_benchmarks_sensor():
    sim = bench_sim_config('lidar')
    assert sim.sensing_mode == 'lidar' and sim.lidar.beams == 360
    assert sim.lidar.range_noise_std_m == pytest.approx(0.01)
    assert bench_sim_config('map').sensing_mode == 'map'
    with pytest.raises(ValueError, match='sensing'):
        bench_sim_config('sonar')


@pytest.fixture(scope='module')
def short_results():
    """Map-1 and one random seed in lidar sensing, 5 frames each (they end as timeouts)."""
    import ellipsoid_tools.paper_tasks as tasks
    original = tasks.run_episode

    def five_frames(*args, **kwargs):
        return original(*args, max_frames=5, **kwargs)

    tasks.run_episode = five_frames
    try:
        results = [run_task(Task('map-1', 'vbgmm', sensing='lidar')),
                   run_task(Task('random-1000', 'vbgmm', seed=1000, sensing='lidar'))]
    finally:
        tasks.run_episode = original
    return results


def test_a_lidar_task_runs_ours_with_the_lidar_and_records_why(short_results):
    for result in short_results:
        assert result.error == '' and result.episode.n_frames == 5
        assert result.episode.inside_ellipse.shape == (5,)
        assert result.episode.bridged_ellipses.shape == (5,)
    refused = run_task(Task('map-1', 'dbscan', sensing='lidar'))
    assert refused.episode is None and 'ours (vbgmm) only' in refused.error


def test_the_section_shows_both_sensing_modes_and_every_failure(short_results):
    failed_map, random = short_results
    reached = TaskResult(random.task, dataclasses.replace(random.episode, status='reached',
                                                          time_to_goal_s=4.25))
    map_mode = TaskResult(Task('random-1000', 'vbgmm', seed=1000), reached.episode)
    text = '\n'.join(lidar_section(_quick_plan(), [failed_map, reached], [map_mode]))
    label = PROFILE_LABELS[DEFAULT_PROFILE]
    assert text.startswith('## Lidar sensing')
    assert f'| {label} | - (timeout) |' in text          # map-1 ran, map-3 did not
    assert f'| lidar | {label} | 1 | 100 % | 0 | 0 | 0 | 4.25 |' in text
    assert f'| map | {label} | 1 | 100 % |' in text
    why = text.split('### Why lidar episodes did not reach the goal')[1]
    assert why.count('\n- ') == 1 and '- map-1' in why and 'inside an ellipse in' in why
