"""One node under test and a peer node in a private rclpy context, spun in a thread."""
from __future__ import annotations

from contextlib import contextmanager
import threading
from typing import Any, Callable, Iterator

import rclpy
from rclpy.executors import SingleThreadedExecutor


@contextmanager
def spinning(make_node: Callable[[Any], Any], peer_name: str) -> Iterator[tuple[Any, Any, Any]]:
    """Yield ``(node, peer, executor)``; the executor spins in a thread until teardown."""
    context = rclpy.Context()
    rclpy.init(context=context)
    node = peer = executor = spinner = None
    try:
        node = make_node(context)
        peer = rclpy.create_node(peer_name, context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        executor.add_node(peer)
        spinner = threading.Thread(target=executor.spin, daemon=True)
        spinner.start()
        yield node, peer, executor
    finally:
        if executor is not None:
            executor.shutdown()
        if spinner is not None:
            spinner.join(timeout=5.0)
        for each in (node, peer):
            if each is not None:
                each.destroy_node()
        rclpy.try_shutdown(context=context)
