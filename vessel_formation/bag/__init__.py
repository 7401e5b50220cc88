"""rosbag2 MCAP bags of formation runs (ROS-free; rosbags and mcap, no rclpy).

Laid out like rosbags' own package:

* :mod:`.layout`: the bag layout (the project's contract, in its docstring), the track and
  run types, and the checks on tracks handed to a writer;
* :mod:`.mcap`: MCAP records: the one record iterator readers walk with, and the storage
  file writer (chunk CRCs, rosbag2 channel metadata, chunks closed by size and log time);
* :mod:`.write`: :class:`BagStreamWriter` (live recording) and :func:`write_run_bag`;
* :mod:`.read`: :func:`read_run_bag` with its hostile-input checks, fast path and reference;
* :mod:`.repair`: :func:`scan_mcap` and :func:`repair_bag` for bags whose writer was killed.
"""
from vessel_formation.bag.layout import (
    BAG_VERSION,
    MAX_BAG_YAML_BYTES,
    SCENARIO_KEY,
    WALL_FIRST_KEY,
    WALL_LAST_KEY,
    RunBag,
    VesselTrack,
)
from vessel_formation.bag.read import read_run_bag, recorded_wall_ns, topic_plan
from vessel_formation.bag.repair import (
    McapScan,
    RepairResult,
    repair_bag,
    scan_mcap,
    unfinished_storage,
)
from vessel_formation.bag.write import BagStreamWriter, write_run_bag

__all__ = [
    'BAG_VERSION', 'MAX_BAG_YAML_BYTES', 'SCENARIO_KEY', 'WALL_FIRST_KEY', 'WALL_LAST_KEY',
    'BagStreamWriter', 'McapScan', 'RepairResult', 'RunBag', 'VesselTrack', 'read_run_bag',
    'recorded_wall_ns', 'repair_bag', 'scan_mcap', 'topic_plan', 'unfinished_storage',
    'write_run_bag',
]
