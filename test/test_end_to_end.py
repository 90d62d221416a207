"""
End to end: the four node processes over Fast DDS on Map-3, then the bag they wrote replays.

``ellipsoid_tools.demo.run_demo`` starts ``sim_world_node``, ``perception_node``, ``planner_node``
and ``bag_recorder`` as separate OS processes (loopback DDS, this run's ``ROS_DOMAIN_ID`` from
conftest), waits for ``/sim/outcome`` and stops them with SIGINT. The sim runs in lockstep (the
demo's default): it steps only when perception and planner answered the frame, so a slow or
loaded CI machine changes the wall time, not the outcome (run free, a 250 ms stall at the start
of Map-3 let the obstacles arrive unseen and the vehicle collided). The vehicle must reach the goal
without a collision, every node must have exited by itself on SIGINT (not killed), and the bag
must be readable and replay through perception with the same number of frames as it recorded.
The small process-helper tests run first and need no ROS graph.
"""
from __future__ import annotations

import os
import signal

from ellipsoid_tools import process_graph
from ellipsoid_tools.process_graph import format_param_value, node_command, ros_environment
import pytest

E2E_TIMEOUT_S = 90.0          # wall clock for the whole episode incl. start-up [s]
# Map-3 is the choice (short: 9 m, two obstacles coming at 5 m/s); the variable lets a
# developer check the plumbing on another map.
E2E_MAP = os.environ.get('ELLIPSOID_NAV_E2E_MAP', 'map-3')


def test_param_values_are_quoted_when_yaml_would_change_them():
    assert format_param_value(True) == 'true'
    assert format_param_value(0.5) == '0.5'
    assert format_param_value('map-3') == 'map-3'
    assert format_param_value('1.0') == "'1.0'"        # a string, not a double
    assert format_param_value('true') == "'true'"
    assert format_param_value(['/odom', '/ellipses']) == '[/odom, /ellipses]'


def test_node_command_uses_the_config_file_and_sim_time():
    argv = node_command('perception_node', parameters={'fixed_frame': 'odom'})
    assert argv[0].endswith('perception_node') and os.access(argv[0], os.X_OK)
    assert argv[1] == '--ros-args'
    params_file = argv[argv.index('--params-file') + 1]
    assert params_file.endswith('config/perception.yaml')
    assert 'use_sim_time:=true' in argv and 'fixed_frame:=odom' in argv


def test_environment_keeps_dds_local_and_respects_the_domain():
    env = ros_environment(base={'ROS_DOMAIN_ID': '42', 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'})
    assert env['ROS_DOMAIN_ID'] == '42'
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    picked = ros_environment(base={})
    assert 1 <= int(picked['ROS_DOMAIN_ID']) <= 100


def test_stop_processes_escalates_to_sigterm(tmp_path):
    """A process that ignores SIGINT is still stopped (by SIGTERM) within the grace periods."""
    import sys
    code = ('import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); '
            'print("ready", flush=True); time.sleep(60)')
    proc = process_graph.start_node('stubborn', [sys.executable, '-c', code], os.environ,
                                    tmp_path)
    import time
    deadline = time.monotonic() + 10
    while 'ready' not in (tmp_path / 'stubborn.log').read_text() and time.monotonic() < deadline:
        time.sleep(0.05)
    codes = process_graph.stop_processes([proc], grace_s=0.5, term_grace_s=2.0)
    assert codes['stubborn'] == -signal.SIGTERM


@pytest.fixture(scope='module')
def e2e_run(tmp_path_factory):
    from ellipsoid_tools.demo import DemoOptions, run_demo
    out = tmp_path_factory.mktemp('e2e')
    options = DemoOptions(scenario=E2E_MAP, out_dir=out, bag_name=f'{E2E_MAP}_e2e',
                          timeout_s=E2E_TIMEOUT_S, png=False, quiet=True,
                          record_topics=['/obstacles/points', '/odom', '/ellipses', '/goal_pose',
                                         '/cmd_force', '/sim/obstacle_states', '/sim/outcome',
                                         '/diagnostics'])
    return options, run_demo(options)


def test_reaches_the_goal_over_dds(e2e_run):
    from ellipsoid_tools.demo_report import format_report
    _, result = e2e_run
    report = format_report(result)
    assert result.error == '', report
    assert result.status == 'reached', report
    assert result.outcome.get('collided', False) is False, report
    assert result.outcome.get('lockstep') is True, report
    assert result.outcome.get('lockstep_timeouts') == 0, report     # every frame was answered
    # Every node ended on SIGINT by itself (0 or -SIGINT), none needed SIGTERM/SIGKILL.
    for name, code in result.exit_codes.items():
        assert code in (0, -signal.SIGINT), f'{name} exited with {code}\n{report}'
    assert result.perception_diag, 'no perception /diagnostics seen over DDS'
    # The MPC times come from the planner's /diagnostics (recorded in the bag), not its log.
    assert int(result.planner_diag.get('solves', '0')) > 10, report
    assert float(result.planner_diag['solve_ms_median']) > 0.0, report
    assert 'MPC (last /diagnostics): ' in report, report


def test_the_recorded_bag_replays(e2e_run, tmp_path):
    from ellipsoid_nav.bag import open_bag
    from ellipsoid_tools.replay import ReplayOptions, replay_bag
    _, result = e2e_run
    with open_bag(result.bag_path) as bag:
        counts = {name: info.message_count for name, info in bag.topics.items()}
    assert counts.get('/obstacles/points', 0) > 10, counts
    assert counts.get('/ellipses', 0) > 10, counts
    assert counts.get('/cmd_force', 0) > 10, counts
    assert counts.get('/sim/outcome', 0) >= 1, counts
    replayed = replay_bag(ReplayOptions(bag=str(result.bag_path), out=str(tmp_path / 'out')))
    assert len(replayed.frames) == counts['/obstacles/points']
    assert min(f.coverage for f in replayed.frames) == 1.0
    with open_bag(tmp_path / 'out') as out:
        assert out.topics['/ellipses'].message_count == len(replayed.frames)
