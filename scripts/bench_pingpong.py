#!/usr/bin/env python3
"""Benchmark (not a test): rclpy ping-pong round trips per second between two
processes, with the QoS and message types of the lockstep (AgentState out,
AgentControl back). The middleware floor for blf-bench.

    python scripts/bench_pingpong.py [--count 2000] [--qos lockstep|volatile]

(BLF_EXECUTOR=lean|single selects the executor.)
"""

import argparse
import os
import subprocess
import sys
import time


def run_pong(args):
    import rclpy
    from blf_ros.executor import make_executor
    from blf_swarm_msgs.msg import AgentControl, AgentState

    rclpy.init()
    node = rclpy.create_node("blf_pong")
    qos = qos_of(args.qos)
    pub = node.create_publisher(AgentControl, "/blf_bench/pong", qos)
    out = AgentControl()

    def on_ping(m):
        out.step = m.step
        pub.publish(out)
        if m.step == args.count - 1:
            raise SystemExit(0)

    node.create_subscription(AgentState, "/blf_bench/ping", on_ping, qos)
    ex = make_executor()
    ex.add_node(node)
    try:
        ex.spin()
    except SystemExit:
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
    finally:
        rclpy.try_shutdown()


def qos_of(kind):
    from blf_ros import interface as ri
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    if kind == "lockstep":
        return ri.lockstep_qos(50)
    return QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)


def run_ping(args):
    import rclpy
    from blf_ros.executor import make_executor
    from blf_swarm_msgs.msg import AgentControl, AgentState

    rclpy.init()
    node = rclpy.create_node("blf_ping")
    qos = qos_of(args.qos)
    pub = node.create_publisher(AgentState, "/blf_bench/ping", qos)
    msg = AgentState()
    state = {"k": 0, "t0": None}

    def on_pong(m):
        if m.step != state["k"]:
            return
        state["k"] += 1
        if state["k"] == args.count:
            raise SystemExit(0)
        msg.step = state["k"]
        pub.publish(msg)

    node.create_subscription(AgentControl, "/blf_bench/pong", on_pong, qos)
    ex = make_executor()
    ex.add_node(node)
    deadline = time.monotonic() + 30
    while pub.get_subscription_count() == 0 or node.count_publishers("/blf_bench/pong") == 0:
        ex.spin_once(timeout_sec=0.05)
        if time.monotonic() > deadline:
            print("ping: no peer", file=sys.stderr)
            return 1
    time.sleep(0.5)
    t0 = time.perf_counter()
    msg.step = 0
    pub.publish(msg)
    try:
        ex.spin()
    except SystemExit:
        pass
    dt = time.perf_counter() - t0
    print(
        f"round trips/s: {args.count / dt:.0f} ({args.count} in {dt:.2f} s, "
        f"executor {os.environ.get('BLF_EXECUTOR', 'lean')}, qos {args.qos})"
    )
    rclpy.try_shutdown()
    return 0


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("role", nargs="?", default="both", choices=["both", "ping", "pong"])
    ap.add_argument("--count", type=int, default=2000)
    ap.add_argument("--qos", default="lockstep", choices=["lockstep", "volatile"])
    args = ap.parse_args(argv)
    if args.role == "pong":
        return run_pong(args)
    if args.role == "ping":
        return run_ping(args)
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    pong = subprocess.Popen(
        [sys.executable, __file__, "pong", "--count", str(args.count), "--qos", args.qos],
        env=env,
        start_new_session=True,
    )
    ping = subprocess.Popen(
        [sys.executable, __file__, "ping", "--count", str(args.count), "--qos", args.qos],
        env=env,
        start_new_session=True,
    )
    rc = 1
    try:
        rc = ping.wait(timeout=120)
    except subprocess.TimeoutExpired:
        print("ping-pong: no result within 120 s", file=sys.stderr)
    finally:
        for p in (ping, pong):  # SIGKILL: a stuck rclpy process was seen ignoring SIGTERM here
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, 9)
                p.wait()
    return rc


if __name__ == "__main__":
    sys.exit(main())
