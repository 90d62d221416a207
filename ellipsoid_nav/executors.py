"""The executor a node's ``executor_threads`` parameter asks for.

1 thread (the nodes' default) is a ``SingleThreadedExecutor``: callbacks run one after the
other, a message arriving during a long callback waits in its (reliable or keep-last) queue.
More threads give a ``MultiThreadedExecutor``, where the nodes' separate callback groups let
inputs run during a solve or a frame. rclpy's multi-threaded executor keeps re-waking while a
mutually exclusive group is busy (ros2/rclpy#1223, #1452); measured in the lockstep demo on
Map-5 (2 cores) it made perception's stages ~2x slower and cost the loop 35 % of its rate, so
the default is one thread.
"""
from __future__ import annotations

from rclpy.context import Context
from rclpy.executors import Executor, MultiThreadedExecutor, SingleThreadedExecutor


def make_executor(threads: int, context: Context | None = None) -> Executor:
    """Return a single-threaded executor for ``threads <= 1``, else a multi-threaded one."""
    if threads <= 1:
        return SingleThreadedExecutor(context=context)
    return MultiThreadedExecutor(num_threads=int(threads), context=context)
