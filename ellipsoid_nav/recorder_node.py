"""
``bag_recorder``: record topics into a rosbag2 MCAP bag, like ``ros2 bag record`` (DESIGN §6).

- Topics are discovered, not assumed: a timer looks for each wanted topic in the graph and
  subscribes once a publisher is there, with the type the graph reports.
- Subscriptions are raw (serialized CDR bytes go straight into the bag, no decode/encode) and
  their QoS is adapted to the publishers' offers the way rosbag2 does: reliable only if every
  publisher is reliable, transient local only if every publisher is (so latched ``/goal_pose``
  and ``/sim/outcome`` are recorded even when published before we subscribed).
- The publishers' offered QoS goes into ``offered_qos_profiles`` so ``ros2 bag play`` offers
  the same.
- The recording itself (receive-time queue, writing, flushing, closing, the full-disk stop that
  exits with code 1) is :class:`ellipsoid_nav.bag.recording.Recording`, without ROS; this node
  only wires it: parameters, discovery, subscriptions, timers and logging. SIGINT and SIGTERM
  (rclpy's signal handlers shut the context down) end the spin; ``destroy_node`` closes the bag
  and writes ``metadata.yaml``.
"""
from __future__ import annotations

from functools import partial
from pathlib import Path
import sys
import time

from ellipsoid_nav.bag import message_class, qos_profile_to_dict
from ellipsoid_nav.bag.recording import default_bag_path, LogLine, RecorderConfig, Recording
from ellipsoid_nav.bag.writer import BagDiskFullError
from ellipsoid_nav.ros_params import declare_config
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def adapted_qos(offers: list[QoSProfile], depth: int) -> QoSProfile:
    """Return the subscription QoS that matches every offer (rosbag2's adapt_request_to_offers)."""
    reliable = bool(offers) and all(
        o.reliability == ReliabilityPolicy.RELIABLE for o in offers)
    transient = bool(offers) and all(
        o.durability == DurabilityPolicy.TRANSIENT_LOCAL for o in offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE)


class BagRecorder(Node):
    """Record the configured topics into one MCAP bag until shut down."""

    def __init__(self) -> None:
        super().__init__('bag_recorder')
        self.config = declare_config(self, RecorderConfig)
        self.bag_path = Path(self.config.bag_path) if self.config.bag_path \
            else default_bag_path()
        self.recording = Recording(self.bag_path, self.config, self._warn_rejected)
        self._recorded: dict[str, object] = {}
        self._unusable: set[str] = set()
        self.create_timer(self.config.discovery_period_s, self._discover)
        self.create_timer(self.config.write_period_s, self._write_pending)
        self.create_timer(self.config.flush_period_s, self._flush)
        self.get_logger().info(
            f'recording {len(self.config.topics)} topics into {self.bag_path} '
            f'(log time: {self.config.log_time_source} clock)')

    def _receive_time_ns(self) -> int:
        if self.config.log_time_source == 'node':
            return self.get_clock().now().nanoseconds
        return time.time_ns()

    def _on_message(self, topic: str, data: bytes) -> None:
        self.recording.queue(topic, data, self._receive_time_ns())

    def _warn_rejected(self, text: str) -> None:
        self.get_logger().warning(text, throttle_duration_sec=5.0)

    @property
    def stopped(self) -> bool:
        """Tell whether recording stopped on a full disk (the bag is closed then)."""
        return self.recording.stopped

    def _log_closing(self, lines: list[LogLine]) -> None:
        """Log what closing the bag said; after a signal the context is gone: no /rosout."""
        logger = rclpy.logging.get_logger(self.get_name())
        for level, text in lines:
            getattr(logger, level)(text)

    def _discover(self) -> None:
        """Subscribe to each wanted topic that now has a publisher."""
        try:
            self._subscribe_new_topics()
        except BagDiskFullError as error:    # registering a channel writes to the file
            self._log_closing(self.recording.stop_on_full_disk(error))

    def _subscribe_new_topics(self) -> None:
        if self.stopped:
            return
        graph = dict(self.get_topic_names_and_types())
        for topic in self.config.topics:
            if topic in self._recorded or topic in self._unusable or topic not in graph:
                continue
            types = graph[topic]
            if len(types) > 1:
                self.get_logger().warning(f'{topic} has several types {types}; using {types[0]}',
                                          throttle_duration_sec=10.0)
            type_name = types[0]
            cls = message_class(type_name)
            if cls is None:
                self._unusable.add(topic)
                self.get_logger().warning(f'not recording {topic}: type {type_name} is not '
                                          'installed here')
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue  # only subscribers so far: wait, so the QoS can match the publisher
            offers = [p.qos_profile for p in publishers]
            self.recording.add_topic(topic, type_name, [qos_profile_to_dict(q) for q in offers])
            self._recorded[topic] = self.create_subscription(
                cls, topic, partial(self._on_message, topic),
                adapted_qos(offers, self.config.queue_depth), raw=True)
            self.get_logger().info(f'recording {topic} [{type_name}]')

    def _write_pending(self) -> None:
        """Move queued messages into the bag (the writer flushes every flush_period_s)."""
        self._log_closing(self.recording.write_pending())

    def _flush(self) -> None:
        self._log_closing(self.recording.flush())

    def close_bag(self) -> None:
        """Write what is queued, finish the MCAP and write ``metadata.yaml`` (idempotent)."""
        self._log_closing(self.recording.close())

    def destroy_node(self) -> None:
        """Close the bag first, so a shutdown by signal still leaves a complete bag."""
        self.close_bag()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """
    Run the recorder until SIGINT/SIGTERM or a full disk; the bag is closed in ``finally``.

    Returns 1 (no traceback) when the parameters are invalid, the bag directory is taken or
    cannot be written, or the disk filled up (the bag is closed with what it holds).
    """
    rclpy.init(args=args)
    node = None
    exit_code = 0
    try:
        node = BagRecorder()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and not node.stopped:
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (FileExistsError, ValueError, OSError) as error:
        rclpy.logging.get_logger('bag_recorder').fatal(f'cannot record: {error}')
        exit_code = 1
    finally:
        if node is not None:
            node.destroy_node()
            exit_code = 1 if node.stopped else exit_code
        rclpy.try_shutdown()
    return exit_code


if __name__ == '__main__':
    sys.exit(main())
