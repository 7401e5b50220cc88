"""Communication graph of the formation: who hears whom, with which weight.

``a_ij > 0`` means vessel i receives vessel j's odometry (a directed edge j -> i). The leader
is pinned to the reference path; every follower must be reachable from the leader along
directed edges, otherwise it has no information about where the formation is.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from vessel_formation.errors import ConfigError
from vessel_formation.validate import as_float, as_mapping, as_str, check_keys
from vessel_formation.wire.names import ODOM, topic


@dataclass(frozen=True)
class CommGraph:
    """Directed, weighted communication graph over the scenario's vessels."""

    vessels: tuple[str, ...]
    leader: str
    weights: Mapping[str, Mapping[str, float]]   # weights[i][j] = a_ij (i hears j)

    def neighbours(self, vessel: str) -> dict[str, float]:
        """The vessels that ``vessel`` hears, with their weights a_ij (insertion ordered)."""
        return dict(self.weights.get(vessel, {}))

    def reference_gain(self, vessel: str) -> float:
        """Pinning gain b_i to the reference path: 1 for the leader, 0 for followers."""
        return 1.0 if vessel == self.leader else 0.0

    def odom_topics(self, vessel: str) -> list[str]:
        """The other vessels' odometry topics that ``vessel``'s controller subscribes to."""
        return [topic(j, ODOM) for j in self.neighbours(vessel)]

    def to_config(self) -> dict[str, Any]:
        """Plain form, as written in scenario files."""
        return {'leader': self.leader,
                'neighbours': {i: dict(w) for i, w in self.weights.items() if w}}


def _reachable_from(leader: str, weights: Mapping[str, Mapping[str, float]],
                    vessels: Iterable[str]) -> set[str]:
    hears_me: dict[str, list[str]] = {v: [] for v in vessels}
    for i, row in weights.items():
        for j in row:
            hears_me[j].append(i)
    seen = {leader}
    stack = [leader]
    while stack:
        j = stack.pop()
        for i in hears_me[j]:
            if i not in seen:
                seen.add(i)
                stack.append(i)
    return seen


def graph_from_config(cfg: Any, vessels: Iterable[str], field: str = 'graph') -> CommGraph:
    """Validate ``{leader: NAME, neighbours: {i: {j: a_ij, ...}, ...}}`` against ``vessels``."""
    names = tuple(vessels)
    cfg = as_mapping(cfg, field)
    check_keys(cfg, field, required=('leader',), optional=('neighbours',))
    leader = as_str(cfg['leader'], f'{field}.leader', choices=names)
    raw = cfg.get('neighbours') or {}
    raw = as_mapping(raw, f'{field}.neighbours')
    weights: dict[str, dict[str, float]] = {v: {} for v in names}
    for i, row in raw.items():
        where = f'{field}.neighbours.{i}'
        if i not in names:
            raise ConfigError(where, f'unknown vessel; the scenario has {list(names)}', value=i)
        row = as_mapping(row, where)
        for j, w in row.items():
            if j not in names:
                raise ConfigError(f'{where}.{j}',
                                  f'unknown vessel; the scenario has {list(names)}', value=j)
            if j == i:
                raise ConfigError(f'{where}.{j}', 'a vessel cannot hear itself', value=j)
            weights[i][j] = as_float(w, f'{where}.{j}', min_value=0.0, strict_min=True)
    reached = _reachable_from(leader, weights, names)
    for v in names:
        if v not in reached:
            raise ConfigError(f'{field}.neighbours.{v}',
                              f'follower has no path from the leader {leader!r}: it hears '
                              f'{sorted(weights[v]) or "nobody"}')
    return CommGraph(vessels=names, leader=leader, weights=weights)
