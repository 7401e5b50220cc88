"""``observer``: the vessel's disturbance observer (parameter ``method``: any observer of the
core). Subscribes ``/<v>/odom`` and ``/<v>/control_wrench``; publishes
``/<v>/disturbance_estimate``."""
from __future__ import annotations

import sys
from dataclasses import fields
from typing import Any

from vessel_formation.errors import ConfigError
from vessel_formation.lockstep import ObserverEngine
from vessel_formation.nodes.base import EngineNode, StartupError, override_gains
from vessel_formation.nodes.runner import run_node
from vessel_formation.observers import GAINS_CLASS, OBSERVER_NAMES, parse_method
from vessel_formation.scenario import Scenario

GAIN_TEXT = {
    'ke1': 'linear gain ke1 [N per m/s]', 'ke2': 'switching gain ke2 [N] (>= pi_i)',
    'ke3': 'terminal gain ke3', 'p': 'odd numerator p of p/q', 'q': 'odd denominator q > p',
    'eps': 'boundary layer eps [m/s] of the smooth laws', 'k0': 'ECDO gain k0 [1/s]',
    'L': 'FTDO bound L [N/s] on |d tau_d/dt|', 'lambda0': 'FTDO gain lambda0',
    'lambda1': 'FTDO gain lambda1',
}


class ObserverNode(EngineNode):
    ENGINE = ObserverEngine
    NODE_NAME = 'observer'

    def configure(self, scenario: Scenario) -> Scenario:
        spec = scenario.vessels[self.vessel]
        method = self._param('method', spec.observer.value,
                             f'observer: one of {", ".join(OBSERVER_NAMES)}')
        try:
            m = parse_method(method, 'method')
        except ConfigError as err:
            raise StartupError(f'parameter {err}') from err
        base = spec.gains if m == spec.observer else scenario.observer_gains[m]
        gains = {f.name: self._param(f.name, getattr(base, f.name), GAIN_TEXT[f.name])
                 for f in fields(GAINS_CLASS[m])}
        try:
            return override_gains(scenario, self.vessel, m.value, gains)
        except ConfigError as err:
            raise StartupError(f'parameter {err}') from err


def main(args: Any = None) -> int:
    return run_node(lambda: ObserverNode(), args)


if __name__ == '__main__':
    sys.exit(main())
