"""``observer``: the vessel's disturbance observer (parameter ``method``: any observer of the
core). Subscribes ``/<v>/odom`` and ``/<v>/control_wrench``; publishes
``/<v>/disturbance_estimate``.

With the parameter ``scenario_file`` it is a node of the project's graph (:class:`ObserverNode`,
lock-step or real-time); without it, the observer on any vessel's own topics
(:class:`~vessel_formation.nodes.standalone_observer.StandaloneObserverNode`, parameter
``model``; docs/observer_on_your_vessel.md)."""
from __future__ import annotations

import sys
from typing import Any

from vessel_formation.errors import ConfigError
from vessel_formation.lockstep import ObserverEngine
from vessel_formation.nodes.base import (
    LEAN_NODE_KWARGS,
    TYPE_DESCRIPTION_PARAM,
    EngineNode,
    StartupError,
    override_gains,
)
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


def scenario_file_given(**kwargs: Any) -> bool:
    """Whether the node's ``scenario_file`` parameter is set (command line, params file or
    ``parameter_overrides``): read by a short-lived probe node of the same name, with no
    endpoints (parameters are bound to a node, so only a node can read them)."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    overrides = [Parameter(TYPE_DESCRIPTION_PARAM, value=False),
                 *(kwargs.pop('parameter_overrides', None) or [])]
    probe = Node(ObserverNode.NODE_NAME, **{**kwargs, **LEAN_NODE_KWARGS},
                 parameter_overrides=overrides)
    try:
        value = probe.declare_parameter('scenario_file', '').value
    except Exception as err:  # noqa: BLE001 -- a wrongly typed value: name the parameter
        raise StartupError(f'parameter scenario_file: {err}') from err
    finally:
        probe.destroy_node()
    return bool(value)


def make_observer_node(**kwargs: Any) -> Any:
    """The graph's observer with a ``scenario_file``, else the standalone one."""
    if scenario_file_given(**dict(kwargs)):
        return ObserverNode(**kwargs)
    from vessel_formation.nodes.standalone_observer import StandaloneObserverNode

    return StandaloneObserverNode(**kwargs)


def main(args: Any = None) -> int:
    return run_node(make_observer_node, args)


if __name__ == '__main__':
    sys.exit(main())
