"""The daemon behind the real zenoh-bridge-ros2dds, talking to DDS participants (issue 23).

Four processes on loopback (harness.py): the bridge (published zenoh-plugin-ros2dds 1.10.2 with
deploy/zenoh-bridge-ros2dds.json5), the `asyncshield` daemon with deploy/asyncshield.toml, a ROS 2 graph made
of plain CycloneDDS participants (robot_graph.py: rt/odom, rt/scan, rt/cmd_vel, ROS 2 type names and QoS) and
examples/cloud_vla.py publishing its nav_msgs/Path over Zenoh. Run by scripts/ros2dds-e2e.
"""

import math
import time

import pytest

from harness import Stack

ODOM_TIMEOUT_S = 0.25  # deploy/asyncshield.toml [watchdog] odom_timeout_s
TICK_S = 0.05  # [control] rate_hz = 20
# Slack on top of the watchdog and one tick for the two bridge hops and a loaded 2-core machine.
ZERO_SLACK_S = 0.10


def is_zero(twist):
    return all(v == 0.0 for v in twist)


def check_command(event, stamped):
    twist = event["twist"]
    assert all(isinstance(v, float) and math.isfinite(v) for v in twist), event
    vx, vy, vz, wx, wy, wz = twist
    # Unicycle within deploy/asyncshield.toml's chassis limits.
    assert 0.0 <= vx <= 1.0 + 1e-9 and vy == vz == wx == wy == 0.0 and abs(wz) <= 2.0 + 1e-9, event
    if stamped:
        sec, nanosec = event["stamp"]
        assert event["frame_id"] == "base_link", event
        assert 0 <= nanosec < 1_000_000_000, event
        if (sec, nanosec) == (0, 0):
            # Before the first odometry the robot clock is unknown: only the `starting` zeros carry stamp 0.
            assert is_zero(twist), event
        else:
            # Stamped on the robot clock (the odometry's, here the wall clock): now, not 1970.
            assert abs(sec + nanosec * 1e-9 - time.time()) < 5.0, event


# The QoS of the bridge's DDS endpoints matched with the robot's: it mirrors each ROS endpoint's QoS (the
# robot: odom and cmd_vel with the ROS default profile, scan with the sensor-data profile).
BRIDGE_QOS = {
    "odom": {"reliability": "Reliable", "durability": "Volatile", "history": "KeepLast(depth=10)"},
    "scan": {"reliability": "BestEffort", "durability": "Volatile", "history": "KeepLast(depth=5)"},
    "cmd_vel": {"reliability": "Reliable", "durability": "Volatile", "history": "KeepLast(depth=10)"},
}


def check_bridge_qos(stack):
    stack.send("report_qos")
    deadline = time.monotonic() + 5
    while (event := stack.next_event(deadline)) is not None and event["event"] != "qos":
        pass
    assert event is not None, "the robot graph did not report its matched QoS"
    # Exactly one matched endpoint per routed topic, the bridge's.
    matched = {topic: event["matched"][topic] for topic in BRIDGE_QOS}
    assert matched == {topic: [qos] for topic, qos in BRIDGE_QOS.items()}, event


def check_zenoh_keys(stack, zenoh_ns):
    """The keys the ROS topics get on Zenoh: `rt/odom` is `odom` (under the namespace); the camera, outside the
    config's allow list, absent even though this subscriber on `**` wants it (the bridge reads a DDS topic only
    while some Zenoh subscriber matches its key, so only a catch-all subscriber shows that)."""
    prefix = f"{zenoh_ns}/" if zenoh_ns else ""
    keys = stack.zenoh_keys(1.5)
    expected = {prefix + k for k in ("odom", "scan", "cmd_vel", "asyncshield/intent", "asyncshield/status")}
    assert expected <= keys, (expected - keys, keys)
    assert not [k for k in keys if "camera" in k], keys
    assert all(k.startswith(prefix) for k in keys), keys


def drive_then_lose_odometry(stack, stamped):
    """Commands with motion while odometry, scans and intents flow; then the watchdog zero on DDS."""
    moving, commands = 0, 0
    deadline = time.monotonic() + 60
    while moving < 20:
        event = stack.next_event(deadline)
        assert event is not None, f"{commands} commands, {moving} moving, before the deadline\n{stack.diagnosis()}"
        if event["event"] != "cmd_vel":
            continue
        commands += 1
        check_command(event, stamped)
        if event["twist"][0] > 0.05:
            moving += 1
    last_before = event  # moving
    check_bridge_qos(stack)
    check_zenoh_keys(stack, stack.opts["zenoh_ns"])
    stack.send("stop_odom")
    stopped_at, zero_at = None, None
    deadline = time.monotonic() + 5
    while zero_at is None:
        event = stack.next_event(deadline)
        assert event is not None, f"no zero command within 5 s of the odometry stopping\n{stack.diagnosis()}"
        if event["event"] == "odom_stopped":
            stopped_at, last_odom = event["t"], event["last_published"]
        elif event["event"] == "cmd_vel":
            check_command(event, stamped)
            if stopped_at is None or event["t"] < stopped_at:
                last_before = event
            elif is_zero(event["twist"]):
                zero_at = event["t"]
    assert last_before is not None and not is_zero(last_before["twist"]), last_before
    # From the last odometry sample published: the daemon received it no earlier, so its watchdog cannot fire
    # before the timeout (1 ms for clock granularity), and must by the first tick past it (plus the slack).
    delay = zero_at - last_odom
    assert ODOM_TIMEOUT_S - 0.001 <= delay <= ODOM_TIMEOUT_S + TICK_S + ZERO_SLACK_S, delay
    # And it stays stopped.
    deadline = time.monotonic() + 0.5
    while (event := stack.next_event(deadline)) is not None:
        if event["event"] == "cmd_vel":
            check_command(event, stamped)
            assert is_zero(event["twist"]), event
    return delay


SCENARIOS = {
    # ROS graph on rt/odom …, Zenoh keys odom …
    "plain": dict(),
    # The bridge's namespace: ROS graph un-namespaced (rt/odom), Zenoh keys robot1/odom (the fleet layout).
    "bridge_namespace": dict(bridge_ns="/robot1", zenoh_ns="robot1"),
    # A namespaced ROS graph (rt/robot1/odom) behind a bridge without namespace: the same Zenoh keys.
    "ros_namespace": dict(ros_ns="robot1", zenoh_ns="robot1"),
    # control.cmd_vel_stamped = true: geometry_msgs/TwistStamped on rt/cmd_vel (ROS 2 Jazzy's controllers).
    "twist_stamped": dict(stamped=True),
    # A Humble robot (24-byte GIDs in ros_discovery_info) with the bridge's ROS_DISTRO set to match.
    "humble": dict(distro="humble"),
}


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_daemon_drives_a_dds_robot_through_the_bridge_and_stops_it_when_odometry_dies(scenario, tmp_path):
    options = SCENARIOS[scenario]
    stack = Stack(tmp_path, **options)
    try:
        stack.start()
        delay = drive_then_lose_odometry(stack, options.get("stamped", False))
        print(f"{scenario}: watchdog zero on DDS {delay * 1000:.0f} ms after the last DDS odometry sample")
    finally:
        codes = stack.stop()
    assert codes["daemon"] == 0, stack.diagnosis()  # SIGTERM is a clean stop


def wait_for_motion(stack, count, timeout_s):
    """Monotonic arrival time of the first of `count` moving commands on DDS."""
    first, moving = None, 0
    deadline = time.monotonic() + timeout_s
    while moving < count:
        event = stack.next_event(deadline)
        assert event is not None, f"{moving} moving commands within {timeout_s} s\n{stack.diagnosis()}"
        if event["event"] == "cmd_vel":
            check_command(event, False)
            if event["twist"][0] > 0.05:
                first = first if first is not None else event["t"]
                moving += 1
    return first


def test_control_resumes_on_dds_after_the_bridge_crashes_and_restarts(tmp_path):
    """The bridge is SIGKILLed mid-run and started again on the same port: the daemon reconnects, the new
    bridge rediscovers the ROS graph (its ros_discovery_info is transient-local) and commands with motion
    reach DDS again. While it is away nothing reaches the base, whose own cmd_vel_timeout must stop it."""
    stack = Stack(tmp_path)
    try:
        stack.start()
        wait_for_motion(stack, 20, 60)
        stack.kill_bridge()
        killed = time.monotonic()
        time.sleep(1.0)
        while (event := stack.next_event(time.monotonic() + 0.2)) is not None:
            assert event["event"] != "cmd_vel" or event["t"] < killed + 0.05, event  # nothing without a bridge
        restarted = time.monotonic()
        stack.start_bridge("bridge (restarted)")
        resumed = wait_for_motion(stack, 10, 30) - restarted
        print(f"bridge restart: motion on DDS again {resumed:.2f} s after the new bridge was started")
        assert resumed < 10.0, resumed
    finally:
        codes = stack.stop()
    assert codes["daemon"] == 0, stack.diagnosis()
