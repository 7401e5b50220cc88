"""``main()`` of every node: init, spin until the node finishes, clean Jazzy shutdown."""
from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

from vessel_formation.nodes.base import EXIT_BAD_PARAMETER, StartupError

EXIT_INTERRUPTED = 130


def spin_until_finished(node: Any, executor: Any | None = None,
                        deadline_s: float | None = None) -> None:
    """Spin ``node`` until its ``finished`` flag is set (or the context shuts down)."""
    own = executor is None
    executor = executor or SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        while not node.finished and node.context.ok():
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.remove_node(node)
        if own:
            executor.shutdown()


def run_node(factory: Callable[[], Any], args: Sequence[str] | None = None) -> int:
    """Create the node, spin it to completion, return its exit status."""
    rclpy.init(args=args)
    node = None
    try:
        node = factory()
        spin_until_finished(node)
        if node.exit_code is None:        # stopped from outside (SIGINT/SIGTERM)
            return EXIT_INTERRUPTED
        return int(node.exit_code)
    except StartupError as err:
        print(f'error: {err}', file=sys.stderr)
        return EXIT_BAD_PARAMETER
    except (KeyboardInterrupt, ExternalShutdownException):
        return EXIT_INTERRUPTED
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
