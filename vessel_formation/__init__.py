"""vessel_formation: formation control of surface vessels with finite-time disturbance estimation.

The numerical core (models, dynamics, disturbances, observers, control, graph, scenario,
metrics, bag) never imports rclpy; the ROS 2 node wrappers live in ``vessel_formation.nodes``
and the offline command-line tools in ``vessel_formation.cli``.
"""

__version__ = '0.1.0'
