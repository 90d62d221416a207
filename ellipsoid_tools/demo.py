"""
``ellipsoid-nav demo``: the closed loop over Fast DDS as four OS processes, recorded to a bag.

``sim_world_node``, ``perception_node``, ``planner_node`` and ``bag_recorder`` are started as
separate processes (:mod:`ellipsoid_tools.process_graph`: the console scripts with
``--params-file config/<node>.yaml -p use_sim_time:=true``), on loopback DDS in one
``ROS_DOMAIN_ID`` (the one already set, else a random one). A small rclpy node in this process
(:mod:`ellipsoid_tools.demo_watcher`) watches the graph:

1. The recorder, perception and the sim start first. The sim holds its episode at t = 0 until
   its cloud has a subscriber and ``/cmd_force`` a publisher (``wait_for_subscribers``), so the
   planner is started only once the recorder has subscribed to the sim's topics: the bag then
   holds the episode from its first frame.
2. The episode's end is the latched ``/sim/outcome`` (JSON); an overall wall-clock timeout and a
   crashed node also end the demo.
3. Everything is stopped politely (SIGINT, then SIGTERM/SIGKILL after a grace period), the
   outcome is printed (:mod:`ellipsoid_tools.demo_report`) with the perception and MPC compute
   times from the nodes' last ``/diagnostics`` (read from the bag, or from the watcher's
   subscription when nothing was recorded), and a PNG of the run is drawn from the bag
   (:mod:`ellipsoid_tools.run_plot`: snapshots where something happens, and the track
   timeline ``<bag>_timeline.png`` beside it).

``--base unicycle`` runs the sim's differential-drive base and the planner's feedback
linearisation (``base_type: unicycle`` for both): the planner publishes ``/cmd_vel``
``(v, omega)`` and the sim drives on it (:mod:`ellipsoid_planner.unicycle`). The unicycle also
senses like a robot by default: the sim's lidar, from a ``laser`` frame 0.1 m ahead of
``base_link``, the cloud in that frame (``--sensing map`` / ``--laser-offset 0`` undo it; the
holonomic base keeps the paper's map points in the fixed frame). Perception runs the parameter
file of the sensing: config/perception.yaml in map sensing, config/perception_lidar.yaml (the
laser tuning; it reads ``/scan``) in lidar sensing; the loop rate and the answered count are
those of the input it reads. The perception parameters the run used are written into the bag
directory, so ``ellipsoid-nav replay`` places the laser the same way and can run the same file
(:mod:`ellipsoid_tools.demo_frames`).

The recorder runs on the wall clock (``use_sim_time:=false``): its discovery timer must tick
while the sim holds ``/clock`` at zero, and rosbag2's log times are wall-clock receive times.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from datetime import datetime
import os
from pathlib import Path
import sys
import tempfile
import time
from typing import Any

from ellipsoid_planner.config import SOLVE_MODES
from ellipsoid_tools.demo_cycle import cycle_summary
from ellipsoid_tools.demo_frames import (perception_frame_parameters, perception_input,
                                         perception_params_name, resolve_sensing, ROBOT_FRAME,
                                         sim_frame_parameters, write_perception_params)
from ellipsoid_tools.demo_report import DemoResult, format_report
from ellipsoid_tools.demo_watcher import DemoWatcher
from ellipsoid_tools.process_graph import (CONFIG_DIR, NODE_PARAMS_FILES, ProcessGraph,
                                           REPO_ROOT, ros_environment)
from ellipsoid_tools.run_measurements import last_diagnostics, loop_timing
from ellipsoid_tools.run_plot import plot_bag
from sim_world.config import BASE_TYPES

FINAL_STATUSES = ('reached', 'collided', 'timeout')
# Topics a bag must be subscribed to before the episode may start (the rest join when they
# appear: /ellipses, /cmd_force, ... have no publisher until their node runs); perception's
# input (/scan in lidar sensing) is added to them.
GATE_TOPICS = ('/obstacles/points', '/odom', '/sim/obstacle_states', '/ellipses')
# Sim seconds per wall second: in lockstep (the default) the top speed of the synchronous loop;
# in a free run the pace the loop must keep up with.
DEMO_REAL_TIME_FACTOR = 1.0
SIM_START_DELAY_S = 3.0   # [s] wall time between "peers connected" and t = 0
# (DDS discovery between two processes takes 1-3 s here, DESIGN §2)


@dataclass
class DemoOptions:
    """What one demo run does."""

    scenario: str = 'map-5'
    out_dir: Path = REPO_ROOT / 'bags'
    bag_name: str = ''                    # '' = demo_<map>_<timestamp>
    record: bool = True
    lidar: bool = False
    base_type: str = 'holonomic'          # 'holonomic' (the point mass) or 'unicycle'
    laser_offset_m: float = 0.0           # > 0: a 'laser' frame this far ahead of base_link [m]
    timeout_s: float = 180.0              # wall-clock limit of the whole demo [s]
    startup_timeout_s: float = 60.0       # recorder subscribed + planner up within this [s]
    real_time_factor: float = DEMO_REAL_TIME_FACTOR   # 0 = the value in config/sim_world.yaml
    lockstep: bool = True                 # the sim waits for perception + planner each frame
    record_topics: list[str] = field(default_factory=list)
    png: bool = True
    grace_s: float = 8.0
    sim_overrides: dict[str, Any] = field(default_factory=dict)
    max_sim_s: float = 0.0                # > 0: stop after this much sim time (short bags) [s]
    quiet: bool = False
    perception_params_file: Path | None = None   # None: the sensing's file in config/
    planner_params_file: Path | None = None      # None: config/planner.yaml (the default)
    solve_mode: str = ''                  # planner solve_mode; '' = the parameter file's


def default_bag_name(scenario: str, now: datetime | None = None) -> str:
    """Return ``demo_<map>_<YYYYmmdd-HHMMSS>`` (the scenario file's stem when it is a path)."""
    stem = Path(scenario).stem if scenario.endswith('.yaml') else scenario
    return f'demo_{stem}_{(now or datetime.now()).strftime("%Y%m%d-%H%M%S")}'


def _log(options: DemoOptions, text: str) -> None:
    if not options.quiet:
        print(text, flush=True)


def _sim_parameters(options: DemoOptions) -> dict[str, Any]:
    """Return the sim node's parameters: the scenario, the start gate, lockstep, the pace."""
    # start_delay_s: after the planner appears the sim waits this long (wall) before t runs,
    # so the recorder has discovered /cmd_force and /ellipses by the first frame.
    params: dict[str, Any] = {'scenario': options.scenario, 'publish_clock': True,
                              'wait_for_subscribers': True, 'stop_on_outcome': True,
                              'ready_topic': '/ellipses', 'start_delay_s': SIM_START_DELAY_S,
                              'lockstep': options.lockstep}
    if not options.lockstep:    # a real-time test: a command acts from when it arrives
        params['command_timing'] = 'arrival'
    if options.lidar:
        params['sensing_mode'] = 'lidar'
    if options.base_type != 'holonomic':
        params['base_type'] = options.base_type
    params.update(sim_frame_parameters(options.laser_offset_m))
    if options.real_time_factor > 0:
        params['real_time_factor'] = options.real_time_factor
    params.update(options.sim_overrides)
    return params


def _perception_params_file(options: DemoOptions) -> Path:
    """Return the perception parameter file: the one given, else the sensing's (laser: lidar)."""
    if options.perception_params_file is not None:
        return Path(options.perception_params_file)
    return CONFIG_DIR / perception_params_name(options.lidar)


def _planner_params_file(options: DemoOptions) -> Path:
    """Return the planner parameter file: the one given, else config/planner.yaml."""
    if options.planner_params_file is not None:
        return Path(options.planner_params_file)
    return CONFIG_DIR / NODE_PARAMS_FILES['planner_node']


def _perception_parameters(options: DemoOptions) -> dict[str, Any]:
    """Return the perception node's overrides: where the laser frame sits on the robot."""
    return perception_frame_parameters(options.laser_offset_m)


def _planner_parameters(options: DemoOptions) -> dict[str, Any]:
    """
    Return the planner node's overrides: the base type (the sim's), no latency in lockstep.

    A lockstep sim waits for each command before it steps, so the planner must not predict
    the vehicle past its odometry (``latency_compensation``: none); a free run keeps the
    parameter file's (auto: ellipsoid_planner/latency.py).
    """
    params: dict[str, Any] = {}
    if options.lockstep:
        params['latency_compensation'] = 'none'
    if options.base_type != 'holonomic':
        params['base_type'] = options.base_type
    if options.solve_mode:
        params['solve_mode'] = options.solve_mode
    return params


def _wait_recorder(watcher: DemoWatcher, graph: ProcessGraph, topics: tuple[str, ...],
                   timeout_s: float) -> bool:
    """Wait until the recorder subscribed to every gate topic that has a publisher."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        watcher.spin_for(0.2)
        if graph.dead():
            return False
        present = [t for t in topics if watcher.publishers_of(t) > 0]
        if len(present) == len(topics) and all(watcher.subscribed_by(t, 'bag_recorder')
                                               for t in present):
            return True
    return False


def _warn_if_late(watcher: DemoWatcher, options: DemoOptions, topic: str) -> None:
    """Wait (up to the sim's start delay + 2 s) for the recorder to subscribe to ``topic``."""
    deadline = time.monotonic() + SIM_START_DELAY_S + 2.0
    while time.monotonic() < deadline:
        if watcher.subscribed_by(topic, 'bag_recorder'):
            if watcher.sim_time_s > 0.0:
                _log(options, f'demo: warning: the recorder subscribed to {topic} only at sim '
                              f't = {watcher.sim_time_s:.2f} s')
            return
        watcher.spin_for(0.1)
    _log(options, f'demo: warning: the recorder has not subscribed to {topic}')


def run_demo(options: DemoOptions) -> DemoResult:
    """Start the graph, run one episode, stop it, draw the figure; see the module docstring."""
    started = time.monotonic()
    result = DemoResult()
    env = ros_environment()
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = env['ROS_AUTOMATIC_DISCOVERY_RANGE']
    os.environ['ROS_DOMAIN_ID'] = env['ROS_DOMAIN_ID']
    bag_name = options.bag_name or default_bag_name(options.scenario)
    bag_path = Path(options.out_dir) / bag_name
    log_dir = Path(tempfile.mkdtemp(prefix=f'ellipsoid_nav_{bag_name}_'))
    result.log_dir = log_dir
    result.perception_config = _perception_params_file(options).name
    result.planner_config = _planner_params_file(options).name
    result.input_kind = perception_input(_perception_params_file(options)).kind
    watcher = DemoWatcher()
    graph = ProcessGraph(domain_id=int(env['ROS_DOMAIN_ID']), log_dir=log_dir,
                         grace_s=options.grace_s)
    _log(options, f'demo: {options.scenario}, {options.base_type} base, {_sensing_text(options)}'
                  f', perception {result.perception_config} (answers {result.input_kind}), '
                  f'planner {result.planner_config}, ROS_DOMAIN_ID={graph.domain_id}, '
                  f'node logs in {log_dir}')
    try:
        result.bag_path = bag_path if options.record else None
        _start_graph(watcher, graph, options, bag_path)
        result.error = _wait_outcome(watcher, graph, started, options)
        result.outcome = dict(watcher.outcome)
        result.status = watcher.status or ('error' if result.error else 'unknown')
        watcher.spin_for(1.0)   # let the last messages reach the recorder
    except KeyboardInterrupt:
        result.error = 'interrupted'
        result.status = 'interrupted'
    finally:
        result.exit_codes = graph.stop()
        result.perception_ms = list(watcher.perception_ms)
        result.perception_diag = dict(watcher.perception_diag)
        result.planner_diag = dict(watcher.planner_diag)
        watcher.close()
    if result.error:
        for proc in graph.processes:
            tail = proc.log_tail(12)
            if tail:
                _log(options, f'--- {proc.name} (exit {proc.returncode}) ---\n{tail}')
    if options.record and bag_path.is_dir():
        write_perception_params(bag_path, _perception_params_file(options),
                                _perception_parameters(options))
        _read_bag(result, options, bag_path)
    result.wall_s = time.monotonic() - started
    return result


def _figure_title(options: DemoOptions, bag_path: Path) -> str:
    """Return the demo figures' title: the bag, the map, base and sensing, the config files."""
    return (f'demo {bag_path.name}: {options.scenario}, {options.base_type} base, '
            f'{_sensing_text(options)}\nconfig {_perception_params_file(options).name}, '
            f'{_planner_params_file(options).name}')


def _sensing_text(options: DemoOptions) -> str:
    """Return 'lidar sensing, laser 0.10 m ahead of base_link' (what the log line says)."""
    sensing = 'lidar' if options.lidar else 'map'
    if options.laser_offset_m == 0.0:
        return f'{sensing} sensing'
    return f'{sensing} sensing, laser {options.laser_offset_m:.2f} m ahead of {ROBOT_FRAME}'


def _start_graph(watcher: DemoWatcher, graph: ProcessGraph, options: DemoOptions,
                 bag_path: Path) -> None:
    """Start recorder, perception and sim, then the planner once the recorder listens."""
    if options.record:
        Path(options.out_dir).mkdir(parents=True, exist_ok=True)
        recorder_params: dict[str, Any] = {'bag_path': str(bag_path)}
        if options.record_topics:
            recorder_params['topics'] = list(options.record_topics)
        graph.start('bag_recorder', parameters=recorder_params, use_sim_time=False)
    graph.start('perception_node', params_file=_perception_params_file(options),
                parameters=_perception_parameters(options))
    graph.start('sim_world_node', parameters=_sim_parameters(options))
    if options.record:
        gate = tuple(t for t in _gate_topics(options)
                     if not options.record_topics or t in options.record_topics)
        if not _wait_recorder(watcher, graph, gate, options.startup_timeout_s):
            _log(options, 'demo: warning: the recorder did not subscribe in time; the bag '
                          'may miss the first frames')
    graph.start('planner_node', params_file=_planner_params_file(options),
                parameters=_planner_parameters(options))
    if options.record and (not options.record_topics or '/cmd_force' in options.record_topics):
        _warn_if_late(watcher, options, '/cmd_force')


def _gate_topics(options: DemoOptions) -> tuple[str, ...]:
    """Return the gate topics and perception's input (a bag without it cannot be replayed)."""
    topic = perception_input(_perception_params_file(options)).topic
    return GATE_TOPICS + (() if topic in GATE_TOPICS else (topic,))


def _read_bag(result: DemoResult, options: DemoOptions, bag_path: Path) -> None:
    """
    Fill in what the bag says: loop timing, cycle stages, the last ``/diagnostics``, a PNG.

    The bag's last statuses are the latest of the run (the recorder stops last); a bag that
    did not record ``/diagnostics`` keeps what the watcher received.
    """
    try:
        input_topic = perception_input(_perception_params_file(options)).topic
        result.loop_timing = loop_timing(bag_path, input_topic).summary()
        if options.lockstep:
            result.cycle = cycle_summary(bag_path, input_topic)
        diagnostics = last_diagnostics(bag_path)
        result.perception_diag = diagnostics.get('perception', result.perception_diag)
        result.planner_diag = diagnostics.get('planner', result.planner_diag)
    except Exception as error:  # noqa: BLE001 - a measurement must not hide the outcome
        _log(options, f'demo: could not read the bag: {type(error).__name__}: {error}')
    if options.png:
        try:
            result.png_path = plot_bag(bag_path, bag_path.with_suffix('.png'),
                                       title=_figure_title(options, bag_path))
        except Exception as error:  # noqa: BLE001 - a figure must not hide the outcome
            _log(options, f'demo: could not draw the figure: {type(error).__name__}: {error}')


def _wait_outcome(watcher: DemoWatcher, graph: ProcessGraph, started: float,
                  options: DemoOptions) -> str:
    """Spin until a final outcome, the timeout or a dead node; return '' or the reason."""
    while time.monotonic() - started < options.timeout_s:
        watcher.spin_for(0.2)
        if watcher.status in FINAL_STATUSES:
            return ''
        if options.max_sim_s > 0 and watcher.sim_time_s >= options.max_sim_s:
            watcher.status = watcher.status or 'stopped'
            return ''
        dead = [p for p in graph.dead() if p.name != 'sim_world_node' or not watcher.status]
        if dead:
            names = ', '.join(f'{p.name} (exit {p.returncode})' for p in dead)
            return f'node(s) exited before the episode ended: {names}'
    return f'no outcome within {options.timeout_s:.0f} s (wall clock)'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the flags of ``ellipsoid-nav demo``."""
    parser.description = (
        'Run one closed-loop episode over Fast DDS as four OS processes (sim_world_node, '
        'perception_node, planner_node, bag_recorder) on loopback in one ROS_DOMAIN_ID; the '
        'sim runs in lockstep by default. Prints the outcome and the perception and MPC times '
        "from the nodes' /diagnostics, writes a bag and a PNG of the run. Exit code 0 when the "
        'vehicle reached the goal.')
    parser.add_argument('--map', default='map-5', dest='scenario',
                        help='scenario name (map-1 .. map-5) or a scenario YAML (default '
                             '%(default)s)')
    parser.add_argument('--out', default=str(REPO_ROOT / 'bags'),
                        help='directory of the bag and the PNG (default: bags/)')
    parser.add_argument('--bag-name', default='',
                        help='bag directory name (default demo_<map>_<timestamp>)')
    parser.add_argument('--timeout-s', type=float, default=180.0,
                        help='wall-clock limit of the whole demo [s] (default %(default)s)')
    parser.add_argument('--no-record', action='store_true', help='do not start the recorder')
    parser.add_argument('--base', default='holonomic', choices=BASE_TYPES, dest='base_type',
                        help="vehicle base: 'holonomic' (the paper's point mass, /cmd_force) or "
                             "'unicycle' (a differential drive on /cmd_vel; default "
                             '%(default)s). unicycle implies --sensing lidar --laser-offset '
                             '0.1 unless those are given')
    parser.add_argument('--sensing', choices=('map', 'lidar'), default=None,
                        help="'map': every obstacle point (the paper), 'lidar': the sim's "
                             'ray-cast lidar (default: lidar for the unicycle, map for the '
                             'holonomic base)')
    parser.add_argument('--lidar', action='store_const', const='lidar', dest='sensing',
                        help='same as --sensing lidar')
    parser.add_argument('--laser-offset', type=float, default=None, dest='laser_offset_m',
                        metavar='M',
                        help="put the sensor in a 'laser' frame M metres ahead of base_link, "
                             'the cloud in that frame; perception gets the frame as '
                             'sensor_frames/sensor_poses (default: 0.1 for the unicycle, 0 = '
                             'no laser frame for the holonomic base)')
    parser.add_argument('--real-time-factor', type=float, default=DEMO_REAL_TIME_FACTOR,
                        help='sim seconds per wall second (default %(default)s; 0 = the value '
                             'in config/sim_world.yaml)')
    parser.add_argument('--free-run', action='store_true',
                        help='do not run the sim in lockstep: it steps on its wall timer whether '
                             'or not perception and planner have answered (a real-time test; '
                             'outcomes then depend on machine speed, try --real-time-factor 0.5)')
    parser.add_argument('--solve-mode', choices=SOLVE_MODES, default='',
                        help="the planner's solve_mode: inline (solve in the control tick) or "
                             'async (a worker thread solves, every tick follows the newest '
                             "plan); default: the parameter file's")
    parser.add_argument('--no-png', action='store_true', help='do not draw the figure')
    parser.add_argument('--perception-config', type=_existing_file, default=None, metavar='YAML',
                        help='perception parameter file (default: config/perception.yaml in '
                             'map sensing, config/perception_lidar.yaml in lidar sensing)')
    parser.add_argument('--planner-config', type=_existing_file, default=None, metavar='YAML',
                        help='planner parameter file (default config/planner.yaml, the fast '
                             'profile; config/planner_table1.yaml = Table I + guide, '
                             "config/planner_paper.yaml = the paper's)")


def _existing_file(text: str) -> Path:
    """Return ``text`` as a path, or fail the argument parse when no such file exists."""
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f'no such file: {text}')
    return path


def options_from_args(args: argparse.Namespace) -> DemoOptions:
    """Build :class:`DemoOptions` from the flags (sensing and laser: the base's defaults)."""
    lidar, laser_offset_m = resolve_sensing(args.base_type, args.sensing, args.laser_offset_m)
    return DemoOptions(scenario=args.scenario, out_dir=Path(args.out), bag_name=args.bag_name,
                       record=not args.no_record, lidar=lidar, base_type=args.base_type,
                       laser_offset_m=laser_offset_m, timeout_s=args.timeout_s,
                       real_time_factor=args.real_time_factor, lockstep=not args.free_run,
                       png=not args.no_png, perception_params_file=args.perception_config,
                       planner_params_file=args.planner_config, solve_mode=args.solve_mode)


def run(args: argparse.Namespace) -> int:
    """Run ``ellipsoid-nav demo``; exit code 0 when the vehicle reached the goal."""
    result = run_demo(options_from_args(args))
    print(format_report(result))
    return 0 if result.reached else 1


if __name__ == '__main__':
    parser = argparse.ArgumentParser(prog='ellipsoid-nav demo')
    add_arguments(parser)
    sys.exit(run(parser.parse_args()))
