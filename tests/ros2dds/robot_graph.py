"""A stand-in for a robot's ROS 2 graph: plain DDS participants (the `cyclonedds` Python package), no project code.

It behaves towards DDS as a ROS 2 node on rmw_cyclonedds (Jazzy) does:
- message types declared as rosidl declares them for DDS: module `<pkg>::msg::dds_`, type `<Name>_`, e.g.
  `nav_msgs::msg::dds_::Odometry_`; payloads are XCDR1 (encapsulation `00 01 00 00`), as rmw_cyclonedds writes;
- topics `rt/<ros name>`: `rt/odom`, `rt/scan`, `rt/cmd_vel` (`--ros-namespace robot1`: `rt/robot1/odom`, …);
- ROS 2 QoS: `odom` and `cmd_vel` with the default profile (reliable, volatile, keep-last 10), `scan` with the
  sensor-data profile (best-effort, volatile, keep-last 5), as LiDAR drivers publish;
- its node is announced on `ros_discovery_info` (`rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_`,
  16-byte GIDs as since Iron, 24 with `--distro humble`; reliable, transient-local, keep-last 1):
  zenoh-bridge-ros2dds routes a DDS reader or writer only once a ROS node owns it.
It also publishes a tiny camera image (`rt/camera/image_raw`) that the daemon does not use.

The "robot" integrates the `cmd_vel` it receives (unicycle) and publishes that pose as odometry at
`--odom-hz` (robot clock = wall clock, as a real base's driver stamps) and an open-space scan (`+inf`: no return
within range) at `--scan-hz`. `--transport zenoh` publishes the same CDR bytes on Zenoh keys instead (the
baseline without the bridge). Commands on stdin: `stop_odom` (the base's odometry dies; scans go on),
`report_qos` (the QoS of the DDS endpoints matched with ours: the bridge's), `reset_latency`, `quit`.
Events on stdout, one JSON object a line: `ready`, `cmd_vel` (each command received, with its monotonic arrival
time), `odom_stopped`, and on `quit` a `summary` with the odometry → next `cmd_vel` latencies.
"""

import argparse
import json
import math
import os
import sys
import threading
import time
from dataclasses import dataclass, field

# Loopback only, as rmw_cyclonedds with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST configures CycloneDDS (no
# multicast, localhost as the static peer), and on the loopback interface: this test never sends DDS
# traffic off the machine. Must be set before the first participant exists.
CYCLONEDDS_LOOPBACK = (
    "<CycloneDDS><Domain><General><Interfaces><NetworkInterface address=\"127.0.0.1\"/></Interfaces>"
    "<AllowMulticast>false</AllowMulticast></General><Discovery><ParticipantIndex>auto</ParticipantIndex>"
    "<MaxAutoParticipantIndex>32</MaxAutoParticipantIndex><Peers><Peer address=\"localhost\"/></Peers>"
    "</Discovery></Domain></CycloneDDS>"
)
os.environ.setdefault("CYCLONEDDS_URI", CYCLONEDDS_LOOPBACK)

from cyclonedds.core import Listener, Qos, Policy  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl.types import array, float32, int32, sequence, uint8, uint32  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
from cyclonedds.util import duration  # noqa: E402


# ROS 2 messages as rosidl declares them for DDS (`float` is an IDL double).
@dataclass
class Time_(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header_(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time_
    frame_id: str


@dataclass
class Point_(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float
    y: float
    z: float


@dataclass
class Quaternion_(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float
    y: float
    z: float
    w: float


@dataclass
class Pose_(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point_
    orientation: Quaternion_


@dataclass
class PoseWithCovariance_(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose_
    covariance: array[float, 36]


@dataclass
class Vector3_(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float
    y: float
    z: float


@dataclass
class Twist_(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3_
    angular: Vector3_


@dataclass
class TwistStamped_(IdlStruct, typename="geometry_msgs::msg::dds_::TwistStamped_"):
    header: Header_
    twist: Twist_


@dataclass
class TwistWithCovariance_(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist_
    covariance: array[float, 36]


@dataclass
class Odometry_(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    header: Header_
    child_frame_id: str
    pose: PoseWithCovariance_
    twist: TwistWithCovariance_


@dataclass
class LaserScan_(IdlStruct, typename="sensor_msgs::msg::dds_::LaserScan_"):
    header: Header_
    angle_min: float32
    angle_max: float32
    angle_increment: float32
    time_increment: float32
    scan_time: float32
    range_min: float32
    range_max: float32
    ranges: sequence[float32]
    intensities: sequence[float32]


@dataclass
class Image_(IdlStruct, typename="sensor_msgs::msg::dds_::Image_"):
    header: Header_
    height: uint32
    width: uint32
    encoding: str
    is_bigendian: uint8
    step: uint32
    data: sequence[uint8]


def discovery_info_types(gid_bytes):
    """rmw_dds_common's ParticipantEntitiesInfo: GIDs of 16 bytes since Iron (Jazzy), 24 in Humble. Built once
    per process: both layouts share the type names, as they do on the wire."""

    @dataclass
    class Gid_(IdlStruct, typename="rmw_dds_common::msg::dds_::Gid_"):
        data: array[uint8, gid_bytes]

    @dataclass
    class NodeEntitiesInfo_(IdlStruct, typename="rmw_dds_common::msg::dds_::NodeEntitiesInfo_"):
        node_namespace: str
        node_name: str
        reader_gid_seq: sequence[Gid_] = field(default_factory=list)
        writer_gid_seq: sequence[Gid_] = field(default_factory=list)

    @dataclass
    class ParticipantEntitiesInfo_(IdlStruct, typename="rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_"):
        gid: Gid_
        node_entities_info_seq: sequence[NodeEntitiesInfo_] = field(default_factory=list)

    def gid(entity):
        # The 16-byte DDS GUID; Humble's rmw pads it with zeros to 24.
        return Gid_(data=list(entity.guid.bytes) + [0] * (gid_bytes - 16))

    return gid, NodeEntitiesInfo_, ParticipantEntitiesInfo_


XCDR1 = Policy.DataRepresentation(use_cdrv0_representation=True)  # rmw_cyclonedds writes XCDR1 only
QOS_DEFAULT = Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.History.KeepLast(10),
                  Policy.Durability.Volatile, XCDR1)
QOS_SENSOR_DATA = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5), Policy.Durability.Volatile, XCDR1)
QOS_DISCOVERY_INFO = Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.History.KeepLast(1),
                         Policy.Durability.TransientLocal, XCDR1)


def stamp_now():
    ns = time.time_ns()
    return Time_(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


EMIT_LOCK = threading.Lock()


def emit(event, **fields):
    # One write per line under a lock: DDS listener, publisher and main threads all emit.
    line = json.dumps({"event": event, **fields}) + "\n"
    with EMIT_LOCK:
        sys.stdout.write(line)
        sys.stdout.flush()


class Robot:
    """Unicycle integration of the latest command; odometry and scans built as a base driver would."""

    def __init__(self, beams):
        self.lock = threading.Lock()
        self.x = self.y = self.yaw = 0.0
        self.v = self.w = 0.0
        self.beams = beams

    def command(self, v, w):
        with self.lock:
            self.v, self.w = v, w

    def step(self, dt):
        with self.lock:
            self.x += self.v * math.cos(self.yaw) * dt
            self.y += self.v * math.sin(self.yaw) * dt
            self.yaw = math.atan2(math.sin(self.yaw + self.w * dt), math.cos(self.yaw + self.w * dt))
            return self.x, self.y, self.yaw, self.v, self.w

    def odometry(self, dt):
        x, y, yaw, v, w = self.step(dt)
        zero36 = [0.0] * 36
        return Odometry_(
            header=Header_(stamp=stamp_now(), frame_id="odom"), child_frame_id="base_link",
            pose=PoseWithCovariance_(pose=Pose_(position=Point_(x=x, y=y, z=0.0),
                                                orientation=Quaternion_(x=0.0, y=0.0, z=math.sin(yaw / 2),
                                                                        w=math.cos(yaw / 2))),
                                     covariance=zero36),
            twist=TwistWithCovariance_(twist=Twist_(linear=Vector3_(x=v, y=0.0, z=0.0),
                                                    angular=Vector3_(x=0.0, y=0.0, z=w)),
                                       covariance=zero36))

    def scan(self, period_s):
        n = self.beams
        increment = 2.0 * math.pi / n
        return LaserScan_(
            header=Header_(stamp=stamp_now(), frame_id="laser"), angle_min=-math.pi,
            angle_max=-math.pi + (n - 1) * increment, angle_increment=increment, time_increment=period_s / n,
            scan_time=period_s, range_min=0.1, range_max=12.0, ranges=[math.inf] * n, intensities=[0.0] * n)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--transport", choices=("dds", "zenoh"), default="dds")
    parser.add_argument("--domain", type=int, default=0, help="DDS domain id (ROS_DOMAIN_ID)")
    parser.add_argument("--ros-namespace", default="", help="ROS namespace of the topics: rt/<ns>/odom …")
    parser.add_argument("--zenoh-connect", default="", help="--transport zenoh: endpoint")
    parser.add_argument("--zenoh-namespace", default="", help="--transport zenoh: key prefix")
    parser.add_argument("--stamped", action="store_true", help="cmd_vel is geometry_msgs/TwistStamped")
    parser.add_argument("--odom-hz", type=float, default=50.0)
    parser.add_argument("--scan-hz", type=float, default=10.0)
    parser.add_argument("--beams", type=int, default=360)
    parser.add_argument("--distro", choices=("jazzy", "humble"), default="jazzy",
                        help="the rmw whose ros_discovery_info layout to speak (16- or 24-byte GIDs)")
    parser.add_argument("--log-odom", action="store_true", help="an `odom` event per sample (publish time, stamp)")
    args = parser.parse_args()

    ns = args.ros_namespace.strip("/")
    ros_name = (lambda t: f"{ns}/{t}") if ns else (lambda t: t)
    cmd_type = TwistStamped_ if args.stamped else Twist_
    robot = Robot(args.beams)
    state = {"odom_on": True, "pending_odom": [], "latencies": [], "cmd_count": 0}
    lock = threading.Lock()

    def on_cmd(payload_obj, arrival):
        twist = payload_obj.twist if args.stamped else payload_obj
        values = [twist.linear.x, twist.linear.y, twist.linear.z, twist.angular.x, twist.angular.y, twist.angular.z]
        robot.command(twist.linear.x if math.isfinite(twist.linear.x) else 0.0,
                      twist.angular.z if math.isfinite(twist.angular.z) else 0.0)
        with lock:
            # Every odometry sample published since the previous command → this command.
            state["latencies"].extend(arrival - t for t in state["pending_odom"])
            state["pending_odom"].clear()
            state["cmd_count"] += 1
        event = {"t": arrival, "twist": [v if math.isfinite(v) else str(v) for v in values]}
        if args.stamped:
            h = payload_obj.header
            event.update(stamp=[h.stamp.sec, h.stamp.nanosec], frame_id=h.frame_id)
        emit("cmd_vel", **event)

    if args.transport == "dds":
        dp = DomainParticipant(args.domain)
        odom_w = DataWriter(dp, Topic(dp, "rt/" + ros_name("odom"), Odometry_, qos=QOS_DEFAULT), qos=QOS_DEFAULT)
        scan_w = DataWriter(dp, Topic(dp, "rt/" + ros_name("scan"), LaserScan_, qos=QOS_SENSOR_DATA),
                            qos=QOS_SENSOR_DATA)

        def on_data(reader):
            arrival = time.monotonic()
            for sample in reader.take(N=32):
                on_cmd(sample, arrival)

        # A camera the daemon does not need: the shipped bridge config must keep it off Zenoh.
        camera_w = DataWriter(dp, Topic(dp, "rt/" + ros_name("camera/image_raw"), Image_, qos=QOS_SENSOR_DATA),
                              qos=QOS_SENSOR_DATA)
        cmd_r = DataReader(dp, Topic(dp, "rt/" + ros_name("cmd_vel"), cmd_type, qos=QOS_DEFAULT), qos=QOS_DEFAULT,
                           listener=Listener(on_data_available=on_data))
        gid, NodeEntitiesInfo_, ParticipantEntitiesInfo_ = discovery_info_types(24 if args.distro == "humble" else 16)
        info_w = DataWriter(dp, Topic(dp, "ros_discovery_info", ParticipantEntitiesInfo_, qos=QOS_DISCOVERY_INFO),
                            qos=QOS_DISCOVERY_INFO)
        info_w.write(ParticipantEntitiesInfo_(gid=gid(dp), node_entities_info_seq=[NodeEntitiesInfo_(
            node_namespace="/", node_name="robot_graph", reader_gid_seq=[gid(cmd_r)],
            writer_gid_seq=[gid(odom_w), gid(scan_w), gid(camera_w)])]))
        image = Image_(header=Header_(stamp=Time_(sec=0, nanosec=0), frame_id="camera"), height=2, width=2,
                       encoding="mono8", is_bigendian=0, step=2, data=[0, 64, 128, 255])

        def write_scan(msg):  # the camera frame rides along with each scan
            scan_w.write(msg)
            image.header.stamp = msg.header.stamp
            camera_w.write(image)

        write_odom = odom_w.write

        def matched_qos():
            # The QoS of the bridge's own DDS endpoints that matched ours: how it maps each ROS topic.
            def describe(endpoint):
                q = endpoint.qos
                return {"reliability": type(q[Policy.Reliability]).__name__.rsplit(".", 1)[-1],
                        "durability": str(q[Policy.Durability]).rsplit(".", 1)[-1],
                        "history": str(q[Policy.History]).replace("Policy.History.", "")}

            out = {}
            for name, entity, lookup in (("odom", odom_w, odom_w.get_matched_subscription_data),
                                         ("scan", scan_w, scan_w.get_matched_subscription_data)):
                out[name] = [describe(lookup(h)) for h in entity.get_matched_subscriptions()]
            out["cmd_vel"] = [describe(cmd_r.get_matched_publication_data(h)) for h in cmd_r.get_matched_publications()]
            return out
    else:
        import zenoh  # the baseline without the bridge: the same CDR bytes straight on Zenoh

        conf = zenoh.Config()
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("connect/endpoints", json.dumps([args.zenoh_connect]))
        session = zenoh.open(conf)
        prefix = f"{args.zenoh_namespace.strip('/')}/" if args.zenoh_namespace else ""
        odom_p = session.declare_publisher(prefix + "odom")
        scan_p = session.declare_publisher(prefix + "scan")

        def on_sample(sample):
            arrival = time.monotonic()
            on_cmd(cmd_type.deserialize(sample.payload.to_bytes()), arrival)

        cmd_s = session.declare_subscriber(prefix + "cmd_vel", on_sample)  # noqa: F841 (kept alive)
        write_odom = lambda msg: odom_p.put(msg.serialize())  # noqa: E731
        write_scan = lambda msg: scan_p.put(msg.serialize())  # noqa: E731

    stop = threading.Event()

    def publish_loop():
        odom_period, scan_period = 1.0 / args.odom_hz, 1.0 / args.scan_hz
        next_odom = next_scan = last = time.monotonic()
        while not stop.is_set():
            now = time.monotonic()
            if now >= next_odom:
                msg = robot.odometry(now - last)
                last = now
                with lock:
                    on = state["odom_on"]
                if on:
                    published = time.monotonic()
                    write_odom(msg)
                    with lock:
                        state["pending_odom"].append(published)
                        state["last_odom"] = published
                    if args.log_odom:
                        emit("odom", t=published, stamp=[msg.header.stamp.sec, msg.header.stamp.nanosec])
                next_odom += odom_period
            if now >= next_scan:
                write_scan(robot.scan(scan_period))
                next_scan += scan_period
            time.sleep(max(0.0, min(next_odom, next_scan) - time.monotonic()))

    emit("ready", transport=args.transport, odom="rt/" + ros_name("odom") if args.transport == "dds" else "odom")
    publisher = threading.Thread(target=publish_loop, daemon=True)
    publisher.start()

    for line in sys.stdin:
        command = line.strip()
        if command == "stop_odom":
            with lock:
                state["odom_on"] = False
                state["pending_odom"].clear()
                last = state.get("last_odom")
            emit("odom_stopped", t=time.monotonic(), last_published=last)
        elif command == "report_qos":
            emit("qos", matched=matched_qos() if args.transport == "dds" else None)
        elif command == "reset_latency":  # measure from here on (after start-up)
            with lock:
                state["latencies"].clear()
        elif command == "quit":
            break
    stop.set()
    publisher.join(timeout=2)
    with lock:
        lat = sorted(state["latencies"])
    pick = (lambda q: lat[min(len(lat) - 1, int(q * len(lat)))] if lat else None)
    emit("summary", commands=state["cmd_count"], latency_samples=len(lat),
         latency_s={"min": lat[0] if lat else None, "p50": pick(0.5), "p90": pick(0.9), "p99": pick(0.99),
                    "max": lat[-1] if lat else None})


if __name__ == "__main__":
    main()
