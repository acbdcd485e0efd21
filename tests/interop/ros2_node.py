#!/usr/bin/env python3
"""A ROS 2-style node, written only with clients nobody in this project wrote, that
drives robot 0 of a `formation run --transport zenoh` world.

It uses eclipse-zenoh for the link, rosbags' Jazzy typestore for the ROS 2 types (CDR
decoding and encoding, and the RIHS01 type hashes in the key expressions, computed
here rather than copied from our code) and the mcap package to read the world's log
afterwards. It:

1. starts the world: `formation run defensive --transport zenoh --external-robots 0`;
2. announces itself with a Twist on robot_0/cmd_vel (rmw_zenoh key, with rmw_zenoh's
   33-byte attachment), as the world waits for an external robot's first Twist;
3. decodes every robot_0/scan as a sensor_msgs/msg/LaserScan and checks its beam count,
   frame and attachment, and answers each scan with a Twist (forward SPEED, yaw YAW);
4. after the world exits, reads the MCAP log: every command the world logged for robot 0
   is that Twist, bit for bit, and robot 0 drove forward.

Usage: ros2_node.py FORMATION_BINARY WORK_DIR. Exit 0 when every check passes.
"""

import json
import math
import os
import queue
import socket
import struct
import subprocess
import sys
import time

import zenoh
from mcap.reader import make_reader
from rosbags.typesys import Stores, get_typestore

BEAMS = 360  # the defensive scenario's lidar
STEPS = 200
SPEED = 0.3
YAW = 0.05


def rmw_zenoh_key(ts, topic, typename):
    """<domain>/<topic>/<pkg>::msg::dds_::<Name>_/<RIHS01 hash> (rmw_zenoh docs/design.md)."""
    pkg, _, name = typename.split("/")
    return f"0/{topic.strip('/')}/{pkg}::msg::dds_::{name}_/{ts.hash_rihs01(typename)}"


def attachment(seq, stamp_ns, gid):
    """rmw_zenoh's attachment: i64 sequence, i64 timestamp, u8 length 16, 16-byte gid."""
    return struct.pack("<qqB", seq, stamp_ns, 16) + gid


def fail(msg):
    print(f"FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


def main():
    formation, work = sys.argv[1], sys.argv[2]
    os.makedirs(work, exist_ok=True)
    log = os.path.join(work, "external.mcap")
    summary = os.path.join(work, "external.json")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    endpoint = f"tcp/127.0.0.1:{port}"
    world = subprocess.Popen(
        [formation, "run", "defensive", "--seed", "1", "--steps", str(STEPS), "--quiet",
         "--transport", "zenoh", "--zenoh-listen", endpoint, "--external-robots", "0",
         "--connect-timeout-s", "30", "--out", log, "--summary", summary])

    ts = get_typestore(Stores.ROS2_JAZZY)
    Twist = ts.types["geometry_msgs/msg/Twist"]
    Vector3 = ts.types["geometry_msgs/msg/Vector3"]
    twist = bytes(ts.serialize_cdr(
        Twist(linear=Vector3(x=SPEED, y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=YAW)),
        "geometry_msgs/msg/Twist"))
    scan_key = rmw_zenoh_key(ts, "/robot_0/scan", "sensor_msgs/msg/LaserScan")
    cmd_key = rmw_zenoh_key(ts, "/robot_0/cmd_vel", "geometry_msgs/msg/Twist")

    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    config.insert_json5("connect/timeout_ms", "20000")
    session = None
    deadline = time.time() + 20
    while session is None:
        try:
            session = zenoh.open(config)
        except Exception as e:  # the world may not listen yet
            if time.time() > deadline or world.poll() is not None:
                fail(f"cannot reach the world at {endpoint}: {e}")
            time.sleep(0.2)
    scans = queue.Queue()
    _subscriber = session.declare_subscriber(scan_key, scans.put)
    cmd_vel = session.declare_publisher(cmd_key)
    gid = b"python-rosbags-0"
    seq = 0

    def publish():
        nonlocal seq
        seq += 1
        cmd_vel.put(twist, attachment=attachment(seq, time.time_ns(), gid))

    received, last_seq = 0, 0
    while world.poll() is None:
        try:
            sample = scans.get(timeout=0.05)
        except queue.Empty:
            sample = None
        if sample is None:
            if received == 0:
                publish()  # announce until the world starts the lockstep
            continue
        msg = ts.deserialize_cdr(sample.payload.to_bytes(), "sensor_msgs/msg/LaserScan")
        if len(msg.ranges) != BEAMS:
            fail(f"scan has {len(msg.ranges)} ranges, the scenario has {BEAMS} beams")
        if msg.header.frame_id != "robot_0/lidar":
            fail(f"scan frame {msg.header.frame_id!r}")
        if abs(msg.angle_increment * BEAMS - 2 * math.pi) > 1e-4:
            fail(f"angle_increment {msg.angle_increment} does not cover a revolution")
        att = sample.attachment
        if att is None or len(att.to_bytes()) != 33:
            fail("scan sample lacks rmw_zenoh's 33-byte attachment")
        seq_in = struct.unpack_from("<q", att.to_bytes())[0]
        if seq_in <= last_seq:
            fail(f"attachment sequence {seq_in} after {last_seq}")
        last_seq = seq_in
        received += 1
        publish()
    session.close()
    if world.returncode != 0:
        fail(f"world exited {world.returncode}")
    if received < STEPS:
        fail(f"decoded {received} scans of {STEPS}")

    with open(summary) as f:
        s = json.load(f)
    if s["failed_robots"]:
        fail(f"failed robots: {s['failed_robots']}")
    commands, first, last = 0, None, None
    with open(log, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(
                topics=["/robot_0/command", "/ground_truth"]):
            m = json.loads(message.data)
            if channel.topic == "/robot_0/command":
                commands += 1
                if (m["forward"], m["lateral"], m["yaw_rate"]) != (SPEED, 0.0, YAW):
                    fail(f"robot 0 commanded {m}, not the Twist")
            else:
                pose = m["poses"][0]
                first = first or pose
                last = pose
    if commands != STEPS:
        fail(f"{commands} commands of robot 0 in the log, expected {STEPS}")
    moved = (last["x"] - first["x"]) * math.cos(first["heading"]) + \
            (last["y"] - first["y"]) * math.sin(first["heading"])
    if moved < 0.5 * SPEED * STEPS * 0.05:
        fail(f"robot 0 moved {moved:.2f} m forward in {STEPS * 0.05} s at {SPEED} m/s")
    print(f"ok: {received} LaserScans of {BEAMS} beams decoded by rosbags; {commands} Twists "
          f"taken as robot 0's command; it drove {moved:.2f} m forward")


if __name__ == "__main__":
    main()
