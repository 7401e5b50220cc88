"""``vessel_nodes``: the four role nodes of one vessel in one process (ROS 2 composition).

The same :class:`vessel_sim`, ``disturbance_injector``, ``observer`` and
``formation_controller`` nodes as their own executables, with the same names, topics and
parameters, driven by one wait-set loop. A run of N vessels then needs N processes instead of
4 N, which on a small machine is what limits the lock-step rate (every message wakes a
process). Messages between the nodes still go through DDS, so the graph, the recorded bag
and the numbers are the same as with one process per node. Start it per vessel namespace::

    ros2 run vessel_formation vessel_nodes --ros-args -r __ns:=/vessel_1 --params-file P.yaml

``faults.kill`` of any of its nodes kills the whole process (as a crash would).
"""
from __future__ import annotations

import sys
from typing import Any

from vessel_formation.nodes.disturbance_injector import DisturbanceInjectorNode
from vessel_formation.nodes.formation_controller import FormationControllerNode
from vessel_formation.nodes.observer import ObserverNode
from vessel_formation.nodes.runner import run_nodes
from vessel_formation.nodes.vessel_sim import VesselSimNode

#: the node classes of one vessel, in role order (lockstep.ENGINES)
VESSEL_NODES = (VesselSimNode, DisturbanceInjectorNode, ObserverNode, FormationControllerNode)


def main(args: Any = None) -> int:
    return run_nodes(list(VESSEL_NODES), args)


if __name__ == '__main__':
    sys.exit(main())
