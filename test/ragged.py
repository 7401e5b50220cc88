"""Ragged real-vessel style data for the live-observer tests (issue 14), ROS-free.

A paper follower (preset ``paper_follower``) simulated under a slowly varying disturbance:
odometry at random 8-12 ms intervals with a fraction of the samples lost, wrench commands
computed at 20 Hz but logged only when they change (held in between), the true disturbance
at the odometry stamps, log times ``LOG_DELAY_NS`` after the stamps, topic names that are not
the project's. :func:`ragged_bag` writes it as a rosbag2 MCAP bag.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore

from vessel_formation.bag import BagStreamWriter
from vessel_formation.lockstep import VesselSimulator
from vessel_formation.models import preset

TS = get_typestore(Stores.ROS2_JAZZY)
#: stamps start here (a real clock, not 0) [ns]
T0_NS = 1_700_000_000 * 10**9
LOG_DELAY_NS = 2_000_000
TOPICS = {'odom': '/boat/nav/odom', 'control_wrench': '/boat/thrust_cmd',
          'disturbance_true': '/boat/sim/disturbance'}
#: ``--topic`` arguments of `reestimate` for :data:`TOPICS`
TOPIC_ARGS = ['--topic', f'boat:odom={TOPICS["odom"]}',
              '--topic', f'boat:wrench={TOPICS["control_wrench"]}',
              '--topic', f'boat:truth={TOPICS["disturbance_true"]}']
CHILD_FRAME = 'boat/base_link'
MODEL = 'paper_follower'


@dataclass
class Ragged:
    odom_t: np.ndarray       # (N,) int64 stamps of the odometry that was logged
    eta: np.ndarray          # (N, 3)
    nu: np.ndarray           # (N, 3)
    tau_d: np.ndarray        # (N, 3) truth at the odometry stamps
    cmd_t: np.ndarray        # (M,) int64 stamps of the logged (changed) commands
    tau: np.ndarray          # (M, 3)
    lost: int                # odometry samples dropped from the log


def disturbance(t: float) -> np.ndarray:
    return np.array([1.5 + 0.5 * np.sin(0.3 * t), -1.5 + 0.4 * np.sin(0.2 * t + 1.0),
                     0.5 + 0.2 * np.sin(0.1 * t)])


def make_ragged(duration_s: float = 10.0, *, seed: int = 14, lost_fraction: float = 0.005,
                change_probability: float = 0.5) -> Ragged:
    """Simulate the vessel on the union of the odometry and command times (tau held, tau_d
    linear in between) and keep what a real log would hold."""
    rng = np.random.default_rng(seed)
    model = preset(MODEL)
    end = T0_NS + round(duration_s * 1e9)
    odom = [T0_NS]
    while odom[-1] < end:
        odom.append(odom[-1] + int(rng.integers(8_000_000, 12_000_001)))
    cmd_ticks = list(range(T0_NS + 1_000_000, end, 50_000_000))   # 20 Hz, 1 ms after t0
    events = sorted(set(odom) | set(cmd_ticks))
    sim = VesselSimulator(model, np.array([0.0, 0.0, 0.3]), np.zeros(3), substeps=2)
    cmd = np.zeros(3)
    cmd_t: list[int] = []
    taus: list[np.ndarray] = []
    keep_odom, odom_set, tick_set = [], set(odom), set(cmd_ticks)
    etas, nus, truths = [], [], []
    for i, t in enumerate(events):
        s = (t - T0_NS) / 1e9
        if t in odom_set:
            keep_odom.append(t)
            etas.append(sim.eta)
            nus.append(sim.nu)
            truths.append(disturbance(s))
        if t in tick_set and (not cmd_t or rng.random() < change_probability):
            # a PD-like command towards a slow surge/yaw reference, rounded as a driver would
            nu = sim.nu
            cmd = np.round(np.array([8.0 * (0.5 - nu[0]), -6.0 * nu[1],
                                     2.0 * (0.1 * np.sin(0.2 * s) - nu[2])]), 3)
            cmd_t.append(t)
            taus.append(cmd.copy())
        if i + 1 < len(events):
            s1 = (events[i + 1] - T0_NS) / 1e9
            sim.advance(s, s1 - s, cmd, disturbance(s), disturbance(s1))
    n = len(keep_odom)
    lost_idx = set(rng.choice(np.arange(1, n - 1), size=max(1, round(lost_fraction * n)),
                              replace=False).tolist())
    keep = [k for k in range(n) if k not in lost_idx]
    return Ragged(odom_t=np.array(keep_odom, dtype=np.int64)[keep],
                  eta=np.array(etas)[keep], nu=np.array(nus)[keep],
                  tau_d=np.array(truths)[keep], cmd_t=np.array(cmd_t, dtype=np.int64),
                  tau=np.array(taus), lost=len(lost_idx))


def _time(stamp: int) -> object:
    return TS.types['builtin_interfaces/msg/Time'](sec=stamp // 10**9, nanosec=stamp % 10**9)


def odometry_msg(stamp: int, eta: np.ndarray, nu: np.ndarray, *, frame: str = 'odom',
                 child: str = CHILD_FRAME) -> object:
    t = TS.types
    psi = float(eta[2])
    return t['nav_msgs/msg/Odometry'](
        header=t['std_msgs/msg/Header'](stamp=_time(stamp), frame_id=frame),
        child_frame_id=child,
        pose=t['geometry_msgs/msg/PoseWithCovariance'](
            pose=t['geometry_msgs/msg/Pose'](
                position=t['geometry_msgs/msg/Point'](x=float(eta[0]), y=float(eta[1]), z=0.0),
                orientation=t['geometry_msgs/msg/Quaternion'](
                    x=0.0, y=0.0, z=float(np.sin(psi / 2)), w=float(np.cos(psi / 2)))),
            covariance=np.full(36, 0.01)),
        twist=t['geometry_msgs/msg/TwistWithCovariance'](
            twist=t['geometry_msgs/msg/Twist'](
                linear=t['geometry_msgs/msg/Vector3'](x=float(nu[0]), y=float(nu[1]), z=0.0),
                angular=t['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=float(nu[2]))),
            covariance=np.full(36, 0.01)))


def wrench_msg(stamp: int, tau: np.ndarray, frame: str = CHILD_FRAME) -> object:
    t = TS.types
    vec = t['geometry_msgs/msg/Vector3']
    return t['geometry_msgs/msg/WrenchStamped'](
        header=t['std_msgs/msg/Header'](stamp=_time(stamp), frame_id=frame),
        wrench=t['geometry_msgs/msg/Wrench'](force=vec(x=float(tau[0]), y=float(tau[1]), z=0.0),
                                             torque=vec(x=0.0, y=0.0, z=float(tau[2]))))


def log_order(data: Ragged, *, truth: bool = True) -> list[tuple[int, str, object]]:
    """(log time, topic, message) of every message, in log-time order (ties: odometry,
    command, truth)."""
    items = []
    for k, t in enumerate(data.odom_t.tolist()):
        items.append((t + LOG_DELAY_NS, 0, TOPICS['odom'],
                      odometry_msg(t, data.eta[k], data.nu[k])))
        if truth:
            items.append((t + LOG_DELAY_NS, 2, TOPICS['disturbance_true'],
                          wrench_msg(t, data.tau_d[k])))
    for j, t in enumerate(data.cmd_t.tolist()):
        items.append((t + LOG_DELAY_NS, 1, TOPICS['control_wrench'], wrench_msg(t, data.tau[j])))
    items.sort(key=lambda item: (item[0], item[1]))
    return [(log, topic, msg) for log, _, topic, msg in items]


def ragged_bag(path: Path, data: Ragged, *, truth: bool = True) -> Path:
    """Write ``data`` as a rosbag2 MCAP bag at ``path`` (commands best effort, as a driver
    might offer them)."""
    with BagStreamWriter(path) as w:
        w.add_topic(TOPICS['odom'], 'nav_msgs/msg/Odometry')
        w.add_topic(TOPICS['control_wrench'], 'geometry_msgs/msg/WrenchStamped', 'best_effort')
        if truth:
            w.add_topic(TOPICS['disturbance_true'], 'geometry_msgs/msg/WrenchStamped')
        for log, topic, msg in log_order(data, truth=truth):
            w.write(topic, log, msg)
    return path
