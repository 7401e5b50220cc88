"""Scenario files: load and validate into typed objects (one source of truth for every node).

A scenario is YAML (``yaml.safe_load`` only) with the top-level sections ``scenario``,
``reference``, ``controller``, ``observers``, ``graph``, ``vessels`` and optionally ``faults``
(:mod:`vessel_formation.faults`); see
``config/paper_formation.yaml`` for the documented example. Every error names the file, the
dotted field and the value; nothing is run before the whole file has validated.
"""
from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from vessel_formation.actuators import ActuatorConfig, actuators_from_config
from vessel_formation.control import (
    LineReference,
    PidGains,
    pid_gains_from_config,
    reference_from_config,
)
from vessel_formation.disturbances import Disturbance, disturbance_from_config, sup_norm
from vessel_formation.environment import (
    EnvironmentConfig,
    environment_from_config,
    vessel_environment,
)
from vessel_formation.errors import ConfigError
from vessel_formation.faults import Faults, faults_from_config
from vessel_formation.graph import CommGraph, graph_from_config
from vessel_formation.models import VesselModel, model_from_config, model_to_config
from vessel_formation.observers import (
    GainsFile,
    Method,
    ObserverMethod,
    TsmoGains,
    gains_from_config,
    gains_to_config,
    parse_method,
    read_gains_file,
)
from vessel_formation.validate import (
    as_bool,
    as_float,
    as_int,
    as_mapping,
    as_str,
    as_vector,
    check_keys,
    load_yaml_text,
    read_text_file,
)

NAME_CHARS = set('abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_')


@dataclass(frozen=True)
class VesselSpec:
    """One vessel of a scenario: model, initial state, disturbance, slot and observer."""

    name: str
    model: VesselModel
    eta0: np.ndarray            # x [m], y [m], psi [rad] (world frame)
    nu0: np.ndarray             # u, v [m/s], r [rad/s] (body frame)
    offset: np.ndarray          # desired slot [m, m, 0] from the formation centre (world frame)
    disturbance: Disturbance
    disturbance_bound: float    # pi_i of Assumption 1 [N] (given, or sampled sup ||tau_d||)
    observer: Method            # a built-in ObserverMethod or a plugin's name
    gains: Any                  # TsmoGains | EcdoGains | FtdoGains | a plugin's gains
    bound_given: bool = True    # False: disturbance_bound was sampled over the run's duration


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. ``warnings`` holds non-fatal findings (e.g. ke2 below pi_i)."""

    name: str
    source: str | None
    duration_s: float
    rate_hz: float
    substeps: int
    lag_compensation: bool
    tol_n: float
    ss_start_s: float
    reference: LineReference
    controller: PidGains
    graph: CommGraph
    vessels: Mapping[str, VesselSpec]
    observer_gains: Mapping[Method, Any]      # an ObserverGains: defaults for unlisted names
    default_observer: Method
    faults: Faults = field(default_factory=Faults)
    warnings: tuple[str, ...] = field(default=())
    #: sea state (docs/sea_state.md); None: calm water, as before issue 12
    environment: EnvironmentConfig | None = None
    #: thrusters; None: the commanded wrench is applied exactly
    actuators: ActuatorConfig | None = None

    @property
    def at_sea(self) -> bool:
        """True with an environment or actuators (the simulator then publishes the truth)."""
        return self.environment is not None or self.actuators is not None

    def has_actuators(self, vessel: str) -> bool:
        return self.actuators is not None and vessel in self.actuators.vessels

    def observer_uses_applied(self, vessel: str) -> bool:
        return self.has_actuators(vessel) and self.actuators.observer_input.value == 'applied'

    @property
    def period_ns(self) -> int:
        """Sample period [ns] (exact: the rate is validated to divide 1 s in whole ns)."""
        return round(1e9 / self.rate_hz)

    @property
    def n_steps(self) -> int:
        """Number of sample intervals; the run has n_steps + 1 samples, t = 0 ... duration."""
        return round(self.duration_s * 1e9) // self.period_ns

    @property
    def offsets(self) -> dict[str, np.ndarray]:
        return {v: s.offset for v, s in self.vessels.items()}

    def with_overrides(self, *, duration_s: float | None = None, rate_hz: float | None = None,
                       observer: str | None = None, gains: Mapping[str, Any] | None = None,
                       feedforward: bool | None = None,
                       lag_compensation: bool | None = None,
                       velocity_noise_std: Any = None) -> Scenario:
        """A copy with run settings changed (as ``simulate --duration/--rate/--observer``);
        ``velocity_noise_std`` [m/s, m/s, rad/s] replaces ``faults.velocity_noise_std``."""
        out = self
        if velocity_noise_std is not None:
            std = as_vector(velocity_noise_std, '--velocity-noise')
            if np.any(std < 0):
                raise ConfigError('--velocity-noise', 'must be >= 0 on every axis',
                                  value=std.tolist())
            out = replace(out, faults=replace(out.faults, velocity_noise_std=std))
        if duration_s is not None:
            out = replace(out, duration_s=_duration(duration_s, '--duration'))
            kills = [k for k in out.faults.kill if k.at_s > out.duration_s]
            if kills:
                raise ConfigError('--duration', f'shorter than faults.kill at_s = '
                                  f'{kills[0].at_s:g} s of {kills[0].node}', value=duration_s)
            out = replace(out, vessels={  # a sampled bound must cover the new duration
                name: spec if spec.bound_given else replace(
                    spec, disturbance_bound=sup_norm(spec.disturbance, out.duration_s))
                for name, spec in out.vessels.items()})
        if rate_hz is not None:
            out = replace(out, rate_hz=_rate(rate_hz, '--rate'))
        if lag_compensation is not None:
            out = replace(out, lag_compensation=bool(lag_compensation))
        if feedforward is not None:
            out = replace(out, controller=replace(out.controller, feedforward=feedforward))
        if observer is not None or gains:
            vessels = {}
            for name, spec in out.vessels.items():
                method = parse_method(observer, '--observer') if observer else spec.observer
                base = (gains_to_config(out.observer_gains[method]) if observer
                        else gains_to_config(spec.gains))
                base.update(gains or {})
                vessels[name] = replace(spec, observer=method,
                                        gains=gains_from_config(method, base, '--param'))
            out = replace(out, vessels=vessels)
        return replace(out, warnings=tuple(_ke2_warnings(out.vessels))
                       + (out.actuators.warnings if out.actuators else ()))

    def to_config(self) -> dict[str, Any]:
        """The effective scenario as plain data (written into every bag)."""
        return {
            'scenario': {'name': self.name, 'duration_s': self.duration_s,
                         'rate_hz': self.rate_hz, 'substeps': self.substeps,
                         'lag_compensation': self.lag_compensation,
                         'metrics': {'tol_n': self.tol_n, 'ss_start_s': self.ss_start_s}},
            'reference': self.reference.to_config(),
            'controller': self.controller.to_config(),
            'observers': {'default': self.default_observer.value,
                          **{m.value: gains_to_config(g)
                             for m, g in self.observer_gains.items()}},
            'graph': self.graph.to_config(),
            **({'environment': self.environment.to_config()} if self.environment else {}),
            **({'actuators': self.actuators.to_config()} if self.actuators else {}),
            'vessels': {
                name: {
                    'model': model_to_config(s.model, particulars=self.at_sea),
                    'initial': {'x_m': float(s.eta0[0]), 'y_m': float(s.eta0[1]),
                                'psi_deg': math.degrees(float(s.eta0[2])),
                                'nu': s.nu0.tolist()},
                    'offset_m': s.offset[:2].tolist(),
                    'disturbance': s.disturbance.to_config(),
                    'disturbance_bound': s.disturbance_bound,
                    'observer': {'method': s.observer.value, **gains_to_config(s.gains)},
                } for name, s in self.vessels.items()},
            **({'faults': self.faults.to_config()} if self.faults.active else {}),
        }

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_config(), sort_keys=False)


# ---------------------------------------------------------------------------- validation

def _duration(value: Any, fld: str) -> float:
    return as_float(value, fld, min_value=0.0, strict_min=True)


def _rate(value: Any, fld: str) -> float:
    rate = as_float(value, fld, min_value=0.0, strict_min=True)
    period = 1e9 / rate
    if abs(period - round(period)) > 1e-6 or round(period) < 1:
        raise ConfigError(fld, 'the sample period 1/rate must be a whole number of '
                          'nanoseconds (e.g. 10, 20, 50, 100, 200, 1000 Hz)', value=value)
    return rate


def _ke2_warnings(vessels: Mapping[str, VesselSpec]) -> list[str]:
    out = []
    for name, spec in vessels.items():
        if isinstance(spec.gains, TsmoGains) and spec.gains.ke2 < spec.disturbance_bound:
            out.append(f'vessels.{name}.observer.ke2 = {spec.gains.ke2:g} is below the '
                       f'disturbance bound pi = {spec.disturbance_bound:g} N (Assumption 1: '
                       f'convergence is only guaranteed for ke2 >= pi)')
    return out


class ObserverGains(dict):
    """Gains per observer name; a registered name that is not listed gives its defaults
    (without being added, so the scenario written back lists what it listed)."""

    def __missing__(self, method: Any) -> Any:
        m = parse_method(method, 'observers')
        if m is not method and dict.__contains__(self, m):    # 'tsmo' -> ObserverMethod.TSMO
            return dict.__getitem__(self, m)
        return gains_from_config(m, None, f'observers.{m.value}')


def _observer_section(cfg: Any, source: str | None
                      ) -> tuple[Method, ObserverGains, GainsFile | None]:
    """``observers``: ``default`` (a name), gains per observer name (the built-ins always,
    plugins when listed) and ``tuned`` (a gains file written by ``tune``, relative to the
    scenario file)."""
    cfg = dict(as_mapping(cfg, 'observers'))
    default = parse_method(cfg.pop('default', 'tsmo'), 'observers.default')
    tuned = None
    if 'tuned' in cfg:
        path = Path(as_str(cfg.pop('tuned'), 'observers.tuned')).expanduser()
        if not path.is_absolute() and source:
            path = Path(source).parent / path
        tuned = read_gains_file(path, field='observers.tuned')
    gains = ObserverGains()
    for m in ObserverMethod:
        gains[m] = gains_from_config(m, cfg.pop(m.value, None), f'observers.{m.value}')
    for name, value in cfg.items():     # plugin observers (an unknown name lists the valid)
        m = parse_method(name, f'observers.{name}')
        gains[m] = gains_from_config(m, value, f'observers.{name}')
    return default, gains, tuned


def _vessel(name: str, cfg: Any, *, duration_s: float, source: str | None,
            default_observer: Method, observer_gains: Mapping[Method, Any],
            tuned: GainsFile | None = None) -> VesselSpec:
    where = f'vessels.{name}'
    if not name or name[0].isdigit() or not set(name) <= NAME_CHARS:
        raise ConfigError(where, 'vessel names must be ROS name tokens ([A-Za-z][A-Za-z0-9_]*)',
                          value=name)
    cfg = as_mapping(cfg, where)
    check_keys(cfg, where, required=('model', 'initial', 'offset_m', 'disturbance'),
               optional=('disturbance_bound', 'observer'))
    model = model_from_config(cfg['model'], field=f'{where}.model', source=source)
    init = as_mapping(cfg['initial'], f'{where}.initial')
    check_keys(init, f'{where}.initial', required=('x_m', 'y_m', 'psi_deg'), optional=('nu',))
    eta0 = np.array([as_float(init['x_m'], f'{where}.initial.x_m'),
                     as_float(init['y_m'], f'{where}.initial.y_m'),
                     math.radians(as_float(init['psi_deg'], f'{where}.initial.psi_deg'))])
    nu0 = as_vector(init.get('nu', [0.0, 0.0, 0.0]), f'{where}.initial.nu')
    off = as_vector(cfg['offset_m'], f'{where}.offset_m', 2)
    disturbance = disturbance_from_config(cfg['disturbance'], field=f'{where}.disturbance')
    if 'disturbance_bound' in cfg:
        bound = as_float(cfg['disturbance_bound'], f'{where}.disturbance_bound',
                         min_value=0.0)
    else:
        bound = sup_norm(disturbance, duration_s)
    # the tuned gains (observers.tuned) replace the section's gains of that observer here
    mine = tuned.vessels.get(name) if tuned is not None else None
    obs = cfg.get('observer', tuned.method.value if mine is not None and tuned is not None
                  else default_observer.value)

    def base_gains(m: Method) -> Any:
        return mine if mine is not None and tuned is not None and m == tuned.method \
            else observer_gains[m]
    if isinstance(obs, str):
        method = parse_method(obs, f'{where}.observer')
        gains = base_gains(method)
    else:
        obs = dict(as_mapping(obs, f'{where}.observer'))
        if 'method' not in obs:
            raise ConfigError(f'{where}.observer.method', 'missing required field')
        method = parse_method(obs.pop('method'), f'{where}.observer.method')
        merged = {**gains_to_config(base_gains(method)), **obs}
        gains = gains_from_config(method, merged, f'{where}.observer')
    return VesselSpec(name=name, model=model, eta0=eta0, nu0=nu0,
                      offset=np.array([off[0], off[1], 0.0]), disturbance=disturbance,
                      disturbance_bound=bound, observer=method, gains=gains,
                      bound_given='disturbance_bound' in cfg)


def scenario_from_config(cfg: Any, *, source: str | None = None) -> Scenario:
    """Validate a parsed scenario mapping; ConfigErrors name ``source``."""
    try:
        return _scenario_from_config(cfg, source)
    except ConfigError as err:
        if source is None or err.source:
            raise
        raise err.with_source(source) from err


def _scenario_from_config(cfg: Any, source: str | None) -> Scenario:
    cfg = as_mapping(cfg, '(top level)')
    check_keys(cfg, '', required=('scenario', 'reference', 'controller', 'graph', 'vessels'),
               optional=('observers', 'faults', 'environment', 'actuators'))
    run = as_mapping(cfg['scenario'], 'scenario')
    check_keys(run, 'scenario', required=('name', 'duration_s', 'rate_hz'),
               optional=('substeps', 'lag_compensation', 'metrics'))
    duration_s = _duration(run['duration_s'], 'scenario.duration_s')
    metrics = as_mapping(run.get('metrics', {}), 'scenario.metrics')
    check_keys(metrics, 'scenario.metrics', optional=('tol_n', 'ss_start_s'))
    default_obs, observer_gains, tuned = _observer_section(cfg.get('observers', {}), source)
    vessels_cfg = as_mapping(cfg['vessels'], 'vessels')
    if not vessels_cfg:
        raise ConfigError('vessels', 'must name at least one vessel', value={})
    if tuned is not None:
        unknown = sorted(set(tuned.vessels) - {str(v) for v in vessels_cfg})
        if unknown:
            raise ConfigError('observers.tuned', f'{tuned.source}: names vessels the scenario '
                              f'does not have: {", ".join(unknown)}', value=unknown)
    vessels = {str(name): _vessel(str(name), v, duration_s=duration_s, source=source,
                                  default_observer=default_obs, observer_gains=observer_gains,
                                  tuned=tuned)
               for name, v in vessels_cfg.items()}
    scenario = Scenario(
        name=as_str(run['name'], 'scenario.name'),
        source=source,
        duration_s=duration_s,
        rate_hz=_rate(run['rate_hz'], 'scenario.rate_hz'),
        substeps=as_int(run.get('substeps', 4), 'scenario.substeps', min_value=1),
        lag_compensation=as_bool(run.get('lag_compensation', True),
                                 'scenario.lag_compensation'),
        tol_n=as_float(metrics.get('tol_n', 1e-3), 'scenario.metrics.tol_n',
                       min_value=0.0, strict_min=True),
        ss_start_s=as_float(metrics.get('ss_start_s', 10.0), 'scenario.metrics.ss_start_s',
                            min_value=0.0),
        reference=reference_from_config(cfg['reference']),
        controller=pid_gains_from_config(cfg['controller']),
        graph=graph_from_config(cfg['graph'], vessels),
        vessels=vessels,
        observer_gains=observer_gains,
        default_observer=default_obs,
        faults=faults_from_config(cfg.get('faults', {}), vessels, duration_s),
    )
    extra: list[str] = []
    if cfg.get('environment') is not None:
        env = environment_from_config(cfg['environment'], vessels)
        for name, spec in vessels.items():          # every vessel at sea needs a hull
            vessel_environment(spec.model, spec.model.hull, env, name, scenario.period_ns / 1e9)
        scenario = replace(scenario, environment=env)
    if cfg.get('actuators') is not None:
        act = actuators_from_config(cfg['actuators'],
                                    {name: spec.model for name, spec in vessels.items()})
        scenario = replace(scenario, actuators=act)
        extra += list(act.warnings)
    return replace(scenario, warnings=tuple(_ke2_warnings(vessels)) + tuple(extra))


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file (a regular UTF-8 file of at most
    ``validate.MAX_YAML_BYTES`` bytes; see :func:`validate.read_text_file`)."""
    path = Path(path)
    text = read_text_file(path, what='scenario')
    return scenario_from_yaml(text, source=str(path))


def scenario_from_yaml(text: str, *, source: str | None = None) -> Scenario:
    """Parse YAML text (safe loader: no Python tags, no alias bombs, no duplicate keys; see
    :func:`validate.load_yaml_text`) and validate it."""
    cfg = load_yaml_text(text, source=source)
    return scenario_from_config(copy.deepcopy(cfg), source=source)
