"""Hostile and broken peers against the real `asyncshield` binary, from outside its process (issue 22).

Each test is one finding of the issue, measured the way the issue measured it: an independent client
(eclipse-zenoh + rosbags CDR, no project code) talks to the daemon binary on loopback with its default
configuration. The robot side streams odometry (50 Hz), 144-beam scans (20 Hz) and, as the cloud, a straight
path every 0.2 s; the daemon must stay `tracking` and keep commanding while the hostile peer does its worst.

The binary is the debug build in $CARGO_TARGET_DIR (scripts/test-all builds it), or $ASYNCSHIELD_BIN: point
that at an older build to see which findings it still has.
"""

import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from rosbags.typesys import Stores, get_typestore

from kit import binary, free_port

TYPES = get_typestore(Stores.ROS2_HUMBLE)
T = TYPES.types
NS = 1_000_000_000


def wait_listening(port, timeout_s=15.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise AssertionError(f"nothing listens on 127.0.0.1:{port} after {timeout_s} s")


def client(port, retry=None):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    if retry:
        conf.insert_json5("connect/retry", retry)
    return zenoh.open(conf)


def router(port):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    return zenoh.open(conf)


def ros_time(stamp_ns):
    return T["builtin_interfaces/msg/Time"](sec=stamp_ns // NS, nanosec=stamp_ns % NS)


def header(stamp, frame):
    return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)


def odometry(stamp, x=0.0):
    pose = T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=x, y=0.0, z=0.0),
        orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
    zero = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    msg = T["nav_msgs/msg/Odometry"](
        header=header(stamp, "odom"), child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=zero, angular=zero), covariance=np.zeros(36)))
    return bytes(TYPES.serialize_cdr(msg, "nav_msgs/msg/Odometry"))


def laser_scan(stamp):
    beams = 144
    msg = T["sensor_msgs/msg/LaserScan"](
        header=header(stamp, "base_link"), angle_min=-math.pi, angle_max=math.pi * (1 - 2 / beams),
        angle_increment=2 * math.pi / beams, time_increment=0.0, scan_time=0.05, range_min=0.05,
        range_max=10.0, ranges=np.full(beams, 8.0, dtype=np.float32), intensities=np.zeros(0, dtype=np.float32))
    return bytes(TYPES.serialize_cdr(msg, "sensor_msgs/msg/LaserScan"))


def straight_path(anchor_ns):
    """2.5 m straight ahead of the robot at `anchor_ns`, in its base frame then."""
    h = header(ros_time(anchor_ns), "base_link")
    facing = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
    poses = [T["geometry_msgs/msg/PoseStamped"](header=h, pose=T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=0.25 * i, y=0.0, z=0.0), orientation=facing))
        for i in range(1, 11)]
    return bytes(TYPES.serialize_cdr(T["nav_msgs/msg/Path"](header=h, poses=poses), "nav_msgs/msg/Path"))


class Inbox:
    """Every sample on `key`, with its arrival time (time.monotonic)."""

    def __init__(self, session, key):
        self.items, self.lock = [], threading.Lock()
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample):
        with self.lock:
            self.items.append((time.monotonic(), sample.payload.to_bytes()))

    def since(self, t0, t1=math.inf):
        with self.lock:
            return [(t, p) for t, p in self.items if t0 <= t < t1]


def statuses(inbox, t0, t1=math.inf):
    return [(t, json.loads(p)) for t, p in inbox.since(t0, t1)]


def commands(inbox, t0, t1=math.inf):
    """(arrival, linear x, angular z) of every cmd_vel in [t0, t1)."""
    out = []
    for t, p in inbox.since(t0, t1):
        twist = TYPES.deserialize_cdr(p, "geometry_msgs/msg/Twist")
        out.append((t, twist.linear.x, twist.angular.z))
    return out


class Robot:
    """The robot and its cloud, on one client session of the daemon: odometry at 50 Hz (standing still at
    the origin, stamped with the wall clock), scans at 20 Hz, a straight path every 0.2 s anchored 0.2 s
    back. `odometry` and `cloud` switch the streams."""

    def __init__(self, session, cloud_session=None):
        self.odom = session.declare_publisher("odom")
        self.scan = session.declare_publisher("scan")
        self.intent = (cloud_session or session).declare_publisher("asyncshield/intent")
        self.odometry = self.cloud = True
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        i = 0
        while not self.stop.is_set():
            now = time.time_ns()
            if self.odometry:
                self.odom.put(odometry(ros_time(now)))
            if i % 5 == 0:
                self.scan.put(laser_scan(ros_time(now)))
            if i % 10 == 0 and self.cloud:
                try:
                    self.intent.put(straight_path(now - NS // 5))
                except zenoh.ZError:
                    pass  # the cloud's router is down (the reconnection test)
            i += 1
            time.sleep(0.02)

    def close(self):
        self.stop.set()
        self.thread.join(timeout=5)


class Daemon:
    """`asyncshield run` with `args`, its log in `log`."""

    def __init__(self, tmp_path, *args):
        self.log_path = tmp_path / f"daemon-{time.monotonic_ns()}.log"
        self.log = open(self.log_path, "w")
        exe = os.environ.get("ASYNCSHIELD_BIN") or binary("asyncshield")
        self.proc = subprocess.Popen([exe, "run", *args], stderr=self.log, stdout=subprocess.DEVNULL,
                                     env={**os.environ, "RUST_LOG": "info"})

    def text(self):
        self.log.flush()
        return self.log_path.read_text()

    def peak_rss_kib(self):
        status = Path(f"/proc/{self.proc.pid}/status").read_text()
        return int(next(l for l in status.splitlines() if l.startswith("VmHWM:")).split()[1])

    def close(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.log.close()


@pytest.fixture
def daemon(tmp_path):
    """A daemon on its defaults, listening on a free loopback port, with the robot and cloud running."""
    port = free_port()
    d = Daemon(tmp_path, "--listen", f"tcp/127.0.0.1:{port}")
    session = None
    robot = None
    try:
        wait_listening(port)
        session = client(port)
        d.port, d.session = port, session
        d.cmd_vel, d.status = Inbox(session, "cmd_vel"), Inbox(session, "asyncshield/status")
        robot = d.robot = Robot(session)
        wait_for(lambda: any(s["state"] == "tracking" for _, s in statuses(d.status, 0)), 20, d,
                 "the daemon never started tracking")
        yield d
    finally:
        if robot:
            robot.close()
        d.close()
        if session:
            session.close()


def wait_for(condition, timeout_s, daemon, what):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(0.05)
    raise AssertionError(f"{what} within {timeout_s} s; daemon log:\n{daemon.text()[-3000:]}")


def control_summary(d, t0, t1, what):
    """The states, zero commands and the largest gap between commands in [t0, t1), printed."""
    states = [s["state"] for _, s in statuses(d.status, t0, t1)]
    cmds = commands(d.cmd_vel, t0, t1)
    zeros = sum(1 for _, vx, wz in cmds if vx == 0.0 and wz == 0.0)
    times = [t0] + [t for t, _, _ in cmds] + [t1]
    gap = max(b - a for a, b in zip(times, times[1:]))
    print(f"{what}: {len(cmds)} commands in {t1 - t0:.1f} s, {zeros} zero, largest gap {gap * 1000:.0f} ms, "
          f"states {sorted(set(states))}")
    assert states, f"{what}: no status"
    assert gap < 0.5, f"{what}: no command for {gap:.2f} s"
    return states, zeros, len(cmds)


def assert_kept_control(d, t0, t1, what):
    """Every status in [t0, t1) says `tracking`, and commands never stop or turn zero."""
    states, zeros, n = control_summary(d, t0, t1, what)
    assert all(s == "tracking" for s in states), f"{what}: states {states}"
    assert zeros == 0, f"{what}: {zeros} of {n} commands were zero"


PYTHON_PEER = r"""
import json, sys, time, zenoh
role, port, key, seconds = sys.argv[1], int(sys.argv[2]), sys.argv[3], float(sys.argv[4])
conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
s = zenoh.open(conf)
if role == "flood":  # 4-byte garbage as fast as one process can put it
    pub, sent, end = s.declare_publisher(key), 0, time.monotonic() + seconds
    while time.monotonic() < end:
        for _ in range(1000):
            pub.put(b"\x00\x01\x00\x00")
        sent += 1000
    print(sent, flush=True)
elif role == "huge":  # one 256 MiB message
    s.put(key, bytes(256 << 20), congestion_control=zenoh.CongestionControl.BLOCK)
    s.close()
elif role == "block":  # 256 KiB puts that wait for every subscriber, routed through the daemon
    pub, end = s.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK), time.monotonic() + seconds
    while time.monotonic() < end:
        pub.put(bytes(256 << 10))
else:  # subscribe to every key named, then wait to be stopped
    subs = [s.declare_subscriber(k, lambda sample: None) for k in key.split(",")]
    print("ready", flush=True)
    time.sleep(seconds)
"""


def python_peer(role, port, key, seconds):
    # Its own process: Zenoh sessions in one process share runtime threads, so a hostile session beside the
    # robot's would delay the robot's own messages in this process, not in the daemon.
    return subprocess.Popen([sys.executable, "-c", PYTHON_PEER, role, str(port), key, str(seconds)],
                            stdout=subprocess.PIPE, text=True)


def test_a_garbage_flood_on_the_intent_key_never_costs_the_sensors(daemon):
    """Finding 1: one shared input queue let 50 k msg/s of garbage on `asyncshield/intent` starve odometry
    and scans (`scan_stale`, 111 of 132 commands zero)."""
    t0 = time.monotonic()
    flooders = [python_peer("flood", daemon.port, "asyncshield/intent", 4.0) for _ in range(2)]
    sent = sum(int(f.communicate(timeout=30)[0]) for f in flooders)
    t1 = time.monotonic()
    print(f"flood: {sent} messages in {t1 - t0:.1f} s ({sent / (t1 - t0):.0f}/s)")
    assert sent / (t1 - t0) > 20_000, "the flood was too thin to prove anything"
    # The flood may cost the cloud's own packets on that key (the robot then stops: `intent_expired`), never
    # the sensors: no `odometry_stale` or `scan_stale`, no sensor message refused, no tick missed.
    states, _, _ = control_summary(daemon, t0 + 0.5, t1, "garbage flood")
    assert not any(s.endswith("_stale") for s in states), states
    last = statuses(daemon.status, t1)[-1:] or statuses(daemon.status, t0)[-1:]
    rejected = last[0][1]["rejected"]
    print(f"rejected after the flood: {rejected}")
    assert "odom" not in rejected and "scan" not in rejected, rejected


def test_a_huge_scan_never_reaches_the_daemons_memory(daemon):
    """Finding 2: one 256 MB message on `scan` took the daemon's RSS to 575 MB (313 MB held afterwards) and
    caused an `odometry_stale`."""
    before = daemon.peak_rss_kib()
    t0 = time.monotonic()
    python_peer("huge", daemon.port, "scan", 0).wait(timeout=60)
    time.sleep(1.0)
    t1 = time.monotonic()
    after = daemon.peak_rss_kib()
    print(f"daemon peak RSS {before} KiB before, {after} KiB after a 256 MiB scan")
    assert after < before + 32 * 1024, f"peak RSS grew from {before} to {after} KiB"
    assert_kept_control(daemon, t0, t1, "256 MiB scan")


def test_a_stopped_subscriber_never_stalls_the_control_loop(daemon):
    """Finding 3: a stopped peer subscribed to the status and sub-goal, with blocking traffic routed to it
    through the daemon, froze one tick for 4.97 s: no `cmd_vel` at all."""
    stalled = python_peer("subscribe", daemon.port, "asyncshield/status,asyncshield/subgoal,junk", 60)
    pusher = None
    try:
        assert stalled.stdout.readline().strip() == "ready"
        os.kill(stalled.pid, signal.SIGSTOP)
        t0 = time.monotonic()
        pusher = python_peer("block", daemon.port, "junk", 6.0)
        time.sleep(6.0)
        assert_kept_control(daemon, t0, time.monotonic(), "stopped subscriber")
    finally:
        stalled.kill()
        stalled.wait()
        if pusher:
            pusher.kill()
            pusher.wait()


def test_implausible_stamps_and_positions_never_reset_tracking(daemon):
    """Finding 4: one odometry sample stamped in 1970, with a negative second or an hour ahead cleared the
    history and the intent; a replayed fixed stamp kept the daemon waiting; every reset logged an
    unthrottled WARN; a 1e300 position was accepted uncounted; a scan's nanosec = 2e9 was accepted."""
    odom = daemon.session.declare_publisher("odom")
    scan = daemon.session.declare_publisher("scan")
    t0 = time.monotonic()
    warns_before = daemon.text().count("WARN")
    now = time.time_ns()
    for stamp in (ros_time(0), T["builtin_interfaces/msg/Time"](sec=-5, nanosec=0), ros_time(now + 3600 * NS)):
        odom.put(odometry(stamp))
        time.sleep(0.4)
    replayed = odometry(ros_time(now - 60 * NS))
    for _ in range(150):  # 3 s at the real rate
        odom.put(replayed)
        time.sleep(0.02)
    odom.put(odometry(ros_time(time.time_ns()), x=1e300))
    scan.put(laser_scan(T["builtin_interfaces/msg/Time"](sec=now // NS, nanosec=2_000_000_000)))
    time.sleep(1.0)
    t1 = time.monotonic()
    assert_kept_control(daemon, t0, t1, "implausible stamps")
    warns = daemon.text().count("WARN") - warns_before
    rejected = statuses(daemon.status, t1 - 0.6)[-1][1]["rejected"]
    print(f"{warns} WARN lines in {t1 - t0:.1f} s; rejected {rejected}")
    assert warns <= 12, f"{warns} WARN lines in {t1 - t0:.1f} s"
    assert sum(rejected.get("odom", {}).values()) >= 154, rejected  # 3 strays + 150 replays + 1e300
    assert sum(rejected.get("scan", {}).values()) >= 1, rejected


def listening_sockets(pid):
    out = subprocess.run(["ss", "-Hltunp"], capture_output=True, text=True, check=True).stdout
    return [line.split()[4] for line in out.splitlines() if f"pid={pid}," in line]


def test_without_a_zenoh_file_the_daemon_is_reachable_from_this_host_only(tmp_path):
    """Finding 5: with no Zenoh config the daemon listened on every interface and answered multicast
    scouting, unauthenticated."""
    d = Daemon(tmp_path)
    try:
        deadline = time.monotonic() + 15
        while not (sockets := listening_sockets(d.proc.pid)) and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(0.5)  # scouting, if any, binds after the listener
        sockets = listening_sockets(d.proc.pid)
        print(f"listening: {sockets}")
        assert sockets, d.text()
        assert all(s.startswith(("127.0.0.1:", "[::1]:")) for s in sockets), sockets
        assert "reachable from this host only" in d.text(), d.text()
    finally:
        d.close()


def test_control_resumes_within_a_second_of_the_router_returning(tmp_path):
    """Finding 6: after a router restart, commands resumed 0.8–4.0 s after the router was back (Zenoh's
    default reconnection backoff)."""
    router_port, port = free_port(), free_port()
    r = router(router_port)
    d = Daemon(tmp_path, "--listen", f"tcp/127.0.0.1:{port}", "--connect", f"tcp/127.0.0.1:{router_port}")
    session = cloud = robot = None
    try:
        wait_listening(port)
        # The robot talks to the daemon directly; the cloud reaches it only through the router, and itself
        # retries every 100 ms, so what is measured is the daemon's reconnection.
        session = client(port)
        cloud = client(router_port, retry="{ period_init_ms: 100, period_max_ms: 100, period_increase_factor: 1 }")
        cmd_vel, status = Inbox(session, "cmd_vel"), Inbox(session, "asyncshield/status")
        robot = Robot(session, cloud)
        wait_for(lambda: any(s["state"] == "tracking" for _, s in statuses(status, 0)), 20, d, "no tracking")
        r.close()
        time.sleep(4.0)  # the packet expires (2.5 s): the daemon stops the robot
        down = commands(cmd_vel, time.monotonic() - 0.5)
        assert down and all(vx == 0.0 for _, vx, _ in down), "the robot kept moving without a cloud"
        back = time.monotonic()  # before the router opens: it accepts connections before `open` returns
        r = router(router_port)
        wait_for(lambda: any(vx > 0.0 for _, vx, _ in commands(cmd_vel, back)), 10, d, "no command after the router returned")
        resumed = next(t for t, vx, _ in commands(cmd_vel, back) if vx > 0.0) - back
        print(f"commands resumed {resumed * 1000:.0f} ms after the router returned")
        assert resumed < 1.0, f"resumed after {resumed:.2f} s"
    finally:
        if robot:
            robot.close()
        d.close()
        for s in (cloud, session, r):
            if s:
                s.close()
