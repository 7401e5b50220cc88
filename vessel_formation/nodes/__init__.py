"""rclpy nodes: thin wrappers over the lock-step engines of :mod:`vessel_formation.lockstep`."""
