"""``formation_controller``: the vessel's PID formation law. Subscribes its own
``/<v>/odom``, the odometry of exactly its graph neighbours, and with feed-forward its own
``/<v>/disturbance_estimate``; publishes ``/<v>/control_wrench``."""
from __future__ import annotations

import sys
from dataclasses import replace
from typing import Any

from vessel_formation.control import pid_gains_from_config
from vessel_formation.errors import ConfigError
from vessel_formation.lockstep import ControllerEngine
from vessel_formation.nodes.base import EngineNode, StartupError
from vessel_formation.nodes.runner import run_node
from vessel_formation.scenario import Scenario

GAIN_TEXT = {'kp': 'proportional gains on [x, y, psi] error [N/m, N/m, N m/rad]',
             'ki': 'integral gains [N/(m s), N/(m s), N m/(rad s)]',
             'kd': 'derivative gains [N s/m, N s/m, N m s/rad]',
             'tau_max': 'body-frame saturation [N, N, N m] (> 0)'}


class FormationControllerNode(EngineNode):
    ENGINE = ControllerEngine
    NODE_NAME = 'formation_controller'

    def configure(self, scenario: Scenario) -> Scenario:
        g = scenario.controller
        cfg: dict[str, Any] = {k: self._param(k, getattr(g, k).tolist(), text)
                               for k, text in GAIN_TEXT.items()}
        cfg['feedforward'] = g.feedforward     # run-level parameter, declared by the base
        try:
            gains = pid_gains_from_config(cfg, 'parameters')
        except ConfigError as err:
            raise StartupError(f'parameter {err}') from err
        return replace(scenario, controller=gains)


def main(args: Any = None) -> int:
    return run_node(lambda: FormationControllerNode(), args)


if __name__ == '__main__':
    sys.exit(main())
