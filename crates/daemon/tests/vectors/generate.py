#!/usr/bin/env python3
"""Golden CDR vectors for asyncshield-daemon's ROS 2 messages, written by the independent `rosbags` serializer.

Run from the repository root (needs the packages in requirements.txt beside this file):

    python3 crates/daemon/tests/vectors/generate.py > crates/daemon/tests/vectors/cdr_vectors.json

Each vector holds the ROS 2 type name, the CDR bytes (with the 4-byte encapsulation header) as hex, and the
message as JSON with ROS field names, so the Rust test can decode the bytes, compare the fields and re-encode
byte for byte, and rosbags' `.msg` text of the type (with its dependencies) to check the MCAP schemas. Vectors whose values are not finite carry `"value": null`; the test checks those explicitly.
"""

import json
import math

from rosbags.typesys import Stores, get_typestore

TS = get_typestore(Stores.ROS2_HUMBLE)
T = TS.types


def time(sec, nanosec):
    return T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)


def header(sec, nanosec, frame_id):
    return T["std_msgs/msg/Header"](stamp=time(sec, nanosec), frame_id=frame_id)


def point(x, y, z):
    return T["geometry_msgs/msg/Point"](x=x, y=y, z=z)


def quaternion(x, y, z, w):
    return T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)


def vector3(x, y, z):
    return T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)


def pose(p, q):
    return T["geometry_msgs/msg/Pose"](position=p, orientation=q)


def twist(lin, ang):
    return T["geometry_msgs/msg/Twist"](linear=lin, angular=ang)


def covariance(scale):
    import numpy as np

    return np.array([scale * i for i in range(36)], dtype=np.float64)


def pose_stamped(h, p):
    return T["geometry_msgs/msg/PoseStamped"](header=h, pose=p)


def to_json(msg):
    """The message as plain JSON values with ROS field names."""
    if hasattr(msg, "__dataclass_fields__"):
        return {k: to_json(getattr(msg, k)) for k in msg.__dataclass_fields__ if k != "__msgtype__"}
    if hasattr(msg, "tolist"):
        return msg.tolist()
    if isinstance(msg, list):
        return [to_json(v) for v in msg]
    return msg


def all_finite(value):
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, dict):
        return all(all_finite(v) for v in value.values())
    if isinstance(value, list):
        return all(all_finite(v) for v in value)
    return True


def laser_scan(h, ranges, intensities):
    import numpy as np

    return T["sensor_msgs/msg/LaserScan"](
        header=h,
        angle_min=-math.pi,
        angle_max=math.pi - 2 * math.pi / 8,
        angle_increment=2 * math.pi / 8,
        time_increment=0.0,
        scan_time=0.05,
        range_min=0.1,
        range_max=12.0,
        ranges=np.array(ranges, dtype=np.float32),
        intensities=np.array(intensities, dtype=np.float32),
    )


def vectors():
    q = quaternion(0.0, 0.0, math.sin(0.3), math.cos(0.3))
    odom = T["nav_msgs/msg/Odometry"](
        header=header(1700000000, 123456789, "odom"),
        child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose(point(1.5, -2.25, 0.0), q), covariance=covariance(0.01)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=twist(vector3(0.4, 0.0, 0.0), vector3(0.0, 0.0, -0.3)), covariance=covariance(0.02)
        ),
    )
    path_header = header(1700000000, 500000000, "base_link")
    path = T["nav_msgs/msg/Path"](
        header=path_header,
        poses=[
            pose_stamped(path_header, pose(point(0.25 * i, 0.05 * i * i, 0.0), quaternion(0.0, 0.0, 0.0, 1.0)))
            for i in range(1, 6)
        ],
    )
    yield "time", "builtin_interfaces/msg/Time", time(1700000000, 999999999)
    yield "header_empty_frame", "std_msgs/msg/Header", header(0, 0, "")
    yield "header", "std_msgs/msg/Header", header(12, 34, "base_link")
    yield "point", "geometry_msgs/msg/Point", point(1.0, -2.5, 3.125)
    yield "quaternion", "geometry_msgs/msg/Quaternion", q
    yield "pose", "geometry_msgs/msg/Pose", pose(point(0.1, 0.2, 0.3), q)
    yield "pose_stamped", "geometry_msgs/msg/PoseStamped", pose_stamped(header(5, 6, "map"), pose(point(1, 2, 3), q))
    yield "point_stamped", "geometry_msgs/msg/PointStamped", T["geometry_msgs/msg/PointStamped"](
        header=header(7, 8, "base_link"), point=point(0.75, -0.125, 0.0)
    )
    yield "vector3", "geometry_msgs/msg/Vector3", vector3(-1.0, 0.5, 1e-9)
    yield "twist", "geometry_msgs/msg/Twist", twist(vector3(0.5, 0.0, 0.0), vector3(0.0, 0.0, 0.25))
    yield "twist_stamped", "geometry_msgs/msg/TwistStamped", T["geometry_msgs/msg/TwistStamped"](
        header=header(9, 10, "base_link"), twist=twist(vector3(0.3, 0.1, 0.0), vector3(0.0, 0.0, -1.0))
    )
    yield "pose_with_covariance", "geometry_msgs/msg/PoseWithCovariance", odom.pose
    yield "twist_with_covariance", "geometry_msgs/msg/TwistWithCovariance", odom.twist
    yield "odometry", "nav_msgs/msg/Odometry", odom
    yield "path", "nav_msgs/msg/Path", path
    yield "path_empty", "nav_msgs/msg/Path", T["nav_msgs/msg/Path"](header=header(1, 2, "base_link"), poses=[])
    yield "laser_scan", "sensor_msgs/msg/LaserScan", laser_scan(
        header(1700000001, 50000000, "laser"), [1.0, 2.5, 0.75, 5.0, 3.25, 0.5, 11.0, 4.0], []
    )
    yield "laser_scan_intensities", "sensor_msgs/msg/LaserScan", laser_scan(
        header(3, 4, "laser_frame"), [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0], [100.0, 0.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0]
    )
    yield "laser_scan_nonfinite", "sensor_msgs/msg/LaserScan", laser_scan(
        header(3, 4, "l"), [math.inf, -math.inf, math.nan, 0.05, 1.0, 13.0, 2.0, 3.0], []
    )


def main():
    out = []
    for name, typename, msg in vectors():
        value = to_json(msg)
        out.append(
            {
                "name": name,
                "type": typename,
                "hex": bytes(TS.serialize_cdr(msg, typename)).hex(),
                "msgdef": TS.generate_msgdef(typename)[0],
                "value": value if all_finite(value) else None,
            }
        )
    print(json.dumps({"generator": "rosbags", "typestore": "ROS2_HUMBLE", "vectors": out}, indent=1))


if __name__ == "__main__":
    main()
