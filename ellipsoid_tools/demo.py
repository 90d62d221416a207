"""``ellipsoid-nav demo``: the closed loop over Fast DDS as four OS processes, recorded to a bag.

``sim_world_node``, ``perception_node``, ``planner_node`` and ``bag_recorder`` are started as
separate processes (:mod:`ellipsoid_tools.process_graph`: the console scripts with
``--params-file config/<node>.yaml -p use_sim_time:=true``), on loopback DDS in one
``ROS_DOMAIN_ID`` (the one already set, else a random one). A small rclpy node in this process
watches the graph:

1. The recorder, perception and the sim start first. The sim holds its episode at t = 0 until
   its cloud has a subscriber and ``/cmd_force`` a publisher (``wait_for_subscribers``), so the
   planner is started only once the recorder has subscribed to the sim's topics: the bag then
   holds the episode from its first frame.
2. The episode's end is the latched ``/sim/outcome`` (JSON); an overall wall-clock timeout and a
   crashed node also end the demo.
3. Everything is stopped politely (SIGINT, then SIGTERM/SIGKILL after a grace period), the
   outcome is printed with the perception and MPC compute times from ``/diagnostics``, and a PNG
   of the run is drawn from the bag (:mod:`ellipsoid_tools.run_plot`).

The recorder runs on the wall clock (``use_sim_time:=false``): its discovery timer must tick
while the sim holds ``/clock`` at zero, and rosbag2's log times are wall-clock receive times.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
import time
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

from ellipsoid_tools.process_graph import REPO_ROOT, ProcessGraph, ros_environment

FINAL_STATUSES = ('reached', 'collided', 'timeout')
# Topics a bag must be subscribed to before the episode may start (the rest join when they
# appear: /ellipses, /cmd_force, ... have no publisher until their node runs).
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


@dataclass
class DemoResult:
    """What the demo saw."""

    outcome: dict[str, Any] = field(default_factory=dict)
    status: str = 'unknown'
    bag_path: Path | None = None
    png_path: Path | None = None
    perception_ms: list[float] = field(default_factory=list)   # per-second last-frame samples
    perception_diag: dict[str, str] = field(default_factory=dict)
    planner_diag: dict[str, str] = field(default_factory=dict)
    exit_codes: dict[str, int | None] = field(default_factory=dict)
    log_dir: Path | None = None
    mpc_windows: list[tuple[int, float, float]] = field(default_factory=list)
    loop_timing: str = ''       # bag_tools.LoopTiming.summary() of the recorded run
    error: str = ''
    wall_s: float = 0.0

    @property
    def reached(self) -> bool:
        """True when the sim reported ``reached``."""
        return self.status == 'reached'


# ----------------------------------------------------------------------------- watching

def outcome_status(outcome: dict[str, Any]) -> str:
    """Return the episode status of a ``/sim/outcome`` JSON object ('' while running)."""
    for key in ('status', 'outcome', 'result'):
        value = outcome.get(key)
        if isinstance(value, str) and value:
            return value
    if outcome.get('reached') is True:
        return 'reached'
    if outcome.get('collided') is True:
        return 'collided'
    return ''


class _Watcher:
    """An rclpy node in the demo process: outcome, diagnostics, recorder subscriptions."""

    def __init__(self) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import String

        from ellipsoid_nav import qos

        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self._rclpy = rclpy
        # A private context: the demo may run inside a process (a test) that uses rclpy too.
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('ellipsoid_nav_demo', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.outcome: dict[str, Any] = {}
        self.status = ''
        self.perception_ms: list[float] = []
        self.perception_diag: dict[str, str] = {}
        self.planner_diag: dict[str, str] = {}
        self.node.create_subscription(String, '/sim/outcome', self._on_outcome, qos.latched())
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics,
                                      qos.reliable(10))
        self.sim_time_s = 0.0
        self.node.create_subscription(Clock, '/clock', self._on_clock, qos.sensor_data())

    def _on_clock(self, msg: Any) -> None:
        self.sim_time_s = msg.clock.sec + 1e-9 * msg.clock.nanosec

    def _on_outcome(self, msg: Any) -> None:
        try:
            outcome = json.loads(msg.data)
        except (ValueError, TypeError):
            outcome = {'status': str(msg.data)}
        if not isinstance(outcome, dict):
            outcome = {'status': str(outcome)}
        self.outcome = outcome
        self.status = outcome_status(outcome)

    def _on_diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            name = status.name.lower()
            if 'perception' in name:
                self.perception_diag = values
                try:
                    last = float(values.get('compute_ms_last', 'nan'))
                    if int(values.get('frames_processed', '0')) > 0 and last == last:
                        self.perception_ms.append(last)
                except ValueError:
                    pass
            elif 'planner' in name or 'mpc' in name:
                self.planner_diag = values

    def spin_for(self, seconds: float) -> None:
        """Process callbacks for about ``seconds`` [s]."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=min(0.05, seconds))

    def subscribed_by(self, topic: str, node_name: str) -> bool:
        """True when ``node_name`` has a subscription on ``topic`` (graph discovery)."""
        try:
            infos = self.node.get_subscriptions_info_by_topic(topic)
        except Exception:  # noqa: BLE001 - graph queries can fail while shutting down
            return False
        return any(info.node_name == node_name for info in infos)

    def publishers_of(self, topic: str) -> int:
        """Publisher count of ``topic``."""
        return self.node.count_publishers(topic)

    def close(self) -> None:
        """Destroy the node and shut our rclpy context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


# ----------------------------------------------------------------------------- the run

def default_bag_name(scenario: str, now: datetime | None = None) -> str:
    """``demo_<map>_<YYYYmmdd-HHMMSS>`` (the scenario's file stem when it is a path)."""
    stem = Path(scenario).stem if scenario.endswith('.yaml') else scenario
    return f'demo_{stem}_{(now or datetime.now()).strftime("%Y%m%d-%H%M%S")}'


def _log(options: DemoOptions, text: str) -> None:
    if not options.quiet:
        print(text, flush=True)


def _sim_parameters(options: DemoOptions) -> dict[str, Any]:
    # start_delay_s: after the planner appears the sim waits this long (wall) before t runs,
    # so the recorder has discovered /cmd_force and /ellipses by the first frame.
    params: dict[str, Any] = {'scenario': options.scenario, 'publish_clock': True,
                              'wait_for_subscribers': True, 'stop_on_outcome': True,
                              'ready_topic': '/ellipses', 'start_delay_s': SIM_START_DELAY_S,
                              'lockstep': options.lockstep}
    if options.lidar:
        params['sensing_mode'] = 'lidar'
    if options.real_time_factor > 0:
        params['real_time_factor'] = options.real_time_factor
    params.update(options.sim_overrides)
    return params


def _wait_recorder(watcher: _Watcher, graph: ProcessGraph, topics: tuple[str, ...],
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


def _warn_if_late(watcher: _Watcher, options: DemoOptions, topic: str) -> None:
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
    watcher = _Watcher()
    graph = ProcessGraph(domain_id=int(env['ROS_DOMAIN_ID']), log_dir=log_dir,
                         grace_s=options.grace_s)
    _log(options, f'demo: {options.scenario}, ROS_DOMAIN_ID={graph.domain_id}, node logs in '
                  f'{log_dir}')
    try:
        if options.record:
            Path(options.out_dir).mkdir(parents=True, exist_ok=True)
            recorder_params: dict[str, Any] = {'bag_path': str(bag_path)}
            if options.record_topics:
                recorder_params['topics'] = list(options.record_topics)
            graph.start('bag_recorder', parameters=recorder_params, use_sim_time=False)
            result.bag_path = bag_path
        graph.start('perception_node')
        graph.start('sim_world_node', parameters=_sim_parameters(options))
        if options.record:
            gate = tuple(t for t in GATE_TOPICS
                         if not options.record_topics or t in options.record_topics)
            if not _wait_recorder(watcher, graph, gate, options.startup_timeout_s):
                _log(options, 'demo: warning: the recorder did not subscribe in time; the bag '
                              'may miss the first frames')
        graph.start('planner_node', parameters={'log_period': 1.0})
        if options.record and (not options.record_topics or '/cmd_force' in options.record_topics):
            _warn_if_late(watcher, options, '/cmd_force')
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
    for proc in graph.processes:
        if proc.name == 'planner_node' and proc.log_path is not None and proc.log_path.exists():
            result.mpc_windows = planner_log_windows(proc.log_path.read_text(errors='replace'))
    if result.error:
        for proc in graph.processes:
            tail = proc.log_tail(12)
            if tail:
                _log(options, f'--- {proc.name} (exit {proc.returncode}) ---\n{tail}')
    if options.record and bag_path.exists():
        try:
            from ellipsoid_tools.bag_tools import loop_timing
            result.loop_timing = loop_timing(bag_path).summary()
        except Exception as error:  # noqa: BLE001 - a measurement must not hide the outcome
            _log(options, f'demo: could not time the loop: {type(error).__name__}: {error}')
    if options.record and options.png and bag_path.exists():
        try:
            from ellipsoid_tools.run_plot import plot_bag
            result.png_path = plot_bag(bag_path, bag_path.with_suffix('.png'))
        except Exception as error:  # noqa: BLE001 - a figure must not hide the outcome
            _log(options, f'demo: could not draw the figure: {type(error).__name__}: {error}')
    result.wall_s = time.monotonic() - started
    return result


def _wait_outcome(watcher: _Watcher, graph: ProcessGraph, started: float,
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


# ----------------------------------------------------------------------------- report

_MPC_SUMMARY = re.compile(r'MPC (\d+) solves: median ([\d.]+) ms, p95 ([\d.]+) ms')


def planner_log_windows(log_text: str) -> list[tuple[int, float, float]]:
    """``(solves, median ms, p95 ms)`` of each periodic summary line in a planner log.

    ``planner_node`` publishes no ``/diagnostics``; it logs one such line per ``log_period``.
    """
    return [(int(n), float(med), float(p95)) for n, med, p95 in _MPC_SUMMARY.findall(log_text)]


def mpc_ms_from_windows(windows: list[tuple[int, float, float]]
                        ) -> tuple[int, float, float] | None:
    """Solves, solve-weighted median-of-windows and the largest window p95 [ms]."""
    if not windows:
        return None
    total = sum(w[0] for w in windows)
    ordered = sorted(windows, key=lambda w: w[1])
    acc, median = 0, ordered[-1][1]
    for n, med, _ in ordered:
        acc += n
        if acc >= total / 2:
            median = med
            break
    return total, median, max(w[2] for w in windows)


def _float(values: dict[str, Any], *keys: str) -> float | None:
    for key in keys:
        if key in values:
            try:
                return float(values[key])
            except (TypeError, ValueError):
                continue
    return None


def _p95(samples: list[float]) -> float | None:
    if not samples:
        return None
    ordered = sorted(samples)
    return ordered[min(len(ordered) - 1, int(round(0.95 * (len(ordered) - 1))))]


def loop_summary(outcome: dict[str, Any]) -> str:
    """How fast the loop ran (sim time / wall time) and, in lockstep, how often it waited."""
    t, wall = _float(outcome, 't'), _float(outcome, 'wall_s')
    if t is None or not wall:
        return ''
    text = (f'{"lockstep" if outcome.get("lockstep") else "free run"}, {t / wall:.2f}x real '
            f'time ({t:.2f} s sim in {wall:.2f} s wall)')
    if outcome.get('lockstep'):
        text += (f', {int(outcome.get("lockstep_timeouts", 0))} lockstep timeouts, '
                 f'{float(outcome.get("lockstep_wait_s", 0.0)):.2f} s waiting for answers')
    return text


def format_report(result: DemoResult, options: DemoOptions) -> str:
    """The lines the demo prints at the end."""
    o = result.outcome
    lines = [f'outcome: {result.status}' + (f' ({result.error})' if result.error else '')]
    t_goal = _float(o, 'time_to_goal_s', 'time_to_goal', 'sim_time_s', 't', 'time_s')
    clearance = _float(o, 'min_clearance_m', 'min_clearance')
    if t_goal is not None:
        lines.append(f'  time to goal: {t_goal:.2f} s (sim time)' if result.reached
                     else f'  episode time: {t_goal:.2f} s (sim time)')
    if clearance is not None:
        lines.append(f'  min clearance: {clearance:.3f} m')
    loop = loop_summary(o)
    if loop:
        lines.append(f'  loop: {loop}')
    if result.loop_timing:
        lines.append(f'  loop in the bag: {result.loop_timing}')
    extra = {k: v for k, v in o.items() if k not in ('status',)}
    if extra:
        lines.append(f'  sim outcome: {json.dumps(extra, default=str)}')
    pd = result.perception_diag
    if pd:
        med = _float(pd, 'compute_ms_median')
        p95 = _float(pd, 'compute_ms_p95')
        p95_text = f', p95 {p95:.1f}' if p95 is not None else ''
        sampled = _p95(result.perception_ms)
        if p95 is None and sampled is not None:
            p95_text = (f', p95 {sampled:.1f} (of {len(result.perception_ms)} once-a-second '
                        'samples of the last frame)')
        lines.append(f'  perception (last /diagnostics): '
                     f'{pd.get("frames_processed", "?")} frames, '
                     f'{pd.get("clouds_skipped", "?")} clouds skipped, ms median '
                     f'{med if med is not None else float("nan"):.1f}{p95_text} '
                     f'(method {pd.get("method", "?")})')
    else:
        lines.append('  perception: no /diagnostics received')
    qd = result.planner_diag
    mpc = mpc_ms_from_windows(result.mpc_windows)
    if mpc is not None and not qd:
        lines.append(f'  MPC: {mpc[0]} solves (planner log), ms median {mpc[1]:.1f}, '
                     f'p95 {mpc[2]:.1f} (median of the log windows, largest window p95)')
    elif qd:
        med = _float(qd, 'solve_ms_median', 'mpc_ms_median', 'compute_ms_median')
        p95 = _float(qd, 'solve_ms_p95', 'mpc_ms_p95', 'compute_ms_p95')
        solves = qd.get('solves', qd.get('solves_total', '?'))
        lines.append(f'  MPC: {solves} solves, ms median '
                     f'{med if med is not None else float("nan"):.1f}'
                     + (f', p95 {p95:.1f}' if p95 is not None else ''))
    else:
        lines.append('  MPC: no planner /diagnostics received')
    if result.bag_path is not None:
        lines.append(f'  bag: {result.bag_path}')
    if result.png_path is not None:
        lines.append(f'  figure: {result.png_path}')
    lines.append(f'  node exit codes: {result.exit_codes}; wall {result.wall_s:.1f} s; '
                 f'logs {result.log_dir}')
    return '\n'.join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``ellipsoid-nav demo``."""
    parser.add_argument('--map', default='map-5', dest='scenario',
                        help='scenario name (map-1 .. map-5) or a scenario YAML (default '
                             '%(default)s)')
    parser.add_argument('--out', default=str(REPO_ROOT / 'bags'),
                        help='directory of the bag and the PNG (default: bags/)')
    parser.add_argument('--bag-name', default='',
                        help='bag directory name (default demo_<map>_<timestamp>)')
    parser.add_argument('--timeout-s', type=float, default=180.0,
                        help='wall-clock limit of the whole demo [s]')
    parser.add_argument('--no-record', action='store_true', help='do not start the recorder')
    parser.add_argument('--lidar', action='store_true',
                        help="the sim's ray-cast lidar instead of the map's points")
    parser.add_argument('--real-time-factor', type=float, default=DEMO_REAL_TIME_FACTOR,
                        help='sim seconds per wall second (default %(default)s; 0 = the value '
                             'in config/sim_world.yaml)')
    parser.add_argument('--free-run', action='store_true',
                        help='do not run the sim in lockstep: it steps on its wall timer whether '
                             'or not perception and planner have answered (a real-time test; '
                             'outcomes then depend on machine speed, try --real-time-factor 0.5)')
    parser.add_argument('--no-png', action='store_true', help='do not draw the figure')


def run(args: argparse.Namespace) -> int:
    """Run ``ellipsoid-nav demo``; exit code 0 when the vehicle reached the goal."""
    options = DemoOptions(scenario=args.scenario, out_dir=Path(args.out),
                          bag_name=args.bag_name, record=not args.no_record, lidar=args.lidar,
                          timeout_s=args.timeout_s, real_time_factor=args.real_time_factor,
                          lockstep=not args.free_run, png=not args.no_png)
    result = run_demo(options)
    print(format_report(result, options))
    return 0 if result.reached else 1


if __name__ == '__main__':
    parser = argparse.ArgumentParser(prog='ellipsoid-nav demo')
    add_arguments(parser)
    sys.exit(run(parser.parse_args()))
