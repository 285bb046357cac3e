"""Fault-injecting relay for tests and studies: delays or drops consensus messages.

Subscribes ``<swarm>/<name>/consensus`` of the given agents (``<swarm>``: the
relay's namespace; names from ``names``, default ``agent_<id>``) and republishes
each message on ``<prefix>/<name>/consensus`` after ``delay_s`` seconds, dropping
every ``drop_every``-th message of each agent (0: none; 40 drops steps 39, 79, ...). Agents started with
``-p consensus_prefix:=<prefix>`` then hear their neighbours only through it.

Defined behaviour of the swarm (tests in test_reliability.py): a delay shorter
than the agents' step_timeout only slows the lockstep, the results stay bit for
bit the same; a dropped message (reliable QoS would have retransmitted it, the
relay does not) stops the run within step_timeout with a message naming the
agent, the neighbour and the step.
"""
import sys
import time
from collections import deque

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter

from blf_core.graph import default_name
from blf_ros import interface as ri
from blf_ros.runtime import node_arguments, wall_timer
from blf_swarm_msgs.msg import ConsensusState


class RelayNode(Node):
    def __init__(self):
        super().__init__("blf_relay", start_parameter_services=ri.param_services())
        self.declare_parameter("agents", [1], ri.describe("agent ids whose consensus topics are relayed"))
        self.declare_parameter("names", Parameter.Type.STRING_ARRAY,
                               ri.describe("the agents' names (topology.names; default agent_<id>)"))
        self.declare_parameter("prefix", "/blf_relay", ri.describe("namespace of the relayed topics"))
        self.declare_parameter("delay_s", 0.0, ri.describe("delay of every message, s", 0.0, 60.0))
        self.declare_parameter("drop_every", 0, ri.describe("drop every n-th message (0: none)", imin=0,
                                                         imax=10 ** 9))
        self.declare_parameter("qos_depth", 50, ri.describe("history depth", imin=1, imax=10000))
        self.declare_parameter("watchdog", 5.0, ri.describe(
            "deadline / liveliness lease offered, s: at most what the agents request (step_timeout / 2, "
            "5 s by default), or DDS does not match them", 0.01, 3600.0))
        ids = list(self.get_parameter("agents").value)
        names = list(ri.optional(self, "names") or [default_name(a) for a in ids])
        if len(names) != len(ids):
            raise SystemExit(f"blf_relay: error: parameter names: {len(names)} names for agents {ids}")
        ns = self.get_namespace()
        prefix = self.get_parameter("prefix").value
        self.delay = float(self.get_parameter("delay_s").value)
        self.drop_every = int(self.get_parameter("drop_every").value)
        depth = int(self.get_parameter("qos_depth").value)
        qos_in = ri.lockstep_qos(depth, reader=True)
        qos_out = ri.lockstep_qos(depth, watchdog=float(self.get_parameter("watchdog").value))
        self.queue = deque()
        self.count = {}
        self.dropped = []
        for name in names:
            pub = self.create_publisher(ConsensusState, ri.join(prefix, name, "consensus"), qos_out)
            self.create_subscription(ConsensusState, ri.join(ns, name, "consensus"),
                                     lambda m, pub=pub: self.on_msg(pub, m), qos_in)
        wall_timer(self, 0.001, self.flush)
        self.get_logger().info(f"relaying consensus of agents {ids} to {prefix} with delay {self.delay} s, "
                               f"dropping every {self.drop_every or 'no'} message")

    def on_msg(self, pub, m):
        n = self.count[m.agent_id] = self.count.get(m.agent_id, 0) + 1
        if self.drop_every and n % self.drop_every == 0:
            self.dropped.append((m.agent_id, m.step))
            self.get_logger().warning(f"dropped consensus of agent {m.agent_id} step {m.step}")
            return
        self.queue.append((time.monotonic() + self.delay, pub, m))
        self.flush()

    def flush(self):
        now = time.monotonic()
        while self.queue and self.queue[0][0] <= now:
            _, pub, m = self.queue.popleft()
            pub.publish(m)


def main(args=None):
    argv = sys.argv if args is None else args
    ap, own = node_arguments(argv, "relay", "The fault-injecting relay of consensus messages: republishes the "
                             "given agents' consensus topics under another prefix, delayed or with some dropped "
                             "(for tests and studies; runs until Ctrl-C).")
    ap.parse_args(own)
    rclpy.init(args=argv)
    node = None
    try:
        node = RelayNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
