"""
Shared harness of the fault-injection tests (``test/test_faults_*.py``, issue 12).

The node under test is a REAL process: its console script from the venv, started with
``--ros-args -p ...`` by :mod:`ellipsoid_tools.process_graph` on this run's ``ROS_DOMAIN_ID``
(set by conftest, DDS on loopback). The test plays the rest of the graph from one rclpy node
(:class:`Peer`) whose executor spins in a background thread. Every wait is a condition with a
timeout that fails at once, with the node's log, when the process under test died.

:class:`PlannerLoop` closes the loop round a ``planner_node`` process in lockstep on ``/clock``:
each period the test publishes the odometry (and perception's ``/ellipses``, unless the fault
removes them) stamped ``t``, then ``/clock = t``, waits for the ``/cmd_force`` stamped ``t`` and
integrates a point mass under that force for one period, measuring the clearance to the TRUE
obstacles (discs that move in the test, whatever the planner was told). A loaded machine
changes the wall time a run takes, not its outcome.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from pathlib import Path
import threading
import time
from typing import Callable, Iterable, Sequence

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from ellipsoid_common.track import Track
from ellipsoid_nav import qos
from ellipsoid_nav.ellipse_array import encode_tracks
from ellipsoid_nav.nav_conversions import (goal_to_pose_stamped, stamp_to_seconds,
                                           state_to_odometry, wrench_stamped_to_force)
from ellipsoid_tools.process_graph import NodeProcess, ProcessGraph, stop_processes
from geometry_msgs.msg import PoseStamped, WrenchStamped
from nav_msgs.msg import Odometry
import numpy as np
from rcl_interfaces.srv import GetParameters, SetParameters
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter, parameter_value_to_python
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray

STARTUP_TIMEOUT_S = 30.0     # a node process up, matched and ready [s] (discovery takes 1-3 s)
ANSWER_TIMEOUT_S = 5.0       # wall time the planner may take to answer one period [s]
DT = 0.05                    # control period = sensor period of the graph [s]
U_MAX = 20.0                 # force bound per axis of the point mass (the sim's) [N]
V_MAX = 20.0                 # speed bound per axis [m/s]
VEHICLE_RADIUS = 0.2         # the vehicle disc [m] (DESIGN §7)
SUBSTEPS = 10                # clearance samples per period
DIAGNOSTICS_SLACK_S = 0.05   # a /diagnostics this long after a run's end has all its counts [s]


class NodeDied(AssertionError):
    """The process under test exited while a test waited on it."""


def check_alive(processes: Iterable[NodeProcess]) -> None:
    """Raise :class:`NodeDied` with the log tail of the first process that has exited."""
    for proc in processes:
        if not proc.running:
            raise NodeDied(f'{proc.name} exited with code {proc.returncode}:\n'
                           f'{proc.log_tail(30)}')


def wait_for(condition: Callable[[], bool], timeout_s: float,
             watch: Sequence[NodeProcess] = (), every: Callable[[], None] | None = None,
             period_s: float = 0.1) -> bool:
    """
    Poll ``condition`` until it holds or ``timeout_s`` passes; return whether it held.

    ``every`` (e.g. a re-publish) runs every ``period_s``; a process of ``watch`` that exits
    raises :class:`NodeDied` at once instead of waiting for the timeout.
    """
    deadline = time.monotonic() + timeout_s
    next_action = 0.0
    while time.monotonic() < deadline:
        check_alive(watch)
        if condition():
            return True
        if every is not None and time.monotonic() >= next_action:
            every()
            next_action = time.monotonic() + period_s
        time.sleep(0.005)
    return condition()


def start_graph(log_dir: Path, use_sim_time: bool) -> ProcessGraph:
    """Return a process graph on this run's domain (conftest) that logs into ``log_dir``."""
    return ProcessGraph(log_dir=log_dir, use_sim_time=use_sim_time, grace_s=3.0)


def seconds_msg(seconds: float) -> Time:
    """Return a stamp for ``seconds`` rounded to the nanosecond (exact for lockstep times)."""
    nanoseconds = int(round(seconds * 1e9))
    return Time(sec=nanoseconds // 10**9, nanosec=nanoseconds % 10**9)


def count(values: dict[str, str], key: str) -> int:
    """Return the diagnostics counter ``key`` as an int (-1 when it is missing)."""
    value = values.get(key, '')
    return int(value) if value.lstrip('-').isdigit() else -1


class Peer:
    """
    The test's side of the graph: one rclpy node in a private context, spun in a thread.

    Subscriptions made with :meth:`record` keep ``(wall time [s], message)`` pairs.
    """

    def __init__(self, name: str) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.lock = threading.Lock()
        self.received: dict[str, list] = {}
        self.record('/diagnostics', DiagnosticArray, qos.reliable(50))
        self._thread = threading.Thread(target=self.executor.spin, daemon=True)
        self._thread.start()

    def record(self, topic: str, kind: type, profile,
               callback: Callable[[object], None] | None = None) -> list:
        """Subscribe to ``topic``; return the list of ``(wall [s], msg)`` it fills."""
        store = self.received.setdefault(topic, [])

        def keep(msg) -> None:
            with self.lock:
                store.append((time.monotonic(), msg))
            if callback is not None:
                callback(msg)

        self.node.create_subscription(kind, topic, keep, profile)
        return store

    def messages(self, topic: str) -> list:
        """Return a copy of what ``topic`` received so far (``(wall, msg)`` pairs)."""
        with self.lock:
            return list(self.received.get(topic, []))

    def diagnostics(self, status_part: str, after: float = -math.inf) -> dict[str, str]:
        """
        Return the values of the newest ``/diagnostics`` status whose name has the part.

        :param after: only a message received after this wall time [s] counts ({} if none).
        """
        for wall, msg in reversed(self.messages('/diagnostics')):
            if wall <= after:
                break
            for status in msg.status:
                if status_part in status.name:
                    return {kv.key: kv.value for kv in status.values}
        return {}

    def wait_diagnostics(self, status_part: str, after: float,
                         watch: Sequence[NodeProcess] = (), timeout_s: float = 5.0
                         ) -> dict[str, str]:
        """Wait for a ``/diagnostics`` status received after wall time ``after``; return it."""
        assert wait_for(lambda: bool(self.diagnostics(status_part, after)), timeout_s, watch), \
            f'no /diagnostics of {status_part!r} for {timeout_s} s'
        return self.diagnostics(status_part, after)

    def wait_counter(self, status_part: str, key: str, watch: Sequence[NodeProcess] = (),
                     timeout_s: float = 5.0, minimum: int = 1) -> dict[str, str]:
        """
        Wait until the diagnostics counter ``key`` is at least ``minimum``; return the values.

        :raises AssertionError: naming the key and the last values seen, on timeout.
        """
        def reached() -> bool:
            return count(self.diagnostics(status_part), key) >= minimum

        if not wait_for(reached, timeout_s, watch):
            raise AssertionError(f'/diagnostics of {status_part!r}: {key} never reached '
                                 f'{minimum}; last values {self.diagnostics(status_part)}')
        return self.diagnostics(status_part)

    def call(self, service_type, name: str, request, watch: Sequence[NodeProcess] = (),
             timeout_s: float = 10.0):
        """Call a service of a node under test and return the response."""
        client = self.node.create_client(service_type, name)
        try:
            assert wait_for(client.service_is_ready, timeout_s, watch), f'no service {name}'
            future = client.call_async(request)
            assert wait_for(future.done, timeout_s, watch), f'{name} did not answer'
            return future.result()
        finally:
            self.node.destroy_client(client)

    def set_parameters(self, node_name: str, parameters: Sequence[Parameter],
                       watch: Sequence[NodeProcess] = ()) -> list:
        """Set parameters one call each, as ``ros2 param set`` does; return the results."""
        results = []
        for parameter in parameters:
            request = SetParameters.Request(parameters=[parameter.to_parameter_msg()])
            results.append(self.call(SetParameters, f'/{node_name}/set_parameters', request,
                                     watch).results[0])
        return results

    def get_parameter(self, node_name: str, name: str, watch: Sequence[NodeProcess] = ()):
        """Return a parameter's value as Python (None when not set or not declared)."""
        response = self.call(GetParameters, f'/{node_name}/get_parameters',
                             GetParameters.Request(names=[name]), watch)
        return parameter_value_to_python(response.values[0]) if response.values else None

    def close(self) -> None:
        """Stop the executor thread and shut the private context down."""
        try:
            self.executor.shutdown()
            self._thread.join(timeout=5.0)
        finally:
            self.node.destroy_node()
            rclpy.try_shutdown(context=self.context)


# ----------------------------------------------------------------------------- planner loop

@dataclass(frozen=True)
class Disc:
    """
    A true obstacle: a disc at ``(x, y)`` [m] that moves at ``(vx, vy)`` [m/s] in between.

    It moves from ``start_t`` to ``stop_t`` [s of the run] and stands still before and after.
    """

    x: float
    y: float
    radius: float
    vx: float = 0.0
    vy: float = 0.0
    start_t: float = 0.0
    stop_t: float = math.inf

    def centre(self, t: float) -> np.ndarray:
        """Return the centre at run time ``t`` [m]."""
        moving = min(max(t, self.start_t), self.stop_t) - self.start_t
        return np.array([self.x + self.vx * moving, self.y + self.vy * moving])

    def velocity(self, t: float) -> np.ndarray:
        """Return the velocity at run time ``t`` [m/s]."""
        still = t < self.start_t or t >= self.stop_t
        return np.zeros(2) if still else np.array([self.vx, self.vy])

    def track(self, track_id: int, t: float, stamp: float, **changes: float) -> Track:
        """Return what a perfect perception reports of the disc at ``t``, with ``changes``."""
        cx, cy = self.centre(t)
        vx, vy = self.velocity(t)
        values = {'id': track_id, 'stamp': stamp, 'cx': float(cx), 'cy': float(cy),
                  'r1': self.radius, 'r2': self.radius, 'theta': 0.0, 'vx': float(vx),
                  'vy': float(vy), 'age': 10}
        values.update(changes)
        return Track(**values)


def perfect_perception(discs: Sequence[Disc]) -> Callable[[float, float], Float64MultiArray]:
    """Return an ``/ellipses`` source that reports every disc exactly (ids 1, 2, ...)."""
    def ellipses(t: float, stamp: float) -> Float64MultiArray:
        return encode_tracks([disc.track(i + 1, t, stamp) for i, disc in enumerate(discs)])
    return ellipses


@dataclass
class LoopRun:
    """What one lockstep run recorded, one entry per control period."""

    times: list[float] = field(default_factory=list)          # run time t_k [s]
    states: list[np.ndarray] = field(default_factory=list)    # state at t_k [m, m/s]
    forces: list[np.ndarray] = field(default_factory=list)    # the planner's force at t_k [N]
    latencies: list[float] = field(default_factory=list)      # /clock -> /cmd_force, wall [s]
    clearance: float = math.inf      # min over the run of gap - vehicle radius [m]
    clearance_t: float = math.nan    # when it occurred [s]

    def first_index(self, t: float) -> int:
        """Return the index of the first period at or after run time ``t``."""
        return next((i for i, tk in enumerate(self.times) if tk >= t - 1e-9), len(self.times))

    def describe(self) -> str:
        """Return a short trace for assertion messages."""
        rows = [f'clearance {self.clearance:+.3f} m at t = {self.clearance_t:.2f} s; '
                f'latency max {max(self.latencies, default=0.0) * 1e3:.0f} ms']
        step = max(1, len(self.times) // 12)
        for i in range(0, len(self.times), step):
            s, f = self.states[i], self.forces[i]
            rows.append(f't={self.times[i]:5.2f} p=({s[0]:6.2f},{s[1]:6.2f}) '
                        f'v=({s[2]:5.2f},{s[3]:5.2f}) F=({f[0]:6.2f},{f[1]:6.2f})')
        return '\n'.join(rows)


def integrate(state: np.ndarray, force: np.ndarray, dt: float) -> np.ndarray:
    """Advance ``[px, py, vx, vy]`` of a 1 kg point mass by ``dt`` under ``force`` (exact)."""
    force = np.clip(np.where(np.isfinite(force), force, 0.0), -U_MAX, U_MAX)
    p, v = state[0:2], state[2:4]
    return np.concatenate((p + v * dt + 0.5 * force * dt * dt,
                           np.clip(v + force * dt, -V_MAX, V_MAX)))


def clearance(position: np.ndarray, discs: Sequence[Disc], t: float) -> float:
    """Return the smallest gap between the vehicle disc and any disc at ``t`` [m]."""
    gaps = [float(np.hypot(*(position - d.centre(t)))) - d.radius - VEHICLE_RADIUS
            for d in discs]
    return min(gaps, default=math.inf)


class PlannerLoop:
    """
    A ``planner_node`` process in a lockstep closed loop with a point mass played by the test.

    The planner runs with ``use_sim_time``; the test owns ``/clock``, which only moves forward
    (across runs too, so one planner process serves many tests).
    """

    def __init__(self, peer: Peer, graph: ProcessGraph,
                 parameters: dict | None = None) -> None:
        self.peer = peer
        self.graph = graph
        # lockstep: the test applies each force from its period, so nothing is late and the
        # planner must not predict past its odometry (docs/design.md §5)
        self.parameters = {'latency_compensation': 'none', **(parameters or {})}
        self.planner: NodeProcess | None = None
        self.healthy = False         # False: the planner missed a period (busy, hung): restart
        self._ended = -math.inf      # wall time the last run ended [s]
        self._baseline: dict[str, str] = {}    # planner counters before the current run
        self.now_ns = 10 * 10**9              # sim time of the last /clock [ns]
        node = peer.node
        self.odom_pub = node.create_publisher(Odometry, '/odom', qos.reliable(10))
        self.ellipses_pub = node.create_publisher(Float64MultiArray, '/ellipses',
                                                  qos.reliable(5))
        self.goal_pub = node.create_publisher(PoseStamped, '/goal_pose', qos.latched())
        self.clock_pub = node.create_publisher(Clock, '/clock', qos.reliable(1))
        self._answers: dict[int, tuple[np.ndarray, float]] = {}
        self._answer_lock = threading.Lock()
        node.create_subscription(WrenchStamped, '/cmd_force', self._on_force, qos.reliable(50))

    # ------------------------------------------------------------ process
    @property
    def watch(self) -> list[NodeProcess]:
        """Return the processes every wait checks: the planner."""
        return [self.planner] if self.planner is not None else []

    def ensure_planner_restarted(self) -> bool:
        """Ensure a ready planner; return True when it had to be (re)started (counters 0)."""
        before = self.planner
        return self.ensure_planner() is not before

    def ensure_planner(self) -> NodeProcess:
        """
        Start the planner and wait until it is ready; again when a previous test left it dead.

        A planner that missed a period is still busy with that test's fault: it is stopped and
        started afresh, so one failing test cannot fail the next ones.
        """
        if self.planner is not None and self.planner.running and self.healthy:
            return self.planner
        if self.planner is not None and self.planner.running:
            stop_processes([self.planner], grace_s=2.0, term_grace_s=2.0)
        self.planner = self.graph.start('planner_node', parameters=self.parameters,
                                        use_sim_time=True)
        with self.peer.lock:
            self.peer.received['/diagnostics'].clear()

        def ready() -> bool:
            return (self.odom_pub.get_subscription_count() > 0
                    and self.ellipses_pub.get_subscription_count() > 0
                    and self.goal_pub.get_subscription_count() > 0
                    and self.clock_pub.get_subscription_count() > 0
                    and self.peer.node.count_publishers('/cmd_force') > 0
                    and self.peer.diagnostics('planner').get('solver_ready') == 'True')

        assert wait_for(ready, STARTUP_TIMEOUT_S, self.watch), \
            f'planner_node not ready:\n{self.planner.log_tail()}'
        self.healthy = True
        return self.planner

    def diagnostics(self) -> dict[str, str]:
        """Return the planner's first ``/diagnostics`` values sent after the last run ended."""
        return self.peer.wait_diagnostics('planner', self._ended + DIAGNOSTICS_SLACK_S,
                                          self.watch)

    def counter(self, key: str) -> dict[str, str]:
        """
        Assert that the planner counter ``key`` grew during the last run; return the values.

        Counters are cumulative: the baseline is the first ``/diagnostics`` sent after the run
        before (the planner does nothing between runs: ``/clock`` stands still).
        """
        values = self.diagnostics()
        before = max(count(self._baseline, key), 0)
        assert count(values, key) > before, \
            f'planner /diagnostics: {key} did not grow above {before}: {values}'
        return values

    # ------------------------------------------------------------ lockstep
    def _on_force(self, msg: WrenchStamped) -> None:
        stamp_ns = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        with self._answer_lock:
            self._answers[stamp_ns] = (wrench_stamped_to_force(msg), time.monotonic())

    def _answer(self, stamp_ns: int) -> tuple[np.ndarray, float] | None:
        with self._answer_lock:
            for key in (stamp_ns, stamp_ns - 1, stamp_ns + 1):   # float seconds round-trip
                if key in self._answers:
                    return self._answers[key]
        return None

    def step_clock(self) -> tuple[np.ndarray, float]:
        """Advance ``/clock`` by one period; return the planner's force and its latency [s]."""
        self.now_ns += int(round(DT * 1e9))
        stamp_ns = self.now_ns
        clock = Clock(clock=seconds_msg(stamp_ns * 1e-9))
        sent = time.monotonic()
        self.clock_pub.publish(clock)
        # /clock is best effort on the planner side: re-send the same time (no jump, so the
        # timer fires once) until the period is answered.
        answered = wait_for(lambda: self._answer(stamp_ns) is not None, ANSWER_TIMEOUT_S,
                            self.watch, every=lambda: self.clock_pub.publish(clock),
                            period_s=0.5)
        self.healthy = answered
        assert answered, (f'planner_node gave no /cmd_force for t = {stamp_ns * 1e-9:.2f} s '
                          f'within {ANSWER_TIMEOUT_S} s')
        force, arrived = self._answer(stamp_ns)
        return force, arrived - sent

    def publish_goal(self, goal: Sequence[float], frame_id: str = 'odom') -> None:
        """Publish the (latched) goal, stamped now."""
        self.goal_pub.publish(goal_to_pose_stamped(goal, seconds_msg(self.now_ns * 1e-9),
                                                   frame_id))

    def run(self, duration_s: float, start: Sequence[float], goal: Sequence[float],
            discs: Sequence[Disc],
            ellipses: Callable[[float, float], Float64MultiArray | None] | None = None,
            odometry: Callable[[float, float, np.ndarray], Odometry | None] | None = None,
            goal_frame: str = 'odom', hold_s: float = 0.25,
            until: Callable[[np.ndarray], bool] | None = None,
            give_up_latency_s: float = math.inf) -> LoopRun:
        """
        Close the loop for ``duration_s`` of sim time and return what happened.

        :param start: the vehicle's state ``[px, py, vx, vy]`` at run time 0.
        :param discs: the true obstacles (clearance is measured against these).
        :param ellipses: ``(t, stamp) -> /ellipses message or None`` (None = nothing sent
            this period); default: perfect perception of ``discs``.
        :param odometry: ``(t, stamp, state) -> Odometry or None``; default: the true state in
            ``odom`` -> ``base_link``.
        :param hold_s: before t = 0 the inputs flow but the vehicle is held at ``start``, so
            the goal and the first messages are in when it may move.
        :param until: stop early once this holds for the state.
        :param give_up_latency_s: stop early after a period that took longer (the assertion on
            latency fails anyway; the rest of the run would only cost wall time).
        """
        restarted = self.ensure_planner_restarted()
        self._baseline = {} if restarted else self.peer.wait_diagnostics(
            'planner', self._ended + DIAGNOSTICS_SLACK_S, self.watch)
        ellipses = ellipses or perfect_perception(discs)
        odometry = odometry or (lambda t, stamp, s: state_to_odometry(s, seconds_msg(stamp)))
        self.publish_goal(goal, goal_frame)
        state = np.asarray(start, dtype=float)
        run = LoopRun()
        n_hold = int(round(hold_s / DT))
        n_run = int(round(duration_s / DT))
        for k in range(-n_hold, n_run):
            t = k * DT
            stamp = (self.now_ns + int(round(DT * 1e9))) * 1e-9   # the coming /clock
            odom = odometry(t, stamp, state)
            if odom is not None:
                self.odom_pub.publish(odom)
            table = ellipses(t, stamp)
            if table is not None:
                self.ellipses_pub.publish(table)
            force, latency = self.step_clock()
            if k < 0:
                continue
            run.times.append(t)
            run.states.append(state.copy())
            run.forces.append(force)
            run.latencies.append(latency)
            for j in range(1, SUBSTEPS + 1):
                sub = integrate(state, force, DT * j / SUBSTEPS)
                gap = clearance(sub[0:2], discs, t + DT * j / SUBSTEPS)
                if gap < run.clearance:
                    run.clearance, run.clearance_t = gap, t + DT * j / SUBSTEPS
            state = integrate(state, force, DT)
            if (until is not None and until(state)) or latency > give_up_latency_s:
                break
        self._ended = time.monotonic()
        return run


def brakes_from(run: LoopRun, t_from: float, t_until: float = math.inf,
                min_speed: float = 0.05) -> list[str]:
    """
    Return the periods in ``[t_from, t_until)`` whose force does not brake (empty = all do).

    A brake opposes the velocity (``F . v < 0``) while the vehicle moves faster than
    ``min_speed``; once it is (almost) still, the force must be (almost) zero.
    """
    bad = []
    for i in range(run.first_index(t_from), run.first_index(t_until)):
        state, force = run.states[i], run.forces[i]
        speed = float(np.hypot(*state[2:4]))
        opposing = float(np.dot(force, state[2:4])) < 0.0
        if (speed > min_speed and not opposing) or (speed <= min_speed
                                                    and float(np.hypot(*force)) > 2.0):
            bad.append(f't={run.times[i]:.2f} v=({state[2]:.2f},{state[3]:.2f}) '
                       f'F=({force[0]:.2f},{force[1]:.2f})')
    return bad


def assert_clear(run: LoopRun, what: str = '') -> None:
    """Fail with the run's trace when the vehicle touched an obstacle (clearance < 0)."""
    if run.clearance < 0.0:
        raise AssertionError(f'{what}drove into an obstacle\n{run.describe()}')


def stamp_of(msg) -> float:
    """Return ``msg.header.stamp`` in seconds."""
    return stamp_to_seconds(msg.header.stamp)
