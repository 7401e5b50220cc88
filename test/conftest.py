"""Shared fixtures: an rclpy context on a ROS domain of its own, spin-until helpers.

Every test that touches DDS reserves a free domain id with ``domain_coordinator`` (so parallel
test runs on one machine never see each other) and keeps discovery on this machine.
"""
from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'


@pytest.fixture
def ros_domain() -> Iterator[int]:
    """A ROS domain id reserved for this test."""
    import domain_coordinator

    with domain_coordinator.domain_id() as domain:
        yield int(domain)


@pytest.fixture
def ros_context(ros_domain: int) -> Iterator[Any]:
    """A private, initialised rclpy Context on the test's own domain; shut down afterwards."""
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    try:
        yield ctx
    finally:
        ctx.try_shutdown()


def spin_until(executor: Any, condition: Callable[[], bool], timeout_s: float) -> bool:
    """Spin ``executor`` until ``condition()`` holds or ``timeout_s`` (wall) passes."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        executor.spin_once(timeout_sec=0.05)
    return condition()
