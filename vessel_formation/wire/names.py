"""Names on the wire: roles, topics, message types, frames and node paths (ROS-free).

Every stream of the graph is one *role* of one vessel, published on ``/<vessel>/<role>``
(docs/node_graph.md has the topic table). Frames follow REP-105: poses in the world frame
``map``, twists and wrenches in the vessel's body frame ``<vessel>/base_link``.
"""
from __future__ import annotations

import re
from collections.abc import Mapping
from functools import cache
from typing import NamedTuple

from vessel_formation.errors import ConfigError

#: topic roles carried per vessel namespace
ODOM = 'odom'
CONTROL_WRENCH = 'control_wrench'
DISTURBANCE_TRUE = 'disturbance_true'
DISTURBANCE_ESTIMATE = 'disturbance_estimate'
#: at sea (docs/sea_state.md): the thrusters' wrench, and the injector's synthetic profile
#: (the simulator then publishes the lumped truth on disturbance_true)
APPLIED_WRENCH = 'applied_wrench'
DISTURBANCE_PROFILE = 'disturbance_profile'
#: every role, in the order bags list a vessel's topics
ROLES = (ODOM, CONTROL_WRENCH, DISTURBANCE_TRUE, DISTURBANCE_ESTIMATE, APPLIED_WRENCH,
         DISTURBANCE_PROFILE)

ODOMETRY = 'nav_msgs/msg/Odometry'
WRENCH_STAMPED = 'geometry_msgs/msg/WrenchStamped'
STRING = 'std_msgs/msg/String'
#: message type of each role
ROLE_TYPES: Mapping[str, str] = {
    ODOM: ODOMETRY,
    CONTROL_WRENCH: WRENCH_STAMPED,
    DISTURBANCE_TRUE: WRENCH_STAMPED,
    DISTURBANCE_ESTIMATE: WRENCH_STAMPED,
    APPLIED_WRENCH: WRENCH_STAMPED,
    DISTURBANCE_PROFILE: WRENCH_STAMPED,
}
#: the track attribute (bags' ``VesselTrack``, simulate's result) holding each wrench role's
#: (N, 3) array of (force x [N], force y [N], torque z [N m])
WRENCH_FIELDS: Mapping[str, str] = {
    CONTROL_WRENCH: 'tau',
    DISTURBANCE_TRUE: 'tau_d',
    DISTURBANCE_ESTIMATE: 'tau_hat',
    APPLIED_WRENCH: 'tau_applied',
    DISTURBANCE_PROFILE: 'tau_profile',
}

#: the effective scenario of a run, published once (transient local) and kept in its bag
SCENARIO_TOPIC = '/vessel_formation/scenario'
#: every node's start-up announcement (digest, then "connected")
READY_TOPIC = '/vessel_formation/ready'
#: another process's recorded topics in batches to the recorder (vessel_formation.wire.bundle;
#: internal, not recorded)
BUNDLE_TOPIC = '/vessel_formation/bundle'
CLOCK_TOPIC = '/clock'
#: how long a node waits for the whole graph to connect by default [s, wall time]
STARTUP_TIMEOUT_S = 30.0
#: the start-up allowance a run plan gives per node process of the run when no timeout is
#: asked for [s]: importing rclpy and numpy and discovering each other grows with the count
#: (measured on the 2-core machine: 31 s for 49 processes and 108 s for 97 when quiet,
#: 175-400 s for 97 at load 20-200), so the default is max(STARTUP_TIMEOUT_S, this x count).
#: 3 s (39 s for the paper graph, 8.2 s needed when idle) was once too little on a CI machine
#: of this kind: 5 s leaves 8x the idle machine's need there
STARTUP_S_PER_PROCESS = 5.0
#: REP-105 world frame of every pose
WORLD_FRAME = 'map'

_NAME_RE = re.compile(r'[A-Za-z][A-Za-z0-9_]*')
_TOPIC_RE = re.compile(r'/([A-Za-z][A-Za-z0-9_]*)/(' + '|'.join(ROLES) + r')')


def is_vessel_name(vessel: object) -> bool:
    """Whether ``vessel`` is a valid namespace ``[A-Za-z][A-Za-z0-9_]*``."""
    return isinstance(vessel, str) and _NAME_RE.fullmatch(vessel) is not None


def parse_vessels(text: str) -> list[str]:
    """``--vessels`` text: comma-separated vessel names, '' for none; duplicates rejected."""
    names = [name.strip() for name in text.split(',')] if text.strip() else []
    if any(not is_vessel_name(name) for name in names):
        raise ConfigError('--vessels', 'expects comma-separated vessel names '
                          '([A-Za-z][A-Za-z0-9_]*)', value=text)
    if len(set(names)) != len(names):
        raise ConfigError('--vessels', 'names a vessel twice', value=text)
    return names


def check_vessel_name(vessel: str, field_name: str = 'vessel') -> None:
    """ConfigError unless ``vessel`` is a valid namespace (:func:`is_vessel_name`)."""
    if not is_vessel_name(vessel):
        raise ConfigError(field_name, 'vessel names must match [A-Za-z][A-Za-z0-9_]*',
                          value=vessel)


def check_role(role: str, field_name: str = 'role') -> None:
    """ConfigError unless ``role`` is one of :data:`ROLES`."""
    if role not in ROLES:
        raise ConfigError(field_name, f'unknown role; valid roles: {", ".join(ROLES)}',
                          value=role)


@cache          # the in-process bus asks per emission: validate each (vessel, role) once
def topic(vessel: str, role: str) -> str:
    """Topic name of ``role`` for ``vessel``, e.g. ``topic('vessel_1', 'odom')``."""
    check_vessel_name(vessel)
    check_role(role)
    return f'/{vessel}/{role}'


def parse_topic(name: str) -> tuple[str, str] | None:
    """(vessel, role) of a project topic ``/<vessel>/<role>``, else None."""
    m = _TOPIC_RE.fullmatch(name)
    return (m.group(1), m.group(2)) if m else None


def node_path(vessel: str, node: str) -> str:
    """Fully qualified name of a vessel's node, e.g. ``/vessel_3/vessel_sim``."""
    check_vessel_name(vessel)
    return f'/{vessel}/{node}'


def base_frame(vessel: str) -> str:
    """Body frame id of ``vessel`` (``<vessel>/base_link``, REP-105)."""
    check_vessel_name(vessel)
    return f'{vessel}/base_link'


class Key(NamedTuple):
    """A stream of the graph: one role of one vessel (topic ``/<vessel>/<role>``)."""

    vessel: str
    role: str

    @property
    def topic(self) -> str:
        return topic(self.vessel, self.role)
