"""
The executor a node's ``executor_threads`` parameter asks for.

1 thread (the nodes' default) is a ``SingleThreadedExecutor``: callbacks run one after the
other, a message arriving during a long callback waits in its (reliable or keep-last) queue.
More threads give a ``MultiThreadedExecutor``, where the nodes' separate callback groups let
inputs run during a solve or a frame. rclpy's multi-threaded executor keeps re-waking while a
mutually exclusive group is busy (ros2/rclpy#1223, #1452); measured in the lockstep demo on
Map-5 (2 cores) it made perception's stages ~2x slower and cost the loop 35 % of its rate, so
the default is one thread.
"""
from __future__ import annotations

from typing import Callable, TypeVar

import rclpy
from rclpy.context import Context
from rclpy.executors import (Executor, ExternalShutdownException, MultiThreadedExecutor,
                             SingleThreadedExecutor)
from rclpy.node import Node

N = TypeVar('N', bound=Node)


def make_executor(threads: int, context: Context | None = None) -> Executor:
    """Return a single-threaded executor for ``threads <= 1``, else a multi-threaded one."""
    if threads <= 1:
        return SingleThreadedExecutor(context=context)
    return MultiThreadedExecutor(num_threads=int(threads), context=context)


def spin_node(make_node: Callable[[], N], threads_of: Callable[[N], int],
              args: list[str] | None = None) -> None:
    """
    Run the Jazzy ``main()`` of a node whose executor is chosen by one of its parameters.

    ``rclpy.init`` (not a context manager in Jazzy), build the node, spin it on
    ``make_executor(threads_of(node))`` until Ctrl-C or an external shutdown, then destroy
    the executor and the node and shut rclpy down, whatever happened.
    """
    rclpy.init(args=args)
    node = None
    executor = None
    try:
        node = make_node()
        executor = make_executor(threads_of(node))
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
