"""The wire contract (ROS-free): what nodes, bags and the in-process bus agree on.

* :mod:`.names`: roles, topic names (:func:`topic`), message types, frames, node paths;
* :mod:`.qos`: the QoS presets topics are offered and recorded with;
* :mod:`.cdr`: the CDR codecs of the two hot message types, their field layout, and the
  plausibility limits a node applies to what it decodes.
"""
from vessel_formation.wire.names import (
    APPLIED_WRENCH,
    CLOCK_TOPIC,
    CONTROL_WRENCH,
    DISTURBANCE_ESTIMATE,
    DISTURBANCE_PROFILE,
    DISTURBANCE_TRUE,
    ODOM,
    ODOMETRY,
    READY_TOPIC,
    ROLE_TYPES,
    ROLES,
    SCENARIO_TOPIC,
    STRING,
    WORLD_FRAME,
    WRENCH_FIELDS,
    WRENCH_STAMPED,
    Key,
    base_frame,
    check_role,
    check_vessel_name,
    is_vessel_name,
    node_path,
    parse_topic,
    topic,
)

__all__ = [
    'APPLIED_WRENCH', 'CLOCK_TOPIC', 'CONTROL_WRENCH', 'DISTURBANCE_ESTIMATE',
    'DISTURBANCE_PROFILE', 'DISTURBANCE_TRUE', 'ODOM', 'ODOMETRY', 'READY_TOPIC', 'ROLES',
    'ROLE_TYPES', 'SCENARIO_TOPIC', 'STRING', 'WORLD_FRAME', 'WRENCH_FIELDS', 'WRENCH_STAMPED',
    'Key', 'base_frame', 'check_role', 'check_vessel_name', 'is_vessel_name',
    'node_path', 'parse_topic', 'topic',
]
