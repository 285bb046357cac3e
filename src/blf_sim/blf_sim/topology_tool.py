"""``blf-topology``: ask a running real-time swarm to change its graph.

    blf-topology config/topology_ring4_chord.yaml          # the simulator /blf_sim of this domain
    blf-topology ring.yaml --node /swarm/blf_sim --timeout 20

It sets the simulator's parameter ``topology_file`` to the file's absolute path, as
``ros2 param set /blf_sim topology_file FILE`` does on a full ROS 2 install; the
simulator judges the change (connected over the members, inside the a_e barriers:
blf_core.protocol.membership.judge_change), records it, and announces an accepted one to the
agents, which take it ``timing.switch_after`` later.

Exit codes: 0 accepted; 1 refused (the reason is printed), or no simulator answered
within ``--timeout`` s; 2 bad usage (no such file or not a topology file, a bad --node or --timeout).
"""

import math
import os
import re
import sys

from blf_core.errors import ArgumentParser

NODE_RE = re.compile(r"^/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$")
"""A ROS 2 node's fully qualified name: /namespace/name, tokens of letters, digits and _."""


def check_args(args):
    """The error line of a bad *args* (None when they are good): a --node that is not a ROS node
    name, a --timeout outside (0, MAX_TIMEOUT] s, FILE missing or not a topology file (its
    connectivity is judged by the simulator, over the members)."""
    from blf_core.errors import BlfError, short_repr
    from blf_core.limits import TOPOLOGY_MAX_TIMEOUT as MAX_TIMEOUT
    from blf_core.scenario.config import load_topology

    if not NODE_RE.match(args.node):
        return f"--node: {short_repr(args.node)} is not a ROS node name (/namespace/name: letters, digits, _)"
    if not (math.isfinite(args.timeout) and 0 < args.timeout <= MAX_TIMEOUT):
        return f"--timeout: must be in (0, {MAX_TIMEOUT:g}] s, got {args.timeout}"
    if not os.path.isfile(args.file):
        return f"no such file: {args.file}"
    try:
        load_topology(os.path.abspath(args.file), ".", connected=False)
    except BlfError as exc:
        return str(exc)
    return None


def main(argv=None):
    ap = ArgumentParser(
        prog="blf-topology",
        description="Ask the running real-time swarm to take the "
        "topology of FILE (exit 0 accepted, 1 refused or no simulator, 2 bad usage).",
    )
    ap.add_argument(
        "file", metavar="FILE", help="a topology YAML (as topology: takes, e.g. config/topology_ring4.yaml)"
    )
    ap.add_argument("--node", default="/blf_sim", help="the simulator node (default /blf_sim)")
    ap.add_argument("--timeout", type=float, default=10.0, help="s to wait for the simulator's answer (default 10)")
    args = ap.parse_args(argv)
    path = os.path.abspath(args.file)
    error = check_args(args)
    if error:
        print(f"blf-topology: error: {error}", file=sys.stderr)
        return 2
    import rclpy
    from rcl_interfaces.srv import SetParameters
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    rclpy.init(args=[sys.argv[0]])
    node = rclpy.create_node("blf_topology")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        service = "/" + args.node.strip("/") + "/set_parameters"
        client = node.create_client(SetParameters, service)
        if not client.wait_for_service(timeout_sec=args.timeout):
            print(
                f"blf-topology: no simulator answers on {service} within {args.timeout:g} s (is a real-time run "
                "going in this ROS_DOMAIN_ID?)",
                file=sys.stderr,
            )
            return 1
        req = SetParameters.Request()
        req.parameters = [Parameter("topology_file", value=path).to_parameter_msg()]
        future = client.call_async(req)
        ex.spin_until_future_complete(future, timeout_sec=args.timeout)
        if not future.done():
            print(f"blf-topology: {service} did not answer within {args.timeout:g} s", file=sys.stderr)
            return 1
        result = future.result().results[0]
        if result.successful:
            print(f"blf-topology: accepted: {path}")
            return 0
        print(f"blf-topology: refused: {result.reason}")
        return 1
    except KeyboardInterrupt:
        return 1
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
