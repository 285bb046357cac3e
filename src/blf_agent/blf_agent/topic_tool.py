"""``blf-topic``: a small rclpy stand-in for ``ros2 topic`` where ros2cli is not installed.

    blf-topic list                         # topics and types seen on the domain
    blf-topic echo /agent_2/consensus  # print messages as YAML documents (--count N)
    blf-topic hz /clock                    # rate every second until Ctrl-C (--window N, --duration S)

On a real ROS 2 install use ``ros2 topic list|echo|hz`` instead: same topics.
``hz`` prints, once a second while messages arrive, the rate over the last
``--window`` intervals between messages, as ``ros2 topic hz`` does::

    average rate: 50.012
            min: 0.019s max: 0.021s std dev: 0.00041s window: 51

Exit codes: 0 done (also on Ctrl-C); 1 no publisher of TOPIC, or too few messages,
within ``--timeout`` seconds (a message names the topic); 2 bad usage.
"""

import argparse
import collections
import importlib
import math
import os
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy
from rclpy.validate_full_topic_name import validate_full_topic_name
from rclpy.exceptions import InvalidTopicNameException

from blf_core.errors import ArgumentParser
from blf_core.limits import TOPIC_MAX_COUNT as MAX_COUNT
from blf_core.limits import TOPIC_MAX_SECONDS as MAX_SECONDS


def message_class(type_name):
    """'pkg/msg/Name' -> the Python message class."""
    pkg, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def to_plain(msg):
    """A message as plain Python data (dicts, lists, numbers, strings)."""
    if hasattr(msg, "get_fields_and_field_types"):
        return {f: to_plain(getattr(msg, f)) for f in msg.get_fields_and_field_types()}
    if isinstance(msg, (list, tuple)):
        return [to_plain(v) for v in msg]
    if hasattr(msg, "tolist"):
        return msg.tolist()
    return msg


def _yaml(data, indent=0):
    pad = "  " * indent
    lines = []
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"{pad}{k}:")
            lines.append(_yaml(v, indent + 1))
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            lines.append(f"{pad}{k}:")
            for item in v:
                sub = _yaml(item, indent + 2).splitlines()
                lines.append(f"{pad}- " + sub[0].strip())
                lines.extend(sub[1:])
        elif isinstance(v, str):
            lines.append(f"{pad}{k}: {v!r}")
        else:
            lines.append(f"{pad}{k}: {v}")
    return "\n".join(lines)


def _wait_type(node, topic, deadline):
    while time.monotonic() < deadline:
        for name, types in node.get_topic_names_and_types():
            if name == topic and types:
                return types[0]
        rclpy.spin_once(node, timeout_sec=0.1)
    return None


def _qos_for(node, topic):
    """Match the publisher's durability and reliability (transient-local lockstep topics)."""
    infos = node.get_publishers_info_by_topic(topic)
    rel = ReliabilityPolicy.RELIABLE
    dur = DurabilityPolicy.VOLATILE
    if infos and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos):
        dur = DurabilityPolicy.TRANSIENT_LOCAL
    if infos and any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos):
        rel = ReliabilityPolicy.BEST_EFFORT
    return QoSProfile(depth=100, reliability=rel, durability=dur)


DEFAULT_WINDOW = 10000  # intervals, as ros2 topic hz


def _int_at_least(lo):
    """An argparse type: a whole number in *lo*..MAX_COUNT."""

    def parse(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number >= {lo}, got {text!r}") from None
        if not lo <= v <= MAX_COUNT:
            raise argparse.ArgumentTypeError(f"must be in {lo}..{MAX_COUNT}, got {v}")
        return v

    return parse


_positive_int, _count = _int_at_least(1), _int_at_least(0)


def _non_negative(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not 0 <= v <= MAX_SECONDS:  # NaN and inf fail too
        raise argparse.ArgumentTypeError(f"must be a number of seconds in [0, {MAX_SECONDS:g}], got {text}")
    return v


def _positive(text):
    v = _non_negative(text)
    if v == 0:
        raise argparse.ArgumentTypeError("must be > 0")
    return v


def _topic_name(text):
    name = text if text.startswith("/") else "/" + text  # relative names: in the root namespace
    try:
        validate_full_topic_name(name)
    except InvalidTopicNameException as exc:
        raise argparse.ArgumentTypeError(f"not a valid topic name: {text!r} ({str(exc).splitlines()[0]})") from None
    return name


def _hz_parser(sub):
    """The options of ``blf-topic hz``."""
    h = sub.add_parser(
        "hz",
        help="print the message rate of TOPIC every second, as 'ros2 topic hz'",
        description="Print, once a second while messages arrive, the average rate of TOPIC and "
        "the min / max / standard deviation of the intervals between its last "
        "--window messages, until Ctrl-C, --duration or --count. The times are "
        "the receive times on this host.",
    )
    h.add_argument("topic", type=_topic_name, help="topic name, e.g. /clock")
    h.add_argument(
        "--window",
        "-w",
        type=_positive_int,
        default=DEFAULT_WINDOW,
        metavar="N",
        help=f"measure over the last N intervals between messages (default {DEFAULT_WINDOW})",
    )
    h.add_argument(
        "--duration",
        type=_non_negative,
        default=0.0,
        metavar="S",
        help="stop S seconds after the first message, printing the rate once more (default 0: until Ctrl-C)",
    )
    h.add_argument(
        "--count",
        type=_count,
        default=0,
        metavar="N",
        help="stop after N messages, printing the rate once more (default 0: until Ctrl-C)",
    )
    h.add_argument(
        "--timeout",
        type=_positive,
        default=30.0,
        metavar="S",
        help="exit 1 if TOPIC has no publisher, or sends no message, within S seconds (default 30)",
    )


def build_parser():
    """The argument parser of ``blf-topic`` (also read by test/system/test_cli_help.py)."""
    ap = ArgumentParser(
        prog="blf-topic",
        description="List, echo or measure the rate of ROS 2 topics with rclpy alone: a small stand-in for "
        "'ros2 topic list|echo|hz' where ros2cli is not installed. Run it with the swarm's "
        "ROS_DOMAIN_ID (the launcher prints it).",
        epilog="Exit codes: 0 done (also on Ctrl-C); 1 no publisher of TOPIC, or too few messages, within "
        "--timeout seconds; 2 bad usage. 'blf-topic COMMAND --help' for each command's options.",
    )
    sub = ap.add_subparsers(dest="cmd", required=True, metavar="COMMAND", help="one of:")
    lst = sub.add_parser(
        "list",
        help="print the topics seen on the domain and their types",
        description="Print every topic seen on the domain with its types, after 2 s of "
        "discovery (or --timeout, if shorter).",
    )
    e = sub.add_parser(
        "echo",
        help="print the messages of TOPIC as YAML documents",
        description="Print the messages of TOPIC as YAML documents separated by '---', "
        "until --count messages, Ctrl-C or --timeout.",
    )
    e.add_argument("topic", type=_topic_name, help="topic name, e.g. /agent_2/consensus")
    e.add_argument(
        "--count",
        type=_count,
        default=0,
        metavar="N",
        help="stop after N messages; exit 1 if fewer arrive within --timeout (default 0: until Ctrl-C or --timeout)",
    )
    e.add_argument(
        "--timeout",
        type=_positive,
        default=30.0,
        metavar="S",
        help="stop after S seconds in all: without a publisher of TOPIC, or with fewer than --count "
        "messages, exit 1 (default 30)",
    )
    _hz_parser(sub)
    lst.add_argument(
        "--timeout",
        type=_positive,
        default=30.0,
        metavar="S",
        help="discovery lasts 2 s, or S seconds if shorter (default 30)",
    )
    return ap


class RateWindow:
    """Receive times of a topic's messages; the statistics of the last *window* intervals."""

    def __init__(self, window):
        self.deltas = collections.deque(maxlen=window)
        self.last = None
        self.count = 0

    def add(self, t):
        if self.last is not None:
            self.deltas.append(t - self.last)
        self.last = t
        self.count += 1

    def stats(self):
        """(rate Hz, min s, max s, std dev s, messages in the window), or None before two messages."""
        n = len(self.deltas)
        if n == 0:
            return None
        mean = sum(self.deltas) / n
        std = math.sqrt(sum((d - mean) ** 2 for d in self.deltas) / n)
        return (1.0 / mean if mean > 0 else float("inf"), min(self.deltas), max(self.deltas), std, n + 1)


def format_rate(stats):
    rate, lo, hi, std, n = stats
    return f"average rate: {rate:.3f}\n\tmin: {lo:.3f}s max: {hi:.3f}s std dev: {std:.5f}s window: {n}"


def _hz(node, args, cls, t_wait_end):
    rw = RateWindow(args.window)

    def cb(_raw, info):  # raw: the rate needs no deserialisation
        ts = info.get("received_timestamp") if isinstance(info, dict) else None
        rw.add(ts * 1e-9 if ts else time.monotonic())

    node.create_subscription(cls, args.topic, cb, _qos_for(node, args.topic), raw=True)
    while rw.count == 0:
        if time.monotonic() > t_wait_end:
            print(
                f"blf-topic: error: no message on {args.topic} within {args.timeout:g} s (a publisher was seen)",
                file=sys.stderr,
            )
            return 1
        rclpy.spin_once(node, timeout_sec=0.05)
    t0 = time.monotonic()
    stop_at = t0 + args.duration if args.duration else math.inf
    next_print, printed = t0 + 1.0, 0
    while True:
        now = time.monotonic()
        done = now >= stop_at or (args.count and rw.count >= args.count)
        if now >= next_print or done:
            while next_print <= now:
                next_print += 1.0
            st = rw.stats()
            if st is not None and rw.count != printed:
                print(format_rate(st), flush=True)
                printed = rw.count
            elif st is not None and not done:
                print("no new messages", flush=True)
        if done:
            break
        rclpy.spin_once(node, timeout_sec=min(0.05, max(0.0, min(next_print, stop_at) - now)))
    if rw.count < 2:
        print(
            f"blf-topic: error: only 1 message on {args.topic} before --duration / --count ended: no rate",
            file=sys.stderr,
        )
        return 1
    return 0


def main(argv=None):
    args = build_parser().parse_args(argv)
    try:
        return _run(args)
    except KeyboardInterrupt:  # Ctrl-C while starting up or shutting down
        return 0
    except BrokenPipeError:  # e.g. blf-topic hz /clock | head -4
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


def _run(args):
    rclpy.init()
    node = rclpy.create_node("blf_topic", start_parameter_services=False)
    deadline = time.monotonic() + args.timeout
    try:
        if args.cmd == "list":
            end = min(deadline, time.monotonic() + 2.0)  # let discovery settle
            while time.monotonic() < end:
                rclpy.spin_once(node, timeout_sec=0.1)
            for name, types in sorted(node.get_topic_names_and_types()):
                print(f"{name} [{', '.join(types)}]")
            return 0
        tname = _wait_type(node, args.topic, deadline)
        if tname is None:
            print(
                f"blf-topic: error: no publisher of {args.topic} seen within {args.timeout:g} s "
                f"(ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID', '0 (unset)')}; 'blf-topic list' "
                "shows the topics)",
                file=sys.stderr,
            )
            return 1
        try:
            cls = message_class(tname)
        except (ImportError, AttributeError, ValueError) as exc:
            print(
                f"blf-topic: error: {args.topic}: cannot load its type {tname} ({exc}; source the workspace "
                "that defines it)",
                file=sys.stderr,
            )
            return 1
        if args.cmd == "hz":
            return _hz(node, args, cls, deadline)
        got = []

        def cb(m):
            print(_yaml(to_plain(m)) + "\n---", flush=True)
            got.append(1)

        node.create_subscription(cls, args.topic, cb, _qos_for(node, args.topic))
        while time.monotonic() < deadline and (args.count == 0 or len(got) < args.count):
            rclpy.spin_once(node, timeout_sec=0.1)
        if args.count and len(got) < args.count:
            print(
                f"blf-topic: error: {len(got)} of {args.count} messages on {args.topic} within {args.timeout:g} s",
                file=sys.stderr,
            )
            return 1
        return 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
