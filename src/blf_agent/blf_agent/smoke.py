"""Two-process smoke check of the ROS 2 set-up: a publisher and a subscriber.

``smoke pub`` publishes ``blf_swarm_msgs/AgentState`` on ``/blf_smoke`` until it
has been matched by a subscriber and has sent ``--count`` messages;
``smoke sub`` waits for ``--count`` of them and prints a summary.
Both give up after ``--timeout`` seconds with a message and exit code 1.
"""

import argparse
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy

from blf_swarm_msgs.msg import AgentState

TOPIC = "/blf_smoke"
QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _pub(node, count, deadline):
    pub = node.create_publisher(AgentState, TOPIC, QOS)
    while pub.get_subscription_count() == 0:
        if time.monotonic() > deadline:
            raise TimeoutError(f"no subscriber matched {TOPIC}")
        rclpy.spin_once(node, timeout_sec=0.05)
    for k in range(count):
        msg = AgentState(step=k, agent_id=1)
        msg.position = [float(k), 0.0, 1.0]
        pub.publish(msg)
    # keep the node alive until the subscriber has gone (it received everything)
    while pub.get_subscription_count() > 0 and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    print(f"smoke pub: sent {count} messages on {TOPIC}")


def _sub(node, count, deadline):
    got = []
    node.create_subscription(AgentState, TOPIC, lambda m: got.append(m.step), QOS)
    while len(got) < count:
        if time.monotonic() > deadline:
            raise TimeoutError(f"received {len(got)} of {count} messages on {TOPIC}")
        rclpy.spin_once(node, timeout_sec=0.05)
    if got != list(range(count)):
        raise RuntimeError(f"messages out of order or duplicated: {got[:10]}...")
    print(f"smoke sub: received steps 0..{count - 1} in order on {TOPIC}")


def main(argv=None):
    ap = argparse.ArgumentParser(
        prog="smoke",
        description=__doc__.splitlines()[0],
        epilog=f"Run 'smoke sub' and 'smoke pub' in two shells with the same ROS_DOMAIN_ID; "
        f"the messages are blf_swarm_msgs/AgentState on {TOPIC}. Exit codes: 0 "
        "every message sent / received in order; 1 otherwise (time-out, Ctrl-C).",
    )
    ap.add_argument("role", choices=["pub", "sub"], help="pub: publish the messages; sub: receive and check them")
    ap.add_argument("--count", type=int, default=20, metavar="N", help="messages to send / receive (default 20)")
    ap.add_argument(
        "--timeout", type=float, default=20.0, metavar="S", help="give up after S seconds, exit 1 (default 20)"
    )
    args = ap.parse_args(argv)
    rclpy.init()
    node = rclpy.create_node(f"blf_smoke_{args.role}")
    try:
        (_pub if args.role == "pub" else _sub)(node, args.count, time.monotonic() + args.timeout)
        return 0
    except (TimeoutError, RuntimeError) as exc:
        print(f"smoke {args.role}: error: {exc}", file=sys.stderr)
        return 1
    except (KeyboardInterrupt, ExternalShutdownException):
        return 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
