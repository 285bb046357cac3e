"""MCAP recorder node: every topic of a swarm run into one ``run.mcap``.

Subscribes to every blf topic of the scenario's agents (state, consensus,
control, fault, pose), the markers, the simulator's status and ``/clock`` as
raw CDR bytes (no deserialisation) and writes them with the ``mcap`` library,
schema encoding ``ros2msg`` and message encoding ``cdr``, each channel with
rosbag2's ``offered_qos_profiles`` metadata: the layout rosbag2's MCAP storage
uses, so Foxglove Studio, PlotJuggler and ``ros2 bag info/play`` on a real
install open the file. Log times are simulated time (the message's stamp; the
latest one seen for unstamped messages), publish times the wall clock at receipt. It stops when the simulator reports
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
from rclpy.qos import HistoryPolicy, QoSProfile
from std_msgs.msg import String

from blf_ros import interface as ri
from blf_ros import wire as bw
from blf_ros.cdr import Codec
from blf_ros.executor import make_executor
from blf_ros.runtime import launcher_gone, node_arguments, profiled, wall_timer
from blf_core.errors import BlfError, ConfigError

PRIMITIVES = {
    "bool",
    "byte",
    "char",
    "float32",
    "float64",
    "int8",
    "uint8",
    "int16",
    "uint16",
    "int32",
    "uint32",
    "int64",
    "uint64",
    "string",
    "wstring",
}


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
        if len(tokens) < 2 or "=" in tokens[1]:  # blank, comment or constant
            continue
        ftype = re.sub(r"(<=\d+)?(\[.*\])?$", "", tokens[0])  # bounded string, array suffix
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


def topics_of(graph, ns="/"):
    """(topic, type, kind) of every topic the recorder records for the swarm of *graph* in
    namespace *ns*; kind is "lockstep" (state, consensus, control), "status" (strings
    tagged with the run id) or "viz" (poses, odometry, markers, /clock). The trails
    (``<name>/path``) are left out: they repeat the poses."""
    tp = ri.SwarmTopics(graph, ns)
    out = []
    for a in graph.agent_ids:
        out += [
            (tp.agent(a, "state"), "blf_swarm_msgs/msg/AgentState", "lockstep"),
            (tp.agent(a, "consensus"), "blf_swarm_msgs/msg/ConsensusState", "lockstep"),
            (tp.agent(a, "control"), "blf_swarm_msgs/msg/AgentControl", "lockstep"),
            (tp.agent(a, "fault"), "std_msgs/msg/String", "status"),
            (tp.agent(a, "pose"), "geometry_msgs/msg/PoseStamped", "viz"),
            (tp.agent(a, "odom"), "nav_msgs/msg/Odometry", "viz"),
        ]
    out += [
        (tp.markers, "visualization_msgs/msg/MarkerArray", "viz"),
        (tp.status, "std_msgs/msg/String", "status"),
        (tp.topology, "std_msgs/msg/String", "status"),
        (tp.swarm_status, "blf_swarm_msgs/msg/SwarmStatus", "viz"),
        (tp.swarm_topology, "blf_swarm_msgs/msg/TopologyChange", "viz"),
        ("/clock", "rosgraph_msgs/msg/Clock", "viz"),
    ]
    return out


_STRING = Codec(String)


def _status_run(data):
    """Run id of a serialized std_msgs/String status or fault message (None if untagged or malformed)."""
    try:
        return ri.untag(_STRING.decode(data).data)[0]
    except (ValueError, IndexError, struct.error):  # bytes of a stranger (UnicodeDecodeError is a ValueError)
        return None


STAMP_OFFSET = {
    "blf_swarm_msgs/msg/AgentState": 4,
    "blf_swarm_msgs/msg/ConsensusState": 4,
    "blf_swarm_msgs/msg/AgentControl": 4,
    "geometry_msgs/msg/PoseStamped": 4,
    "rosgraph_msgs/msg/Clock": 4,
    "visualization_msgs/msg/MarkerArray": 8,
}
"""Where the CDR bytes of a type hold a builtin_interfaces/Time (after the 4-byte encapsulation
header: a Header's stamp, Clock's clock; in a MarkerArray, after the sequence length, the first
marker's stamp): that simulated time is the message's MCAP log time."""
_TIME = struct.Struct("<iI")

_DURATION_INFINITE = {"sec": 9223372036, "nsec": 854775807}  # RMW_DURATION_INFINITE


def _duration(d):
    ns = d.nanoseconds
    if ns <= 0 or ns >= 9223372036854775807:  # 0: the default, unset, which rmw reports as infinite
        return dict(_DURATION_INFINITE)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def qos_yaml(profiles):
    """rosbag2's ``offered_qos_profiles`` channel metadata of rclpy QoS profiles: a YAML list in
    the string-enum form rosbag2 writes since its serialization version 9 (Jazzy)."""
    import yaml

    out = []
    for q in profiles:
        out.append(
            {
                "history": q.history.name.lower(),
                "depth": int(q.depth),
                "reliability": q.reliability.name.lower(),
                "durability": q.durability.name.lower(),
                "deadline": _duration(q.deadline),
                "lifespan": _duration(q.lifespan),
                "liveliness": q.liveliness.name.lower(),
                "liveliness_lease_duration": _duration(q.liveliness_lease_duration),
                "avoid_ros_namespace_conventions": bool(q.avoid_ros_namespace_conventions),
            }
        )
    return yaml.safe_dump(out, sort_keys=False)


class BagNode(Node):
    """The recorder: every message of the run's topics into an MCAP file, nothing lost.

    Loss-free by construction on the lockstep topics: its readers are keep-all, and
    it tells the simulator (``recorded K`` on the progress topic) the last step
    of which it holds every state, consensus and control message; the simulator
    stays within ``recorder_window`` steps of it (sim_node), which is less than the
    writers' keep-last depth, so no writer drops a message before the recorder has it.
    The viz topics and /clock are published with the same depth.
    """

    def __init__(self):
        super().__init__("blf_bag", start_parameter_services=ri.param_services())
        scn, self.timeout, depth, run_id = ri.declare_run_parameters(self)
        # with a run id (blf-launch gives one), other runs' lockstep and status messages are
        # dropped; without, everything on the topics is recorded
        self.run = ri.RunIdentity(self, run_id) if run_id else None
        self.dropped = 0
        self.n_lockstep = 3 * scn.n
        self.realtime = scn.timing.mode == "realtime"
        self.wires = {
            "blf_swarm_msgs/msg/AgentState": bw.STATE_WIRE,
            "blf_swarm_msgs/msg/AgentControl": bw.control_wire(scn.n) if self.realtime else bw.CONTROL_WIRE,
            "blf_swarm_msgs/msg/ConsensusState": bw.consensus_wire_of(scn, members=self.realtime),
        }
        self.declare_parameter("mcap_file", "", ri.describe("output .mcap file"))
        ri.refuse_undeclared(self)
        path = self.get_parameter("mcap_file").value
        if not path:
            raise ConfigError("parameter mcap_file: not set (-p mcap_file:=runs/NAME/run.mcap)")
        from mcap.writer import CompressionType, Writer

        self.path = pathlib.Path(path)
        if self.path.name in ("", ".", "..") or self.path.is_dir():
            raise ConfigError(f"parameter mcap_file: {path!r} is a folder, not a file (e.g. runs/NAME/run.mcap)")
        self.tmp = self.path.with_name("." + self.path.name + ".tmp")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.f = open(self.tmp, "wb")
        except OSError as exc:
            raise ConfigError(f"parameter mcap_file: cannot write {self.tmp}: {exc.strerror or exc}") from None
        self.w = Writer(self.f, compression=CompressionType.ZSTD)
        self.w.start(profile="ros2", library="blf-swarm")
        self.count = 0
        self.counts = {}  # topic -> messages recorded
        self.write_error = None
        self.end_at = None
        self.sim_ns = 0  # the latest simulated time seen (ns): log time of unstamped messages
        self.step_count = {}  # step -> lockstep messages recorded of it
        self.through = -1  # every lockstep message of steps <= through is recorded
        self.reported = -1
        self.report_every = max(1, depth // 8)
        self.schemas = {}
        self.channels = {}  # topic -> channel id, registered at its first message
        self.lockstep_subs = []  # subscriptions whose publishers must be matched before the run
        self.topics = topics_of(scn.graph, self.get_namespace())
        self.tp = ri.SwarmTopics(scn.graph, self.get_namespace())
        import importlib

        for topic, tname, kind in self.topics:
            self.counts[topic] = 0
            pkg, sub, name = tname.split("/")
            cls = getattr(importlib.import_module(f"{pkg}.{sub}"), name)
            # keep-all readers: a message DDS delivered stays until it is written (the writers' keep-last
            # history is what the simulator's pacing protects)
            # (a best-effort link of a real-time run is matched only by a best-effort reader)
            qos = (
                ri.link_qos(scn.timing, depth, reader=True)
                if kind == "lockstep"
                else (ri.STATUS_QOS if kind == "status" else QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=depth))
            )
            sub = self.create_subscription(
                cls,
                topic,
                lambda data, topic=topic, tname=tname, kind=kind: self.on_msg(topic, tname, kind, data),
                qos,
                raw=True,
            )
            if kind == "lockstep":
                self.lockstep_subs.append(sub)
        self.pub_ready = self.create_publisher(String, self.tp.recorder, ri.STATUS_QOS)
        self.pub_progress = self.create_publisher(String, self.tp.progress, ri.PROGRESS_QOS)
        self.ready = False
        wall_timer(self, 0.05, self.on_timer)
        self.get_logger().info(f"recording {len(self.topics)} topics to {self.path}")

    def channel(self, topic, tname):
        """The MCAP channel of *topic*, registered at its first message with the QoS its
        publishers offer (what ``ros2 bag play`` republishes with)."""
        ch = self.channels.get(topic)
        if ch is None:
            if tname not in self.schemas:
                self.schemas[tname] = self.w.register_schema(
                    name=tname, encoding="ros2msg", data=ros2msg_schema(tname).encode()
                )
            offered = [i.qos_profile for i in self.get_publishers_info_by_topic(topic)]
            ch = self.channels[topic] = self.w.register_channel(
                topic=topic,
                message_encoding="cdr",
                schema_id=self.schemas[tname],
                metadata={"offered_qos_profiles": qos_yaml(offered) if offered else ""},
            )
        return ch

    def on_msg(self, topic, tname, kind, data):
        head = None
        if kind == "lockstep":
            head = self.wires[tname].head(data)
            run = None if head is None else head[2]
        elif kind == "status":
            run = _status_run(data)
        if self.run is not None and kind != "viz" and not self.run.ours(run, topic):
            self.dropped += 1
            return
        if self.write_error is not None:
            return
        at = STAMP_OFFSET.get(tname)
        if at is not None and len(data) >= at + 8:
            sec, nsec = _TIME.unpack_from(data, at)
            log_time = sec * 1_000_000_000 + nsec
            self.sim_ns = max(self.sim_ns, log_time)
        else:
            log_time = self.sim_ns
        try:
            self.w.add_message(
                channel_id=self.channel(topic, tname),
                log_time=max(log_time, 0),
                publish_time=time.time_ns(),
                data=data,
                sequence=self.counts[topic],
            )
        except OSError as exc:
            # disk full: the run goes on (its record is the simulator's); the file keeps what it has
            self.write_error = f"{self.tmp}: {exc.strerror or exc}"
            self.get_logger().error(
                f"mcap: cannot write {self.write_error}; recording stopped after {self.count} messages"
            )
            return
        self.count += 1
        self.counts[topic] += 1
        if head is not None and not self.realtime:
            self.lockstep_done(head[0])  # real time: steps are each agent's own ticks, nobody paces
        if topic == self.tp.status and (b"completed" in data or b"stopped" in data) and self.end_at is None:
            self.end_at = time.monotonic() + 1.0  # drain what is still in flight

    def lockstep_done(self, step):
        """Count one recorded lockstep message of *step*; tell the simulator how far the
        recording is complete every ``report_every`` steps."""
        n = self.step_count[step] = self.step_count.get(step, 0) + 1
        if n < self.n_lockstep or step != self.through + 1:
            return
        while self.step_count.get(self.through + 1, 0) >= self.n_lockstep:
            self.through += 1
            del self.step_count[self.through]
        if self.through - self.reported >= self.report_every:
            self.reported = self.through
            self.pub_progress.publish(
                String(data=ri.tag(self.run.run_id if self.run else 0, f"recorded {self.through}"))
            )

    def on_timer(self):
        if launcher_gone():
            raise SystemExit(0)  # close the file: what is recorded is kept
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
            kept = (
                f"{self.path} keeps the {size} bytes written before, without an index (a streaming reader "
                "reads the complete messages in them)"
                if size
                else f"nothing of it reached {self.path}"
            )
            print(
                f"mcap: error: cannot write {self.write_error}: recording stopped after {self.count} messages; {kept}",
                flush=True,
            )
            return
        print(
            f"mcap: {self.count} messages on {sum(1 for n in self.counts.values() if n)} topics in {self.path}",
            flush=True,
        )
        if self.run is not None and self.run.foreign:
            print(
                f"mcap: warning: dropped {self.dropped} lockstep and status messages of other runs "
                f"{sorted(str(f['run_id']) for f in self.run.foreign)} in this domain; the pose, marker and /clock "
                "topics carry no run id and may hold some of theirs",
                flush=True,
            )


def mcap_counts(path):
    """Messages per topic in an MCAP file (from its summary; a file without one is read through)."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is not None and summary.statistics is not None:
            return {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
        counts = {}
        for _, channel, _ in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
        return counts


def check_counts(published, path):
    """Compare what the simulator says was published with what *path* holds.

    Parameters
    ----------
    published : dict
        ``metrics.json``'s ``published``: topic -> count (see sim_node).
    path : path of the MCAP file

    Returns
    -------
    dict
        ``{"file", "topics": {topic: {"expected", "recorded", "lost"}}, "lost", "recorded"}``.
    """
    recorded = mcap_counts(path)
    topics = {}
    for topic, expected in published.items():
        r = recorded.get(topic, 0)
        topics[topic] = {"expected": int(expected), "recorded": int(r), "lost": max(0, int(expected) - r)}
    return {
        "file": str(path),
        "topics": topics,
        "lost": sum(t["lost"] for t in topics.values()),
        "recorded": sum(recorded.values()),
    }


def main(args=None):
    argv = sys.argv if args is None else args
    ap, own = node_arguments(
        argv,
        "bag",
        "The MCAP recorder of a blf swarm: every message of the run's topics "
        "into one file (-p mcap_file:=PATH), until the simulator reports the end (exit 0; 1 "
        "when the file could not be written whole; 2 bad parameters).",
    )
    ap.parse_args(own)
    rclpy.init(args=argv)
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


def run():
    """The console entry point (``ros2 run``): ``main()`` as ``python -m`` runs it (profiling,
    output streams that never raise)."""
    return profiled(main, "bag")


if __name__ == "__main__":
    sys.exit(run())
