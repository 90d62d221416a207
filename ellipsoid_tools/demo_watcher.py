"""
The demo's own rclpy node: it watches the graph while ``ellipsoid-nav demo`` runs.

It reads the latched ``/sim/outcome`` (JSON), the nodes' ``/diagnostics`` and ``/clock``, and
answers graph questions (who subscribes to a topic, how many publish it) so the demo knows when
the recorder is ready and when the episode ended. It lives in a private rclpy ``Context``: the
demo may run inside a process (a test) that uses rclpy too.
"""
from __future__ import annotations

import json
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from ellipsoid_nav import qos
from ellipsoid_tools.run_measurements import diagnostic_role, status_values
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String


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


class DemoWatcher:
    """An rclpy node in the demo process: outcome, diagnostics, recorder subscriptions."""

    def __init__(self) -> None:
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
            values = status_values(status)
            role = diagnostic_role(status.name)
            if role == 'perception':
                self.perception_diag = values
                try:
                    last = float(values.get('compute_ms_last', 'nan'))
                    if int(values.get('frames_processed', '0')) > 0 and last == last:
                        self.perception_ms.append(last)
                except ValueError:
                    pass
            elif role == 'planner':
                self.planner_diag = values

    def spin_for(self, seconds: float) -> None:
        """Process callbacks for about ``seconds`` [s]."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=min(0.05, seconds))

    def subscribed_by(self, topic: str, node_name: str) -> bool:
        """Return True when ``node_name`` has a subscription on ``topic`` (graph discovery)."""
        try:
            infos = self.node.get_subscriptions_info_by_topic(topic)
        except Exception:  # noqa: BLE001 - graph queries can fail while shutting down
            return False
        return any(info.node_name == node_name for info in infos)

    def publishers_of(self, topic: str) -> int:
        """Return the publisher count of ``topic``."""
        return self.node.count_publishers(topic)

    def close(self) -> None:
        """Destroy the node and shut our rclpy context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
