"""Quality of service on the wire, as data (ROS-free): the nodes build rclpy profiles from
these, and bags record the offered profile of each topic from the same presets."""
from __future__ import annotations

from dataclasses import dataclass
from enum import Enum


class QosPreset(str, Enum):
    """Offered QoS profile of a topic (as ``ros2 bag record`` stores it)."""

    RELIABLE = 'reliable'
    BEST_EFFORT = 'best_effort'
    TRANSIENT_LOCAL = 'transient_local'


@dataclass(frozen=True)
class Qos:
    """A keep-last profile: ``preset`` (reliability, durability) and history ``depth``."""

    preset: QosPreset
    depth: int


#: Lock-step data: reliable, volatile, keep-last with a deep history. Acknowledgements reach
#: a Fast DDS writer only at its heartbeat period (3 s by default, 50 ms with the shipped
#: profile), so flow control by acknowledgement (keep-all, wait_for_all_acked) would pace a
#: run at one burst per heartbeat; a 10000-sample history instead lets a reader lag that far
#: behind without loss (the recorder, which is not in the loop, typically lags a few samples).
DATA = Qos(QosPreset.RELIABLE, 10000)
#: every node's start-up announcement stays available to late joiners (one reader per node)
READY = Qos(QosPreset.TRANSIENT_LOCAL, 1000)
#: the effective scenario, published once for late joiners
SCENARIO = Qos(QosPreset.TRANSIENT_LOCAL, 1)
#: simulated time from the player or the simulator
CLOCK = Qos(QosPreset.RELIABLE, 10)
