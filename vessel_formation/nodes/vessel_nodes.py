"""``vessel_nodes``: the four role nodes of one vessel, or of several, in one process (ROS 2
composition).

The same :class:`vessel_sim`, ``disturbance_injector``, ``observer`` and
``formation_controller`` nodes as their own executables, with the same names, topics and
parameters, driven by one wait-set loop. A run of N vessels then needs N processes (one per
vessel) or fewer (``--vessels``: several vessels per process) instead of 4 N, which on a
small machine is what limits the lock-step rate (every message wakes a process). Messages
between nodes of the process go through an in-process queue, and every topic is still
published on DDS, so the graph, the recorded bag and the numbers are the same as with one
process per node. One vessel, named by the namespace::

    ros2 run vessel_formation vessel_nodes --ros-args -r __ns:=/vessel_1 --params-file P.yaml

Several vessels, each node in its own vessel's namespace (no ``__ns`` remap)::

    ros2 run vessel_formation vessel_nodes --vessels vessel_1,vessel_2 --ros-args \\
        --params-file P.yaml

With ``--record`` the process hosts the run's ``recorder`` too (its parameters ``out``,
``force`` ... as for the ``recorder`` executable): the messages of the process's own nodes
reach it in process, the other vessels' over DDS, and every topic is still published on DDS.
The bag is the one a recorder process of its own writes; SIGINT/SIGTERM stop the vessel nodes
at once and let the recorder drain and close its bag (exit 130)::

    ros2 run vessel_formation vessel_nodes --vessels vessel_2,vessel_3 --record --ros-args \\
        --params-file P.yaml -p out:=BAG

With ``--bundle`` (a process that does not host the recorder, where the recorder's
``bundles`` parameter names its vessels) the messages of its nodes reach the recorder in
batches on ``/vessel_formation/bundle`` instead of per topic (:mod:`vessel_formation.nodes.
bundle`); every topic is still published on DDS. ``run_plan`` sets both up.

``faults.kill`` of any of its nodes kills the whole process (as a crash would): with
``--vessels``, every vessel of the process (and with ``--record`` the recorder:
``run_plan`` then keeps the recorder in a process of its own).
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from typing import Any

from vessel_formation.errors import ConfigError
from vessel_formation.nodes.base import EXIT_BAD_PARAMETER, EXIT_INTERRUPTED, StartupError
from vessel_formation.nodes.disturbance_injector import DisturbanceInjectorNode
from vessel_formation.nodes.formation_controller import FormationControllerNode
from vessel_formation.nodes.observer import ObserverNode
from vessel_formation.nodes.runner import run_nodes
from vessel_formation.nodes.vessel_sim import VesselSimNode
from vessel_formation.wire.names import parse_vessels

#: the node classes of one vessel, in role order (lockstep.ENGINES)
VESSEL_NODES = (VesselSimNode, DisturbanceInjectorNode, ObserverNode, FormationControllerNode)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='ros2 run vessel_formation vessel_nodes',
        description='The four role nodes of one vessel (named by the __ns remap) or of '
                    'several (--vessels) in one process; ROS arguments follow --ros-args.')
    p.add_argument('--vessels', metavar='V1,V2', help='run these vessels\' nodes, each in '
                   'the namespace /<vessel> (then give no __ns remap)')
    p.add_argument('--record', action='store_true', help='with --vessels: host the run\'s '
                   'recorder too (parameters out, force, ... as for the recorder executable); '
                   'its own nodes\' messages reach it in process')
    p.add_argument('--bundle', action='store_true', help='send this process\'s topics to '
                   'the recorder of another process in batches on /vessel_formation/bundle '
                   '(its parameter bundles must name these vessels); every topic is still '
                   'published on DDS')
    return p


def bundle_task(nodes: list[Any]) -> list[Any]:
    """The process's bundle sender (``run_nodes`` ``tasks``)."""
    from vessel_formation.nodes.bundle import BundleSender

    return [BundleSender(nodes)]


def with_recorder(factories: Sequence[Callable[[], Any]]
                  ) -> tuple[list[Callable[[], Any]], Callable[[Any], None]]:
    """The factories with the recorder's first (its parameters are checked before any
    vessel node exists), and the ``on_exit`` that closes its bag -- or discards it when a
    later node failed to start, so a process that never ran leaves no bag."""
    from vessel_formation.nodes.recorder import RecorderNode

    made = [0]

    def count(factory: Callable[[], Any]) -> Callable[[], Any]:
        def make() -> Any:
            node = factory()
            if getattr(node, 'kill_at_ns', None) is not None:
                name = node.get_fully_qualified_name()
                node.destroy_node()
                raise StartupError(f'--record: faults.kill ends {name}, and with it this '
                                   'process and its recorder; record in a process of its '
                                   'own (run_formation.sh --recorder own)')
            made[0] += 1
            return node
        return make

    def on_exit(node: Any) -> None:
        if not isinstance(node, RecorderNode):
            return
        if made[0] < len(factories) + 1:
            node.discard(EXIT_BAD_PARAMETER)
        else:
            node.close(EXIT_INTERRUPTED, 'stopped')

    def recorder() -> Any:
        node = RecorderNode()
        node.quiet_inputs = True         # its DDS inputs must not wake the shared loop
        return node
    return [count(recorder)] + [count(f) for f in factories], on_exit


def group_factories(vessels: Sequence[str]) -> list[Callable[[], Any]]:
    """The node factories of ``vessels``, vessel by vessel in role order. The first checks
    every name against the scenario it loaded, before any other node exists; each checks
    that no ``__ns`` remap moved it out of its vessel's namespace."""
    def make(cls: type, vessel: str, first: bool) -> Callable[[], Any]:
        def factory() -> Any:
            node = cls(namespace=f'/{vessel}')
            if node.get_namespace() != f'/{vessel}':
                ns = node.get_namespace()
                node.destroy_node()
                raise StartupError(f'--vessels: the node of {vessel} is in namespace {ns} '
                                   '(an __ns remap?); with --vessels each node is in '
                                   '/<vessel>: give no __ns remap')
            unknown = [v for v in vessels if v not in node.scenario.vessels] if first else []
            if unknown:
                valid = ', '.join(node.scenario.vessels)
                node.destroy_node()
                raise StartupError(f'--vessels: {", ".join(unknown)} not a vessel of '
                                   f'{node.scenario.source} (valid: {valid})')
            return node
        return factory
    return [make(cls, v, i == 0 and j == 0) for i, v in enumerate(vessels)
            for j, cls in enumerate(VESSEL_NODES)]


def main(args: Any = None) -> int:
    from rclpy.utilities import remove_ros_args

    argv = list(sys.argv if args is None else args)
    try:
        opts = build_parser().parse_args(remove_ros_args(argv)[1:])
    except SystemExit as stop:                 # --help (0), or a usage error (2)
        return int(stop.code or 0)
    if opts.record and opts.bundle:
        print('error: --bundle: not with --record (the recorder\'s own process hands it its '
              'topics in process)', file=sys.stderr)
        return EXIT_BAD_PARAMETER
    # a bundling process drains on a signal: its nodes stop at once, the last bundle goes out
    bundled: dict[str, Any] = ({'tasks': bundle_task, 'drain_on_signal': True} if opts.bundle
                               else {})
    if opts.vessels is None:                    # one vessel: the namespace names it
        if opts.record:
            print('error: --record: only with --vessels (the recorder joins a group '
                  'process)', file=sys.stderr)
            return EXIT_BAD_PARAMETER
        return run_nodes(list(VESSEL_NODES), args, **bundled)
    try:
        vessels = parse_vessels(opts.vessels)
        if not vessels:
            raise ConfigError('--vessels', 'names no vessel', value=opts.vessels)
    except ConfigError as err:
        print(f'error: {err}', file=sys.stderr)
        return EXIT_BAD_PARAMETER
    if not opts.record:
        return run_nodes(group_factories(vessels), args, **bundled)
    factories, on_exit = with_recorder(group_factories(vessels))
    return run_nodes(factories, args, on_exit=on_exit, drain_on_signal=True)


if __name__ == '__main__':
    sys.exit(main())
