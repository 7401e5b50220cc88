"""``observer``: the vessel's disturbance observer (parameter ``method``: any observer of the
core). Subscribes ``/<v>/odom`` and ``/<v>/control_wrench``; publishes
``/<v>/disturbance_estimate``."""
from __future__ import annotations

import sys
from typing import Any

from vessel_formation.errors import ConfigError, ObserverFailure
from vessel_formation.lockstep import ObserverEngine
from vessel_formation.nodes.base import EngineNode, StartupError, override_gains
from vessel_formation.nodes.runner import run_node
from vessel_formation.observers import (
    gain_info,
    gains_class,
    gains_to_config,
    observer_names,
    parse_method,
    read_gains_file,
)
from vessel_formation.scenario import Scenario

#: exit status of an observer node whose (plugin) observer failed during the run
EXIT_OBSERVER_FAILED = 2


class ObserverNode(EngineNode):
    ENGINE = ObserverEngine
    NODE_NAME = 'observer'

    def configure(self, scenario: Scenario) -> Scenario:
        spec = scenario.vessels[self.vessel]
        tuned = self._param('gains_file', '', 'a gains file written by `tune` (docs/tuning.md)'
                            ': this vessel\'s observer and gains from it; empty: none')
        try:
            if tuned:
                file = read_gains_file(tuned, field='gains_file')
                if self.vessel not in file.vessels:
                    raise ConfigError('gains_file', f'{tuned}: has no gains for vessel '
                                      f'{self.vessel} (it has {", ".join(file.vessels)})')
                scenario = override_gains(scenario, self.vessel, file.method.value,
                                          gains_to_config(file.vessels[self.vessel]))
                spec = scenario.vessels[self.vessel]
            method = self._param('method', spec.observer.value,
                                 f'observer: one of {", ".join(observer_names())}')
            m = parse_method(method, 'method')
            base = spec.gains if m == spec.observer else scenario.observer_gains[m]
            infos = gain_info(gains_class(m))
        except ConfigError as err:
            raise StartupError(f'parameter {err}') from err
        gains = {g.name: self._param(g.name, getattr(base, g.name), g.text) for g in infos}
        try:
            return override_gains(scenario, self.vessel, m.value, gains)
        except ConfigError as err:
            raise StartupError(f'parameter {err}') from err


def main(args: Any = None) -> int:
    try:
        return run_node(lambda: ObserverNode(), args)
    except ObserverFailure as err:          # a plugin raised or returned NaN: stop, say why
        print(f'error: observer stopped: {err}', file=sys.stderr)
        return EXIT_OBSERVER_FAILED


if __name__ == '__main__':
    sys.exit(main())
