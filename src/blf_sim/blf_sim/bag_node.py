"""MCAP recorder node: every topic of a swarm run into one ``run.mcap``.

Subscribes to every blf topic of the scenario's agents (state, consensus,
control, fault, pose), ``/blf/markers``, ``/blf/sim/status`` and ``/clock`` as
raw CDR bytes (no deserialisation) and writes them with the ``mcap`` library,
schema encoding ``ros2msg`` and message encoding ``cdr``: the layout rosbag2's
MCAP storage uses, so Foxglove Studio, PlotJuggler and ``ros2 bag info/play`` on
a real install open the file. It stops when the simulator reports
``completed`` or ``stopped: ...`` (after a short drain), or on SIGINT/SIGTERM,
and always closes the file properly.
"""
import pathlib
import re
import struct
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile
from std_msgs.msg import String

from blf_ros import interface as ri
from blf_ros import wire as bw
from blf_ros.cdr import Codec
from blf_ros.executor import make_executor
from blf_ros.runtime import launcher_gone, profiled
from blf_core.errors import BlfError, ConfigError

PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32",
              "int64", "uint64", "string", "wstring"}


def _share_dir(pkg):
    from ament_index_python.packages import get_package_share_directory
    return pathlib.Path(get_package_share_directory(pkg))


def msg_text(pkg, name):
    return (_share_dir(pkg) / "msg" / f"{name}.msg").read_text()


def _deps(pkg, text):
    """(package, name) of every non-primitive field type in a .msg text."""
    out = []
    for line in text.splitlines():
        tokens = line.split("#", 1)[0].split()
        if len(tokens) < 2 or "=" in tokens[1]:        # blank, comment or constant
            continue
        ftype = re.sub(r"(<=\d+)?(\[.*\])?$", "", tokens[0])     # bounded string, array suffix
        if ftype in PRIMITIVES:
            continue
        if "/" in ftype:
            p, n = ftype.split("/")[0], ftype.split("/")[-1]
        elif ftype == "Header":
            p, n = "std_msgs", "Header"
        else:
            p, n = pkg, ftype
        out.append((p, n))
    return out


def ros2msg_schema(type_name):
    """The ``ros2msg`` schema of 'pkg/msg/Name': its .msg text, then every dependency's
    after a line of 80 '=' and ``MSG: pkg/Name`` (rosbag2's format)."""
    pkg, _, name = type_name.split("/")
    main = msg_text(pkg, name)
    seen, order, stack = set(), [], list(_deps(pkg, main))
    while stack:
        p, n = stack.pop(0)
        if (p, n) in seen:
            continue
        seen.add((p, n))
        t = msg_text(p, n)
        order.append((p, n, t))
        stack.extend(_deps(p, t))
    parts = [main.rstrip("\n")]
    for p, n, t in order:
        parts.append("=" * 80 + f"\nMSG: {p}/{n}\n" + t.rstrip("\n"))
    return "\n".join(parts) + "\n"


def topics_of(ids):
    """(topic, type, lockstep?) of a run with agents *ids*."""
    out = []
    for a in ids:
        out += [(ri.state_topic(a), "blf_swarm_msgs/msg/AgentState", True),
                (ri.consensus_topic(a), "blf_swarm_msgs/msg/ConsensusState", True),
                (ri.control_topic(a), "blf_swarm_msgs/msg/AgentControl", True),
                (ri.fault_topic(a), "std_msgs/msg/String", "status"),
                (ri.pose_topic(a), "geometry_msgs/msg/PoseStamped", False)]
    out += [(ri.MARKERS_TOPIC, "visualization_msgs/msg/MarkerArray", False),
            (ri.STATUS_TOPIC, "std_msgs/msg/String", "status"),
            ("/clock", "rosgraph_msgs/msg/Clock", False)]
    return out


_STRING = Codec(String)


def _status_run(data):
    """Run id of a serialized std_msgs/String status or fault message (None if untagged or malformed)."""
    try:
        return ri.untag(_STRING.decode(data).data)[0]
    except (ValueError, IndexError, struct.error):     # bytes of a stranger (UnicodeDecodeError is a ValueError)
        return None


class BagNode(Node):
    def __init__(self):
        super().__init__("blf_bag", start_parameter_services=ri.param_services())
        scn, self.timeout, depth, run_id = ri.declare_run_parameters(self)
        # with a run id (blf-launch gives one), other runs' lockstep and status messages are
        # dropped; without, everything on the topics is recorded
        self.run = ri.RunIdentity(self, run_id) if run_id else None
        self.dropped = 0
        wires = {"blf_swarm_msgs/msg/AgentState": bw.STATE_WIRE, "blf_swarm_msgs/msg/AgentControl": bw.CONTROL_WIRE,
                 "blf_swarm_msgs/msg/ConsensusState": bw.consensus_wire(scn.n)}
        self.declare_parameter("mcap_file", "", ri.describe("output .mcap file"))
        path = self.get_parameter("mcap_file").value
        if not path:
            raise ConfigError("parameter mcap_file: not set (-p mcap_file:=runs/NAME/run.mcap)")
        from mcap.writer import CompressionType, Writer
        self.path = pathlib.Path(path)
        self.tmp = self.path.with_name("." + self.path.name + ".tmp")
        self.f = open(self.tmp, "wb")
        self.w = Writer(self.f, compression=CompressionType.ZSTD)
        self.w.start(profile="ros2", library="blf-swarm")
        self.count = 0
        self.write_error = None
        self.end_at = None
        schemas = {}
        self.lockstep_subs = []       # subscriptions whose publishers must be matched before the run
        import importlib
        for topic, tname, kind in topics_of(scn.graph.agent_ids):
            if tname not in schemas:
                schemas[tname] = self.w.register_schema(name=tname, encoding="ros2msg",
                                                        data=ros2msg_schema(tname).encode())
            ch = self.w.register_channel(topic=topic, message_encoding="cdr", schema_id=schemas[tname])
            pkg, sub, name = tname.split("/")
            cls = getattr(importlib.import_module(f"{pkg}.{sub}"), name)
            qos = ri.lockstep_qos(depth, reader=True) if kind is True else (ri.STATUS_QOS if kind == "status"
                                                                else QoSProfile(depth=50))
            run_of = wires[tname].run_of if kind is True else (_status_run if kind == "status" else None)
            sub = self.create_subscription(
                cls, topic, lambda data, ch=ch, topic=topic, run_of=run_of: self.on_msg(ch, topic, data, run_of),
                qos, raw=True)
            if kind is True:
                self.lockstep_subs.append(sub)
        self.pub_ready = self.create_publisher(String, ri.RECORDER_TOPIC, ri.STATUS_QOS)
        self.ready = False
        self.create_timer(0.05, self.on_timer)
        self.get_logger().info(f"recording {len(topics_of(scn.graph.agent_ids))} topics to {self.path}")

    def on_msg(self, ch, topic, data, run_of):
        if self.run is not None and run_of is not None and not self.run.ours(run_of(data), topic):
            self.dropped += 1
            return
        if self.write_error is not None:
            return
        now = time.time_ns()
        try:
            self.w.add_message(channel_id=ch, log_time=now, publish_time=now, data=data, sequence=self.count)
        except OSError as exc:
            # disk full: the run goes on (its record is the simulator's); the file keeps what it has
            self.write_error = f"{self.tmp}: {exc.strerror or exc}"
            self.get_logger().error(f"mcap: cannot write {self.write_error}; recording stopped after "
                                    f"{self.count} messages")
            return
        self.count += 1
        if topic == ri.STATUS_TOPIC and (b"completed" in data or b"stopped" in data) and self.end_at is None:
            self.end_at = time.monotonic() + 1.0          # drain what is still in flight

    def on_timer(self):
        if launcher_gone():
            raise SystemExit(0)                             # close the file: what is recorded is kept
        if not self.ready and all(s.get_publisher_count() >= 1 for s in self.lockstep_subs):
            # every state, consensus and control publisher is matched to this recorder: from now on
            # nothing of the lockstep can be published before the recorder hears it
            self.ready = True
            self.pub_ready.publish(String(data=ri.tag(self.run.run_id if self.run else 0, "ready")))
        if self.end_at is not None and time.monotonic() > self.end_at:
            raise SystemExit(0)

    def close(self):
        try:
            self.w.finish()
            self.f.close()
        except OSError as exc:
            self.write_error = self.write_error or f"{self.tmp}: {exc.strerror or exc}"
        self.tmp.replace(self.path)
        if self.write_error:
            size = self.path.stat().st_size
            kept = (f"{self.path} keeps the {size} bytes written before, without an index (a streaming reader "
                    "reads the complete messages in them)" if size else f"nothing of it reached {self.path}")
            print(f"mcap: error: cannot write {self.write_error}: recording stopped after {self.count} messages; "
                  f"{kept}", flush=True)
            return
        print(f"mcap: {self.count} messages in {self.path}", flush=True)
        if self.run is not None and self.run.foreign:
            print(f"mcap: warning: dropped {self.dropped} lockstep and status messages of other runs "
                  f"{sorted(str(f['run_id']) for f in self.run.foreign)} in this domain; the pose, marker and /clock "
                  "topics carry no run id and may hold some of theirs", flush=True)


def main(args=None):
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = BagNode()
        ex = make_executor()
        ex.add_node(node)
        ex.spin()
    except SystemExit:
        pass
    except (BlfError, rclpy.exceptions.ParameterException) as exc:
        print(f"blf_bag: error: {exc}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.close()
            code = code or (1 if node.write_error else 0)
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(profiled(main, "bag"))
