"""Conversions between ROS messages and the core's arrays (standard messages only).

Odometry: pose in the world frame ``map`` (x, y, yaw quaternion), twist in the body frame
``<vessel>/base_link`` (u, v, r). Wrenches: force.x surge [N], force.y sway [N], torque.z yaw
[N m] in the body frame. Stamps are integer nanoseconds.
"""
from __future__ import annotations

import math
import struct

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock

from vessel_formation.dynamics import quaternion_to_yaw, yaw_to_quaternion

WORLD_FRAME = 'map'
NS = 1_000_000_000


def base_frame(vessel: str) -> str:
    return f'{vessel}/base_link'


def stamp_of(msg: Odometry | WrenchStamped) -> int:
    """Header stamp [ns]."""
    s = msg.header.stamp
    return int(s.sec) * NS + int(s.nanosec)


def stamp_of_cdr(data: bytes) -> int:
    """Header stamp [ns] of a serialized message whose first field is a std_msgs/Header."""
    sec, nanosec = struct.unpack_from('<iI', data, 4)
    return sec * NS + nanosec


def to_time(stamp_ns: int) -> Time:
    sec, nanosec = divmod(int(stamp_ns), NS)
    return Time(sec=sec, nanosec=nanosec)


class OdometryEncoder:
    """Fills one reusable Odometry message (rclpy serialises on publish, so reuse is safe)."""

    def __init__(self, vessel: str) -> None:
        self.msg = Odometry()
        self.msg.header.frame_id = WORLD_FRAME
        self.msg.child_frame_id = base_frame(vessel)

    def __call__(self, stamp_ns: int, eta: np.ndarray, nu: np.ndarray) -> Odometry:
        m = self.msg
        m.header.stamp = to_time(stamp_ns)
        p, q = m.pose.pose.position, m.pose.pose.orientation
        p.x, p.y = float(eta[0]), float(eta[1])
        q.z, q.w = yaw_to_quaternion(float(eta[2]))
        lin, ang = m.twist.twist.linear, m.twist.twist.angular
        lin.x, lin.y, ang.z = float(nu[0]), float(nu[1]), float(nu[2])
        return m


class WrenchEncoder:
    """Fills one reusable WrenchStamped message in ``<vessel>/base_link``."""

    def __init__(self, vessel: str) -> None:
        self.msg = WrenchStamped()
        self.msg.header.frame_id = base_frame(vessel)

    def __call__(self, stamp_ns: int, tau: np.ndarray) -> WrenchStamped:
        m = self.msg
        m.header.stamp = to_time(stamp_ns)
        m.wrench.force.x, m.wrench.force.y = float(tau[0]), float(tau[1])
        m.wrench.torque.z = float(tau[2])
        return m


def clock_msg(stamp_ns: int) -> Clock:
    return Clock(clock=to_time(stamp_ns))


def decode_odometry(msg: Odometry) -> tuple[tuple[np.ndarray, np.ndarray] | None, str | None]:
    """((eta, nu), None), or (None, name of the first non-finite field)."""
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    fields = (('pose.pose.position.x', p.x), ('pose.pose.position.y', p.y),
              ('pose.pose.orientation.z', q.z), ('pose.pose.orientation.w', q.w),
              ('twist.twist.linear.x', lin.x), ('twist.twist.linear.y', lin.y),
              ('twist.twist.angular.z', ang.z))
    for name, value in fields:
        if not math.isfinite(value):
            return None, name
    eta = np.array([p.x, p.y, quaternion_to_yaw(q.z, q.w)])
    return (eta, np.array([lin.x, lin.y, ang.z])), None


def decode_wrench(msg: WrenchStamped) -> tuple[np.ndarray | None, str | None]:
    """(tau, None), or (None, name of the first non-finite field)."""
    f, t = msg.wrench.force, msg.wrench.torque
    for name, value in (('wrench.force.x', f.x), ('wrench.force.y', f.y),
                        ('wrench.torque.z', t.z)):
        if not math.isfinite(value):
            return None, name
    return np.array([f.x, f.y, t.z]), None
