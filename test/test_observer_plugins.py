"""Observer registry: built-ins through the package's own entry points, plugins, bad plugins."""
from __future__ import annotations

import ast
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from vessel_formation import observers as obs
from vessel_formation.errors import ConfigError, ObserverFailure
from vessel_formation.models import preset
from vessel_formation.observers import (
    BUILTIN_ENTRY_POINTS,
    ObserverMethod,
    ObserverPlugin,
    ObserverRegistry,
    RegisteredObserver,
    gain,
    gain_info,
    gains_from_config,
    make_observer,
    parse_method,
)
from vessel_formation.scenario import scenario_from_yaml

ROOT = Path(__file__).resolve().parents[1]


def test_setup_py_registers_exactly_the_builtin_table() -> None:
    tree = ast.parse((ROOT / 'setup.py').read_text())
    table = next(ast.literal_eval(n.value) for n in ast.walk(tree) if isinstance(n, ast.Assign)
                 and any(getattr(t, 'id', '') == 'OBSERVERS' for t in n.targets))
    assert table == BUILTIN_ENTRY_POINTS
    assert set(table) == {m.value for m in ObserverMethod}


def test_builtins_come_from_the_installed_entry_points() -> None:
    reg = ObserverRegistry.discover()
    for name, ref in BUILTIN_ENTRY_POINTS.items():
        entry = reg.entries[name]
        assert entry.value == ref and entry.loader is not None     # a real entry point
        assert entry.distribution.replace('_', '-').lower() == 'vessel-formation'
        assert entry.builtin and entry.duplicates == ()
    assert reg.names()[:6] == tuple(m.value for m in ObserverMethod)


@pytest.mark.parametrize('name', list(BUILTIN_ENTRY_POINTS))
def test_builtin_gains_are_documented(name: str) -> None:
    plugin = obs.observer_plugin(name)
    infos = gain_info(plugin.gains_class)
    assert infos and all(i.description for i in infos)
    ranges = plugin.tune_ranges()
    assert ranges and set(ranges) <= {i.name for i in infos}
    assert parse_method(name) is ObserverMethod(name)


# ------------------------------------------------------------------ fake plugins

@dataclass(frozen=True)
class ToyGains:
    k: float = gain(2.0, unit='1/s', description='toy gain', minimum=0.0, strict=True,
                    tune=(0.1, 10.0))


class ToyObserver:
    """tau_hat = k * (nu - nu_prev), NaN when nu[0] > 1 (to test the checks)."""

    def __init__(self, model: Any, gains: ToyGains, *, lag_compensation: bool = True) -> None:
        self.gains = gains
        self.reset()

    def reset(self) -> None:
        self._nu = None
        self._est = np.zeros(3)

    @property
    def estimate(self) -> np.ndarray:
        return self._est.copy()

    def update(self, stamp_s: float, nu: np.ndarray, tau: np.ndarray) -> np.ndarray:
        nu = np.asarray(nu, dtype=float)
        if nu[0] > 2.0:
            raise RuntimeError('toy blew up')
        if self._nu is not None:
            self._est = self.gains.k * (nu - self._nu)
            if nu[0] > 1.0:
                self._est[0] = math.nan
        self._nu = nu
        return self._est.copy()


TOY = ObserverPlugin(ToyGains, ToyObserver, 'toy')


def _registry(monkeypatch: pytest.MonkeyPatch, **extra: RegisteredObserver) -> None:
    reg = ObserverRegistry.discover()
    reg.entries.update(extra)
    monkeypatch.setattr(obs, '_REGISTRY', reg)


def test_a_plugin_is_usable_by_name(monkeypatch: pytest.MonkeyPatch) -> None:
    _registry(monkeypatch, toy=RegisteredObserver('toy', 'toys:TOY', 'toy-dist',
                                                  loader=lambda: TOY))
    assert 'toy' in obs.observer_names()
    m = parse_method('toy')
    assert m == 'toy' and m.value == 'toy' and not isinstance(m, ObserverMethod)
    o = make_observer('toy', preset('cybership2'), {'k': 3.0})
    o.update(0.0, np.zeros(3), np.zeros(3))
    np.testing.assert_array_equal(o.update(0.1, np.array([0.5, 0, 0]), np.zeros(3)),
                                  [1.5, 0, 0])
    with pytest.raises(ObserverFailure, match="plugin 'toy'.*toy-dist.*non-finite"):
        o.update(0.2, np.array([1.5, 0, 0]), np.zeros(3))
    with pytest.raises(ObserverFailure, match="plugin 'toy'.*toy-dist.*RuntimeError: toy"):
        o.update(0.3, np.array([2.5, 0, 0]), np.zeros(3))


def test_plugin_in_a_scenario_observers_section(monkeypatch: pytest.MonkeyPatch) -> None:
    _registry(monkeypatch, toy=RegisteredObserver('toy', 'toys:TOY', 'toy-dist',
                                                  loader=lambda: TOY))
    text = (ROOT / 'config' / 'paper_formation.yaml').read_text()
    cfg = __import__('yaml').safe_load(text)
    cfg['observers']['toy'] = {'k': 4.0}
    cfg['observers']['default'] = 'toy'
    sc = scenario_from_yaml(__import__('yaml').safe_dump(cfg))
    assert all(s.observer == 'toy' and s.gains == ToyGains(4.0) for s in sc.vessels.values())
    assert sc.to_config()['observers']['toy'] == {'k': 4.0}
    cfg['observers']['toy'] = {'k': -1.0}
    with pytest.raises(ConfigError, match=r"observers\.toy\.k.*toy-dist"):
        scenario_from_yaml(__import__('yaml').safe_dump(cfg))


def test_plugin_import_failure_names_plugin_and_distribution(
        monkeypatch: pytest.MonkeyPatch) -> None:
    def broken() -> Any:
        raise ImportError('No module named toys')
    _registry(monkeypatch, toy=RegisteredObserver('toy', 'toys:TOY', 'toy-dist', loader=broken))
    with pytest.raises(ConfigError, match="plugin 'toy'.*toy-dist.*failed to import.*toys"):
        parse_method('toy')
    assert parse_method('tsmo') is ObserverMethod.TSMO          # the others still work


def test_not_a_plugin_object_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    _registry(monkeypatch, toy=RegisteredObserver('toy', 'toys:f', 'toy-dist',
                                                  loader=lambda: print))
    with pytest.raises(ConfigError, match="toy-dist.*not a vessel_formation"):
        parse_method('toy')


def test_undocumented_gains_are_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    @dataclass(frozen=True)
    class Bare:
        k: float = 1.0
    bad = ObserverPlugin(Bare, ToyObserver)
    _registry(monkeypatch, toy=RegisteredObserver('toy', 'toys:B', 'toy-dist',
                                                  loader=lambda: bad))
    with pytest.raises(ConfigError, match="toy-dist.*lacks a unit or a description"):
        parse_method('toy')


def test_a_name_registered_twice_is_an_error(monkeypatch: pytest.MonkeyPatch) -> None:
    reg = ObserverRegistry.discover()
    reg.entries['tsmo'].duplicates = ('evil-dist (evil:TSMO)',)
    monkeypatch.setattr(obs, '_REGISTRY', reg)
    with pytest.raises(ConfigError, match="'tsmo' is registered twice.*vessel.formation.*"
                                          "evil-dist"):
        parse_method('tsmo')


def test_invalid_gains_name_the_plugin(monkeypatch: pytest.MonkeyPatch) -> None:
    _registry(monkeypatch, toy=RegisteredObserver('toy', 'toys:TOY', 'toy-dist',
                                                  loader=lambda: TOY))
    for value in (-1.0, 'fast', math.nan):
        with pytest.raises(ConfigError, match="observer.k.*plugin 'toy'.*toy-dist"):
            gains_from_config('toy', {'k': value})
    with pytest.raises(ConfigError, match='unexpected|unknown'):
        gains_from_config('toy', {'kk': 1.0})
