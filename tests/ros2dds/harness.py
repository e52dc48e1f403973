"""Starts the real zenoh-bridge-ros2dds (tools/ros2dds-bridge: the published zenoh-plugin-ros2dds), the
`asyncshield` daemon binary, the DDS robot graph (robot_graph.py) and the cloud client (examples/cloud_vla.py),
each as its own process on loopback, and collects the robot graph's events.

Binaries: $ASYNCSHIELD_BRIDGE (default $HOME/.cache/asyncshield/bridge-target/release/asyncshield-ros2dds-bridge,
built by scripts/ros2dds-e2e) and $CARGO_TARGET_DIR/debug/asyncshield (default $HOME/.cache/asyncshield/target).
"""

import ctypes
import json
import os
import queue
import random
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
CACHE = Path.home() / ".cache" / "asyncshield"
BRIDGE = Path(os.environ.get("ASYNCSHIELD_BRIDGE",
                             CACHE / "bridge-target" / "release" / "asyncshield-ros2dds-bridge"))
DAEMON = Path(os.environ.get("CARGO_TARGET_DIR", CACHE / "target")) / "debug" / "asyncshield"
BRIDGE_CONFIG = ROOT / "deploy" / "zenoh-bridge-ros2dds.json5"
DAEMON_CONFIG = ROOT / "deploy" / "asyncshield.toml"
# The bridge's CycloneDDS as the robot graph's (robot_graph.py): the loopback interface, no multicast,
# localhost as the static peer, i.e. rmw_cyclonedds' LOCALHOST discovery range. Appended to the plugin's own
# fragment (the same for Iron+; nothing for Humble, where the plugin ignores the range): nothing of this test
# leaves the machine.
CYCLONEDDS_LOOPBACK = (
    "<CycloneDDS><Domain><General><Interfaces><NetworkInterface address=\"127.0.0.1\"/></Interfaces>"
    "<AllowMulticast>false</AllowMulticast></General><Discovery><ParticipantIndex>auto</ParticipantIndex>"
    "<MaxAutoParticipantIndex>32</MaxAutoParticipantIndex><Peers><Peer address=\"localhost\"/></Peers>"
    "</Discovery></Domain></CycloneDDS>"
)


def _die_with_parent():
    # Linux: SIGKILL each child when the test process dies, so a killed pytest leaves no bridge behind.
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def daemon_config(tmp_path, stamped):
    """deploy/asyncshield.toml as shipped (it runs the embedded model), with the TwistStamped switch when
    asked: the test runs the configuration a robot gets."""
    text = DAEMON_CONFIG.read_text()
    if stamped:
        old = "cmd_vel_stamped = false"
        assert text.count(old) == 1, f"deploy/asyncshield.toml no longer has {old!r}"
        text = text.replace(old, "cmd_vel_stamped = true")
    path = tmp_path / ("asyncshield-stamped.toml" if stamped else "asyncshield.toml")
    path.write_text(text)
    return path


class Stack:
    """One bridge + daemon + DDS robot + cloud run. `bridge_ns`: the bridge's namespace option;
    `ros_ns`: the ROS graph's own namespace; `zenoh_ns`: the daemon's and the cloud's namespace."""

    def __init__(self, tmp_path, *, bridge_ns="", ros_ns="", zenoh_ns="", stamped=False, transport="dds",
                 goal=(6.0, 0.0), log_odom=False, distro="jazzy"):
        for exe in (BRIDGE, DAEMON):
            if not exe.exists():
                raise FileNotFoundError(f"{exe} is missing: run scripts/ros2dds-e2e (it builds both)")
        self.tmp = Path(tmp_path)
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        # A random DDS domain: concurrent runs on one machine never see each other's participants.
        self.domain = random.randrange(1, 200)
        self.procs = {}
        self.logs = {}
        self.events = queue.Queue()
        self.opts = dict(bridge_ns=bridge_ns, ros_ns=ros_ns, zenoh_ns=zenoh_ns, stamped=stamped,
                         transport=transport, goal=goal, log_odom=log_odom, distro=distro)

    def _spawn(self, name, argv, env=None, stdin=False, stdout_pipe=True):
        log = open(self.tmp / f"{name}.log", "w")
        self.logs[name] = self.tmp / f"{name}.log"
        proc = subprocess.Popen(argv, stdin=subprocess.PIPE if stdin else subprocess.DEVNULL,
                                stdout=subprocess.PIPE if stdout_pipe else log, stderr=log, text=True,
                                env={**os.environ, **(env or {})}, preexec_fn=_die_with_parent)
        self.procs[name] = proc
        return proc

    @staticmethod
    def _first_line(proc, name, prefix, timeout_s):
        box = []
        reader = threading.Thread(target=lambda: box.append(proc.stdout.readline()), daemon=True)
        reader.start()
        reader.join(timeout_s)
        line = box[0] if box else ""
        assert line.startswith(prefix) or line.startswith('{"event": "' + prefix), \
            f"{name} did not start within {timeout_s} s (got {line!r}, exit {proc.poll()})"
        return line

    def _wait_in_log(self, name, text, timeout_s):
        # Zenoh's logger writes to stdout too: the bridge's whole output goes to its log file (a pipe nobody
        # reads would fill and block it), and its `ready` line is looked for there.
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if text in self.logs[name].read_text(errors="replace"):
                return
            assert self.procs[name].poll() is None, f"{name} exited\n{self.diagnosis()}"
            time.sleep(0.05)
        raise AssertionError(f"{name} did not print {text!r} within {timeout_s} s\n{self.diagnosis()}")

    def start(self):
        o = self.opts
        t0 = time.monotonic()
        # Always the bridge: it is the Zenoh router, and the Zenoh-native baseline goes through the same process.
        argv = [str(BRIDGE), "-c", str(BRIDGE_CONFIG), "-l", self.endpoint, "-d", str(self.domain)]
        if o["bridge_ns"]:
            argv += ["-n", o["bridge_ns"]]
        self.bridge_argv = argv
        self.start_bridge("bridge")
        robot_argv = [sys.executable, str(HERE / "robot_graph.py"), "--transport", o["transport"],
                      "--domain", str(self.domain), "--distro", o["distro"]]
        if o["transport"] == "zenoh":
            robot_argv += ["--zenoh-connect", self.endpoint, "--zenoh-namespace", o["zenoh_ns"]]
        if o["ros_ns"]:
            robot_argv += ["--ros-namespace", o["ros_ns"]]
        if o["stamped"]:
            robot_argv.append("--stamped")
        if o["log_odom"]:
            robot_argv.append("--log-odom")
        robot = self._spawn("robot", robot_argv, stdin=True)
        self._first_line(robot, "robot", "ready", 60)
        threading.Thread(target=self._pump, args=(robot,), daemon=True).start()
        cloud_argv = [sys.executable, str(ROOT / "examples" / "cloud_vla.py"), "--connect", self.endpoint,
                      "--goal", str(o["goal"][0]), str(o["goal"][1]), "--duration-s", "300"]
        if o["zenoh_ns"]:
            cloud_argv += ["--namespace", o["zenoh_ns"]]
        cloud = self._spawn("cloud", cloud_argv)
        self._first_line(cloud, "cloud", "ready", 60)
        daemon_argv = [str(DAEMON), "run", "-c", str(daemon_config(self.tmp, o["stamped"])), "--connect",
                       self.endpoint]
        if o["zenoh_ns"]:
            daemon_argv += ["--namespace", o["zenoh_ns"]]
        self._spawn("daemon", daemon_argv, stdout_pipe=False)
        self.started_s = time.monotonic() - t0
        return self

    def start_bridge(self, name):
        self._spawn(name, self.bridge_argv, stdout_pipe=False,
                    env={"ROS_DISTRO": self.opts["distro"], "CYCLONEDDS_URI": CYCLONEDDS_LOOPBACK, "NO_COLOR": "1",
                         "RUST_LOG": os.environ.get("BRIDGE_LOG", "z=info")})
        self._wait_in_log(name, "ready: zenoh id", 30)

    def kill_bridge(self):
        """SIGKILL, as a crash: no goodbye on either side."""
        proc = self.procs.pop("bridge")
        proc.kill()
        proc.wait()
        self.procs["bridge (killed)"] = proc

    def _pump(self, proc):
        for line in proc.stdout:
            try:
                self.events.put(json.loads(line))
            except json.JSONDecodeError:
                self.events.put({"event": "garbage", "line": line})
        self.events.put({"event": "eof"})

    def zenoh_keys(self, seconds):
        """Every key published on the bridge's Zenoh side during `seconds`, seen by a plain Zenoh client."""
        import zenoh

        conf = zenoh.Config()
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("connect/endpoints", json.dumps([self.endpoint]))
        keys = set()
        with zenoh.open(conf) as session:
            sub = session.declare_subscriber("**", lambda sample: keys.add(str(sample.key_expr)))
            time.sleep(seconds)
            sub.undeclare()
        return keys

    def send(self, command):
        self.procs["robot"].stdin.write(command + "\n")
        self.procs["robot"].stdin.flush()

    def next_event(self, deadline):
        """The robot's next event, or None once the monotonic `deadline` has passed."""
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            try:
                event = self.events.get(timeout=left)
            except queue.Empty:
                return None
            if event["event"] == "eof":
                raise AssertionError(f"the robot graph exited: {self.diagnosis()}")
            return event

    def diagnosis(self, tail=2500):
        parts = []
        for name, path in self.logs.items():
            code = self.procs[name].poll()
            parts.append(f"--- {name} (exit {code}) ---\n{path.read_text()[-tail:]}")
        return "\n".join(parts)

    def stop(self):
        """Ends every process; returns the daemon's exit code (0 on SIGTERM is its clean stop)."""
        robot = self.procs.get("robot")
        if robot is not None and robot.poll() is None:
            try:
                self.send("quit")
            except (BrokenPipeError, OSError):
                pass
        codes = {}
        for name in ("daemon", "cloud", "robot", "bridge", "bridge (restarted)"):
            proc = self.procs.get(name)
            if proc is None:
                continue
            if name != "robot" and proc.poll() is None:
                proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            codes[name] = proc.returncode
        return codes
