"""The Python cloud client drives the real daemon: examples/cloud_vla.py (eclipse-zenoh + rosbags CDR) against
the simulated robot (examples/sim_robot, which hosts the Zenoh router) and the `asyncshield` daemon binary,
three processes on loopback. In an empty map its straight-line "VLA" must bring the robot to the goal.

The binaries are the debug builds in $CARGO_TARGET_DIR (kit.py).
"""

import json
import re
import subprocess
import sys

from kit import ROOT, binary, free_port


def test_python_cloud_client_brings_the_robot_to_its_goal_through_the_daemon(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    config, summary = tmp_path / "robot.toml", tmp_path / "summary.jsonl"
    # Episode 2: its goal is 1.09 m from the nearest wall. Next to a wall the adapter keeps its clearance and
    # creeps the last decimetres (episode 1's goal, 0.67 m from a wall, timed out in about one run in six).
    robot = subprocess.Popen(
        [binary("examples/sim_robot"), "--listen", endpoint, "--scenario", str(ROOT / "tests/scenarios/live-open.toml"),
         "--first-episode", "2", "--daemon-config", str(config), "--summary-json", str(summary), "--wait-s", "60"],
        stdout=subprocess.PIPE, text=True)
    daemon = cloud = None
    try:
        goal_line = robot.stdout.readline()
        match = re.search(r"goal_odom_m (\S+) (\S+)", goal_line)
        assert match, f"robot did not announce its goal: {goal_line!r}"
        # The cloud first (Python and rosbags take seconds to start on a loaded machine), then the daemon:
        # the robot's episode clock starts when the daemon subscribes.
        cloud = subprocess.Popen(
            [sys.executable, str(ROOT / "examples/cloud_vla.py"), "--connect", endpoint,
             "--goal", match.group(1), match.group(2), "--duration-s", "120"],
            stdout=subprocess.PIPE, text=True)
        ready = cloud.stdout.readline()
        assert ready.startswith("ready"), f"cloud did not start: {ready!r}"
        daemon_log = open(tmp_path / "daemon.log", "w")
        daemon = subprocess.Popen([binary("asyncshield"), "run", "-c", str(config)], stderr=daemon_log)
        robot_out, _ = robot.communicate(timeout=90)
        assert robot.returncode == 0, robot_out
        episode = json.loads(summary.read_text().splitlines()[0])
        diagnosis = (episode, robot_out, (tmp_path / "daemon.log").read_text()[-3000:])
        assert episode["outcome"] == "success", diagnosis
        assert episode["commands_received"] > 0 and episode["commands_rejected"] == 0, episode
    finally:
        for p in (cloud, daemon, robot):
            if p is not None and p.poll() is None:
                p.terminate()
                p.wait(timeout=10)
    # SIGTERM is a clean stop for the daemon.
    assert daemon.returncode == 0
