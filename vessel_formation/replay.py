"""Replaying any bag into live nodes: what to play, and the plan of a standalone replay (no ROS).

:func:`play_messages` yields a bag's odometry, command and truth messages as recorded (the CDR
bytes unchanged: stamps, frames, covariances), in log-time order, each with the project topic
``/<vessel>/<role>`` it is played on; the topics it reads follow the same ``--topic
VESSEL:ROLE=TOPIC`` mapping as ``reestimate`` (:func:`vessel_formation.bag.topic_plan`). Any
bag rosbags reads will do (MCAP or sqlite3 storage, any stamps, held commands).

:func:`plan_standalone_replay` plans ``scripts/replay_reestimate.sh`` for such bags: per vessel
the parameters of a standalone ``observer`` (model, method, gains as ``reestimate`` picks them,
:func:`vessel_formation.reestimation.plan_reestimation`), and what the recorder must record
(every played topic and ``/<vessel>/disturbance_estimate``, with the message counts that make
the output complete) with the description ``reestimate`` would write, so that ``report`` reads
the output bag.
"""
from __future__ import annotations

import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import yaml

from vessel_formation.bag import RunBag, read_run_bag, topic_plan
from vessel_formation.errors import BagError, VesselFormationError
from vessel_formation.models import PRESETS, VesselModel, model_to_config
from vessel_formation.observers import GainsFile, gains_to_config
from vessel_formation.reestimation import plan_reestimation
from vessel_formation.wire.names import (
    CONTROL_WRENCH,
    DISTURBANCE_ESTIMATE,
    DISTURBANCE_TRUE,
    ODOM,
    ROLE_TYPES,
    topic,
)

__all__ = ['PLAY_ROLES', 'PlayItem', 'StandaloneReplay', 'play_messages',
           'plan_standalone_replay']

PLAY_ROLES = (ODOM, CONTROL_WRENCH, DISTURBANCE_TRUE)


class PlayItem(NamedTuple):
    """One recorded message: its log time [ns], the topic and role it is played on, and its
    CDR payload as recorded."""

    log_ns: int
    topic: str
    role: str
    data: bytes


def play_topics(path: str | os.PathLike[str],
                topics: Mapping[str, Mapping[str, str]] | None = None,
                vessels: list[str] | None = None) -> dict[str, tuple[str, str]]:
    """Recorded topic -> (played topic, role) for the vessels of the bag (or ``vessels``)."""
    plan = topic_plan(path, topics, PLAY_ROLES)
    unknown = [v for v in vessels or [] if v not in plan]
    if unknown:
        raise BagError(f'{path}: no vessel {", ".join(unknown)} in the bag (vessels: '
                       f'{", ".join(plan)})')
    return {name: (topic(vessel, role), role) for vessel, entry in plan.items()
            if not vessels or vessel in vessels for role, name in entry.items()}


def play_messages(path: str | os.PathLike[str],
                  sources: Mapping[str, tuple[str, str]]) -> Iterator[PlayItem]:
    """The messages of the recorded topics of ``sources`` (:func:`play_topics`) in log-time
    order; the bag stays open while the iterator lives."""
    from rosbags.rosbag2 import Reader

    try:
        with Reader(Path(path)) as reader:
            conns = [c for c in reader.connections if c.topic in sources]
            for conn, log_ns, raw in reader.messages(connections=conns):
                out, role = sources[conn.topic]
                yield PlayItem(int(log_ns), out, role, bytes(raw))
    except VesselFormationError:
        raise
    except Exception as err:  # noqa: BLE001 -- rosbags raises many types; name the bag
        raise BagError(f'{path}: cannot read bag: {type(err).__name__}: {err}') from err


@dataclass(frozen=True)
class StandaloneReplay:
    """Per vessel the standalone observer's parameters; topic -> (type, messages expected) of
    the output bag; its description (what ``reestimate`` records)."""

    vessels: dict[str, dict[str, Any]]
    record: dict[str, tuple[str, int]]
    description: str
    warnings: tuple[str, ...] = ()


def _model_param(model: VesselModel, vessel: str, work_dir: Path) -> str:
    """A preset's name, else a model file written into ``work_dir``."""
    if model.name in PRESETS and PRESETS[model.name] == model:
        return model.name
    path = work_dir / f'model_{vessel}.yaml'
    path.write_text(yaml.safe_dump(model_to_config(model), sort_keys=False), encoding='utf-8')
    return str(path)


def estimates_expected(run: RunBag, vessel: str) -> int:
    """Estimates an observer gives for ``vessel``'s track: one per odometry sample at or after
    the first command (the offline path's start, :func:`~vessel_formation.reestimation.
    reestimate_track`)."""
    track = run.tracks[vessel]
    first = int(track.stamps(CONTROL_WRENCH)[0])
    return int(track.stamp_ns.size - np.searchsorted(track.stamp_ns, first, side='left'))


def plan_standalone_replay(bag: str | os.PathLike[str], work_dir: Path, *,
                           topics: Mapping[str, Mapping[str, str]] | None = None,
                           models: Mapping[str, VesselModel] | None = None,
                           method: str | None = None, params: Mapping[str, Any] | None = None,
                           lag_compensation: bool | None = None,
                           gains_file: GainsFile | None = None) -> StandaloneReplay:
    """Plan a replay of ``bag`` through standalone observers (see the module docstring).
    Raises :class:`BagError` / :class:`ConfigError` naming the bag, topic or vessel."""
    run = read_run_bag(bag, topics=topics, roles=PLAY_ROLES)
    for vessel, track in run.tracks.items():
        if track.tau is None:
            raise BagError(f'{bag}: vessel {vessel} has no control wrench topic (expected '
                           f'/{vessel}/control_wrench, or --topic {vessel}:wrench=TOPIC)')
        if int(track.stamps(CONTROL_WRENCH)[0]) > int(track.stamp_ns[-1]):
            raise BagError(f'{bag}: vessel {vessel}: the first command comes after the last '
                           'odometry sample (nothing to estimate)')
    plan = plan_reestimation(run, method=method, params=params, models=models,
                             lag_compensation=lag_compensation, gains_file=gains_file)
    vessels: dict[str, dict[str, Any]] = {}
    record: dict[str, tuple[str, int]] = {}
    for vessel, p in plan.vessels.items():
        vessels[vessel] = {'model': _model_param(p.model, vessel, work_dir),
                           'method': p.method.value, **gains_to_config(p.gains),
                           'lag_compensation': plan.lag_compensation}
        track = run.tracks[vessel]
        record[topic(vessel, ODOM)] = (ROLE_TYPES[ODOM], int(track.stamp_ns.size))
        roles = [CONTROL_WRENCH] + ([DISTURBANCE_TRUE] if track.tau_d is not None else [])
        for role in roles:
            record[topic(vessel, role)] = (ROLE_TYPES[role], int(track.stamps(role).size))
        record[topic(vessel, DISTURBANCE_ESTIMATE)] = (ROLE_TYPES[DISTURBANCE_ESTIMATE],
                                                       estimates_expected(run, vessel))
    return StandaloneReplay(vessels, record, plan.scenario_yaml, plan.warnings)
