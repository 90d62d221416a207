"""
Fault injection on a real ``perception_node`` process (issue 12).

Degraded sensor input or bad parameters never silence the node and never make it publish a
non-finite row.

One perception process serves the file; the test publishes clouds and scans (best effort, as a
driver would) and records ``/ellipses`` and ``/diagnostics``. Rows of the issue's table:

- every cloud stamped zero, or every cloud with the same stamp -> answers, never silence;
- a LaserScan with 100 000 beams -> capped by ``max_points`` like a cloud, answered in time;
- parameters set to NaN / negative / an unknown value at run time or at start-up -> refused
  with the reason; the output stays finite.
"""
from __future__ import annotations

import math
import time

from ellipsoid_nav import qos
from ellipsoid_nav.ellipse_array import decode_table
from ellipsoid_nav.sensor_conversions import ranges_to_scan, xy_to_cloud
from ellipsoid_tools.process_graph import node_command, start_node, stop_processes
from fault_graph import count, Peer, seconds_msg, start_graph, STARTUP_TIMEOUT_S, wait_for
import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import LaserScan, PointCloud2
from std_msgs.msg import Float64MultiArray

MAX_POINTS = 2000       # the node's cap for this file (clouds and scans)
START_REFUSAL_S = 15.0  # a node refusing its parameters exits within this [s]
ANSWER_S = 1.5          # a capped frame is answered within this [s] (normal: ~0.1 s)


def two_bars() -> np.ndarray:
    """Two filled 0.4 m x 3 m bars, 6 m apart, 150 points each (deterministic) [m]."""
    rng = np.random.default_rng(7)
    bars = [np.column_stack((cx + rng.uniform(-0.2, 0.2, 150), rng.uniform(-1.5, 1.5, 150)))
            for cx in (-3.0, 3.0)]
    return np.vstack(bars)


class Perception:
    """The perception process, the test's peer node and what it received."""

    def __init__(self, graph, peer: Peer) -> None:
        self.graph, self.peer = graph, peer
        self.process = graph.start('perception_node', parameters={
            'use_scan': True, 'max_points': MAX_POINTS, 'diagnostics_period': 0.5},
            use_sim_time=False)
        self.cloud_pub = peer.node.create_publisher(PointCloud2, '/obstacles/points',
                                                    qos.sensor_data())
        self.scan_pub = peer.node.create_publisher(LaserScan, '/scan', qos.sensor_data())
        self.ellipses = peer.record('/ellipses', Float64MultiArray, qos.reliable(50))
        self.stamp_s = 100.0

    @property
    def watch(self) -> list:
        """Return the process every wait watches."""
        return [self.process]

    def next_stamp(self) -> float:
        """Return a fresh, increasing source stamp [s]."""
        self.stamp_s += 0.05
        return self.stamp_s

    def publish_cloud(self, stamp_s: float | None = None) -> None:
        """Publish the two bars in ``odom``, stamped ``stamp_s`` (default: a fresh stamp)."""
        stamp = self.next_stamp() if stamp_s is None else stamp_s
        self.cloud_pub.publish(xy_to_cloud(two_bars(), 'odom', seconds_msg(stamp)))

    def tables(self, start: int = 0) -> list[tuple[float, list[str], np.ndarray]]:
        """Return ``(wall, fields, rows)`` of the ``/ellipses`` received from index ``start``."""
        out = []
        for wall, msg in self.peer.messages('/ellipses')[start:]:
            fields, rows = decode_table(msg)
            out.append((wall, fields, rows))
        return out

    def baseline(self, key: str) -> int:
        """Return the perception counter ``key`` now (0 when missing)."""
        return max(count(self.peer.diagnostics('perception'), key), 0)

    def counter(self, key: str, before: int) -> dict[str, str]:
        """Wait until the perception counter ``key`` grew above ``before``."""
        return self.peer.wait_counter('perception', key, self.watch, minimum=before + 1)


@pytest.fixture(scope='module')
def perception(tmp_path_factory):
    """Yield a started, answering perception process for the whole module."""
    graph = start_graph(tmp_path_factory.mktemp('perception_faults'), use_sim_time=False)
    peer = Peer('perception_fault_peer')
    try:
        p = Perception(graph, peer)
        assert wait_for(lambda: p.cloud_pub.get_subscription_count() > 0
                        and p.scan_pub.get_subscription_count() > 0,
                        STARTUP_TIMEOUT_S, p.watch), 'perception_node never subscribed'
        # Answered (reliable /ellipses matched both ways, the core warmed up).
        assert wait_for(lambda: len(p.ellipses) > 0, STARTUP_TIMEOUT_S, p.watch,
                        every=p.publish_cloud, period_s=0.2), p.process.log_tail()
        yield p
    finally:
        graph.stop()
        peer.close()


def answers_to(perception: Perception, stamp_s: float | None, n_clouds: int) -> list:
    """Publish ``n_clouds`` clouds all stamped ``stamp_s``; return the answers to them."""
    start = len(perception.ellipses)
    for _ in range(n_clouds):
        perception.publish_cloud(stamp_s)
        wait_for(lambda: False, 0.1, perception.watch)     # 10 Hz, watching the process
    wait_for(lambda: len(perception.ellipses) - start >= n_clouds - 2, 2.0, perception.watch)
    return perception.tables(start)


def check_answers(tables: list, n_clouds: int, increasing: bool = False) -> None:
    """Assert most clouds got a finite, non-empty answer stamped non-zero (and increasing)."""
    answered = len(tables)
    assert answered >= n_clouds // 2, \
        f'/ellipses went silent: {answered} answers to {n_clouds} clouds'
    stamps = []
    for _, fields, rows in tables:
        assert rows.shape[0] > 0 and np.all(np.isfinite(rows)), rows
        stamps.append(float(rows[0, fields.index('stamp')]))
    assert min(stamps) > 0.0, stamps
    assert not increasing or bool(np.all(np.diff(stamps) > 0.0)), stamps


def test_clouds_all_stamped_zero_are_still_answered(perception):
    before = perception.baseline('stamps_replaced')
    tables = answers_to(perception, 0.0, 20)
    check_answers(tables, 20, increasing=True)
    perception.counter('stamps_replaced', before)


def test_clouds_all_with_the_same_stamp_are_still_answered(perception):
    before = perception.baseline('stamps_replaced')
    tables = answers_to(perception, perception.next_stamp(), 20)
    check_answers(tables, 20)
    perception.counter('stamps_replaced', before)


def big_scan(stamp_s: float, beams: int = 100_000) -> LaserScan:
    """Return a scan of ``beams`` readings in ``odom``: three arcs at 3 m, no return elsewhere."""
    increment = 2.0 * math.pi / beams
    angles = -math.pi + increment * np.arange(beams)
    ranges = np.full(beams, math.inf)
    for start in (-math.pi, -math.pi / 3.0, math.pi / 3.0):     # 3 arcs of 60 deg
        ranges[(angles >= start) & (angles < start + math.pi / 3.0)] = 3.0
    return ranges_to_scan(ranges, -math.pi, increment, 0.05, 10.0, 'odom', seconds_msg(stamp_s))


def test_scan_with_100000_beams_is_capped_and_answered_in_time(perception):
    p = perception
    before = p.baseline('points_capped')
    start = len(p.ellipses)
    sent: dict[float, float] = {}

    def publish() -> None:
        stamp = round(p.next_stamp(), 6)
        sent[stamp] = time.monotonic()
        p.scan_pub.publish(big_scan(stamp))

    def latencies() -> list[float]:
        out = []
        for wall, fields, rows in p.tables(start):
            if rows.shape[0]:
                stamp = round(float(rows[0, fields.index('stamp')]), 6)
                if stamp in sent:
                    out.append(wall - sent[stamp])
        return out

    wait_for(lambda: len(latencies()) >= 4, 8.0, p.watch, every=publish, period_s=0.5)
    answered = latencies()
    assert len(answered) >= 3 and max(answered) < ANSWER_S, \
        f'{len(sent)} scans of 100 000 beams sent, answers after {np.round(answered, 2)} s'
    p.counter('points_capped', before)


BAD_PARAMETERS = [
    ('mvee.min_semi_axis', math.nan), ('tracker.measurement_noise_pos', math.nan),
    ('odom_max_dt', math.nan), ('refinement.merge_threshold', math.nan),
    ('tracker.match_gate', -1.0), ('clustering.tol', math.nan),
    ('clustering.covariance_prior_scale', -1.0), ('tracker.max_missed_frames', -1),
    ('clustering.dbscan_eps', -0.5), ('clustering.weight_concentration_prior', math.nan),
    ('clustering.hierarchical_linkage', 'bogus'),
]


def test_bad_parameters_are_refused_at_run_time_and_output_stays_finite(perception):
    p = perception
    originals = {name: p.peer.get_parameter('perception_node', name, p.watch)
                 for name, _ in BAD_PARAMETERS}
    accepted = []
    try:
        for name, value in BAD_PARAMETERS:
            result = p.peer.set_parameters('perception_node', [Parameter(name, value=value)],
                                           p.watch)[0]
            if result.successful or name not in result.reason:
                accepted.append((name, value, result.reason))
        assert not accepted, f'accepted (or refused without naming it): {accepted}'
        for name, value in originals.items():
            assert p.peer.get_parameter('perception_node', name, p.watch) == value, name
        # Still answering, and never with a non-finite row.
        tables = answers_to(p, None, 10)
        check_answers(tables, 10, increasing=True)
    finally:
        for name, _, _ in accepted:
            p.peer.set_parameters('perception_node', [Parameter(name, value=originals[name])],
                                  p.watch)


@pytest.mark.parametrize('name,value', [('odom_max_dt', '.nan'),
                                        ('clustering.hierarchical_linkage', 'bogus')])
def test_bad_parameter_at_start_up_is_refused_with_the_reason(perception, tmp_path, name, value):
    """The node does not start on a bad value: it exits non-zero naming the parameter."""
    argv = node_command('perception_node', use_sim_time=False) + ['-p', f'{name}:={value}']
    proc = start_node('perception_bad_start', argv, perception.graph.env, tmp_path)
    try:
        wait_for(lambda: not proc.running, START_REFUSAL_S)
        running = proc.running
    finally:
        stop_processes([proc], grace_s=2.0)
    log = proc.log_tail(40)
    assert not running, f'perception_node started with {name} = {value}:\n{log}'
    assert proc.returncode not in (0, None) and name in log, log
