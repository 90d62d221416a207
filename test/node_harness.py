"""Nodes under test: one in a private rclpy context spun in a thread, or a node process."""
from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
import subprocess
import sys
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


def start_sim(*params: str) -> subprocess.Popen:
    """Start ``sim_world_node`` as a process with ``-p`` parameters (``name:=value``)."""
    script = Path(sys.executable).parent / 'sim_world_node'
    command = ([str(script)] if script.exists()
               else [sys.executable, '-m', 'ellipsoid_nav.sim_world_node'])
    args = ['--ros-args']
    for param in params:
        args += ['-p', param]
    return subprocess.Popen(command + args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
