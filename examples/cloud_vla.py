"""A cloud VLA stand-in over Zenoh: the integration guide for VLA teams, in code.

The contract with the AsyncShield daemon on the robot is three rules:

1. Subscribe to the robot's odometry (`odom`, nav_msgs/Odometry, ROS 2 CDR) and take the stamp of the
   observation your model consumes -- `t_a`. Here the odometry itself is the "camera frame".
2. Express your waypoints in the robot's base frame *at t_a* (x forward, y left, metres). Any count and
   spacing work; the daemon resamples them.
3. Publish a nav_msgs/Path on `asyncshield/intent` whose `header.stamp` is `t_a` echoed back unchanged.
   The robot's clock is the only clock: no synchronisation between cloud and robot is ever needed.

This stand-in's "model" plans a straight line towards a goal given in the odometry frame, after a fixed
thinking time. Run it against the daemon and the simulated robot (see README), e.g.

    .venv/bin/python examples/cloud_vla.py --connect tcp/127.0.0.1:7447 --goal 8 8
"""

import argparse
import json
import math
import threading
import time

import zenoh
from rosbags.typesys import Stores, get_typestore

TYPES = get_typestore(Stores.ROS2_HUMBLE)
Time = TYPES.types["builtin_interfaces/msg/Time"]
Header = TYPES.types["std_msgs/msg/Header"]
Point = TYPES.types["geometry_msgs/msg/Point"]
Quaternion = TYPES.types["geometry_msgs/msg/Quaternion"]
Pose = TYPES.types["geometry_msgs/msg/Pose"]
PoseStamped = TYPES.types["geometry_msgs/msg/PoseStamped"]
Path = TYPES.types["nav_msgs/msg/Path"]


def plan_in_anchor_frame(x, y, yaw, goal, horizon_m, spacing_m):
    """Waypoints towards `goal` (odom frame) expressed in the robot frame at t_a."""
    dx, dy = goal[0] - x, goal[1] - y
    c, s = math.cos(yaw), math.sin(yaw)
    ex, ey = c * dx + s * dy, -s * dx + c * dy  # goal in the anchor ego frame
    dist = math.hypot(ex, ey)
    if dist < spacing_m:
        return [(ex, ey)]  # almost there: the goal itself
    ux, uy = ex / dist, ey / dist
    count = int(min(horizon_m, dist) / spacing_m)
    return [(ux * i * spacing_m, uy * i * spacing_m) for i in range(1, count + 1)]


def to_path(stamp, points):
    header = Header(stamp=stamp, frame_id="base_link")  # stamp = t_a, echoed unchanged
    facing = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)  # the daemon uses positions only
    poses = [PoseStamped(header=header, pose=Pose(position=Point(x=px, y=py, z=0.0), orientation=facing)) for px, py in points]
    return Path(header=header, poses=poses)


def main():
    parser = argparse.ArgumentParser(description="Cloud VLA stand-in publishing waypoint paths over Zenoh")
    parser.add_argument("--connect", action="append", default=[], help="Zenoh endpoint, e.g. tcp/127.0.0.1:7447")
    parser.add_argument("--namespace", default="", help="robot namespace prefix, e.g. robot1")
    parser.add_argument("--key", default="asyncshield/intent",
                        help="key to publish on, under the namespace (cloud/asyncshield/intent behind a netem relay)")
    parser.add_argument("--goal", type=float, nargs=2, default=(8.0, 8.0), metavar=("X_M", "Y_M"))
    parser.add_argument("--rate-hz", type=float, default=3.0, help="planning rate")
    parser.add_argument("--think-s", type=float, default=0.3, help="simulated inference time")
    parser.add_argument("--horizon-m", type=float, default=2.5)
    parser.add_argument("--spacing-m", type=float, default=0.25)
    parser.add_argument("--duration-s", type=float, default=0.0, help="stop after this long (0 = forever)")
    args = parser.parse_args()

    prefix = f"{args.namespace.strip('/')}/" if args.namespace else ""
    conf = zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    if args.connect:
        conf.insert_json5("connect/endpoints", json.dumps(args.connect))

    latest = {}
    lock = threading.Lock()

    def on_odom(sample):
        odom = TYPES.deserialize_cdr(sample.payload.to_bytes(), "nav_msgs/msg/Odometry")
        q = odom.pose.pose.orientation
        yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
        with lock:
            latest["odom"] = (odom.header.stamp, odom.pose.pose.position.x, odom.pose.pose.position.y, yaw)

    with zenoh.open(conf) as session:
        session.declare_subscriber(prefix + "odom", on_odom)
        publisher = session.declare_publisher(prefix + args.key)
        print(f"ready: planning on {prefix}odom, publishing on {prefix + args.key}", flush=True)
        started = time.monotonic()
        sent = 0
        while not args.duration_s or time.monotonic() - started < args.duration_s:
            time.sleep(1.0 / args.rate_hz)
            with lock:
                observation = latest.get("odom")
            if observation is None:
                continue  # no observation yet: nothing to think about
            stamp, x, y, yaw = observation
            time.sleep(args.think_s)  # the model thinks; the robot keeps moving
            points = plan_in_anchor_frame(x, y, yaw, args.goal, args.horizon_m, args.spacing_m)
            path = to_path(Time(sec=stamp.sec, nanosec=stamp.nanosec), points)
            publisher.put(bytes(TYPES.serialize_cdr(path, "nav_msgs/msg/Path")))
            sent += 1
        print(f"published {sent} paths")


if __name__ == "__main__":
    main()
