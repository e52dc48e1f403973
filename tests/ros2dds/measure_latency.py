"""What the zenoh-bridge-ros2dds hop adds: the same robot, daemon and cloud, once with the robot on DDS behind
the bridge and once with the robot publishing the same CDR bytes straight on Zenoh (through the same router
process, so only the DDS legs differ).

Per run (after the daemon tracks, `--seconds` long):
- odometry published → the next `cmd_vel` received by the robot (every odometry sample; the 20 Hz tick's phase
  against the 50 Hz odometry is most of it);
- the odometry hop alone: the robot's publication → a Zenoh subscriber on the router (matched by stamp);
- the `cmd_vel` hop alone: that Zenoh subscriber → the robot (matched by the TwistStamped stamp).
Both runs use `control.cmd_vel_stamped = true` so that each command can be matched. Run it with
`scripts/ros2dds-e2e --measure 30`.
"""

import argparse
import json
import struct
import tempfile
import threading
import time

import zenoh

from harness import Stack


def quantiles(values):
    values = sorted(values)
    if not values:
        return {"n": 0}
    pick = lambda q: values[min(len(values) - 1, int(q * len(values)))]  # noqa: E731
    return {"n": len(values), "min": values[0], "p50": pick(0.5), "p90": pick(0.9), "p99": pick(0.99),
            "max": values[-1]}


def stamp_of(payload):
    # ROS 2 CDR, little-endian: 4-byte encapsulation header, then header.stamp.{sec: int32, nanosec: uint32}.
    return list(struct.unpack_from("<iI", payload, 4))


def run(transport, seconds, tmp):
    stack = Stack(tmp, transport=transport, stamped=True, goal=(200.0, 0.0), log_odom=True)
    probe_odom, probe_cmd = {}, {}
    lock = threading.Lock()

    def on(store):
        def callback(sample):
            arrival = time.monotonic()
            with lock:
                store.setdefault(tuple(stamp_of(sample.payload.to_bytes())), arrival)
        return callback

    conf = zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([stack.endpoint]))
    odom_pub, cmd_recv = {}, {}
    try:
        stack.start()
        with zenoh.open(conf) as session:
            subs = [session.declare_subscriber("odom", on(probe_odom)),  # noqa: F841 (kept alive)
                    session.declare_subscriber("cmd_vel", on(probe_cmd))]
            deadline = time.monotonic() + 60
            moving = 0
            while moving < 10:  # tracking: the cloud's intents arrive and the robot moves
                event = stack.next_event(deadline)
                assert event is not None, stack.diagnosis()
                if event["event"] == "cmd_vel" and event["twist"][0] > 0.05:
                    moving += 1
            stack.send("reset_latency")
            end = time.monotonic() + seconds
            while (event := stack.next_event(end)) is not None:
                if event["event"] == "odom":
                    odom_pub[tuple(event["stamp"])] = event["t"]
                elif event["event"] == "cmd_vel":
                    cmd_recv[tuple(event["stamp"])] = event["t"]
    finally:
        stack.stop()
    summary = None
    deadline = time.monotonic() + 10
    while (event := stack.next_event(deadline)) is not None:
        if event["event"] == "summary":
            summary = event
            break
    assert summary is not None, stack.diagnosis()
    with lock:
        odom_hop = [probe_odom[s] - t for s, t in odom_pub.items() if s in probe_odom]
        cmd_hop = [t - probe_cmd[s] for s, t in cmd_recv.items() if s in probe_cmd]
    return {"odom_to_cmd_vel_s": summary["latency_s"], "samples": summary["latency_samples"],
            "odom_hop_s": quantiles(odom_hop), "cmd_vel_hop_s": quantiles(cmd_hop)}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0)
    args = parser.parse_args()
    results = {}
    for transport in ("dds", "zenoh"):
        with tempfile.TemporaryDirectory() as tmp:
            results[transport] = run(transport, args.seconds, tmp)
        print(json.dumps({transport: results[transport]}), flush=True)
    ms = lambda v: f"{v * 1000:.2f}" if v is not None else "-"  # noqa: E731
    print("\n| robot on | what | n | p50 ms | p99 ms | max ms |\n|---|---|---|---|---|---|")
    for transport, r in results.items():
        label = "DDS behind the bridge" if transport == "dds" else "Zenoh (no bridge)"
        e2e = r["odom_to_cmd_vel_s"]
        print(f"| {label} | odometry → next cmd_vel | {r['samples']} | {ms(e2e['p50'])} | {ms(e2e['p99'])} | "
              f"{ms(e2e['max'])} |")
        for name, key in (("odometry → Zenoh subscriber", "odom_hop_s"), ("Zenoh subscriber → cmd_vel", "cmd_vel_hop_s")):
            q = r[key]
            print(f"| {label} | {name} | {q['n']} | {ms(q.get('p50'))} | {ms(q.get('p99'))} | {ms(q.get('max'))} |")


if __name__ == "__main__":
    main()
