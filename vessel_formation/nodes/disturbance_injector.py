"""``disturbance_injector``: publishes the vessel's true disturbance tau_d(t_k) on
``/<v>/disturbance_true``, one second of samples ahead of the odometry on ``/<v>/odom`` it
follows (tau_d is a known function of time; the simulator picks samples by stamp)."""
from __future__ import annotations

import sys
from typing import Any

from vessel_formation.lockstep import InjectorEngine
from vessel_formation.nodes.base import EngineNode
from vessel_formation.nodes.runner import run_node


class DisturbanceInjectorNode(EngineNode):
    ENGINE = InjectorEngine
    NODE_NAME = 'disturbance_injector'


def main(args: Any = None) -> int:
    return run_node(lambda: DisturbanceInjectorNode(), args)


if __name__ == '__main__':
    sys.exit(main())
