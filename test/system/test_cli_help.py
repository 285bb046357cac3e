"""The console commands' help, and ``blf-topic hz`` as a continuous rate meter.

Every console command of the packages (the ``console_scripts`` of ``src/*/setup.py``):
``--help`` exits 0; its description (and each subcommand's) is whole sentences, not a
line cut out of a docstring; every option and positional has help text, and every
option with a default value says it. The parsers are read in a child process by
intercepting ``ArgumentParser.parse_known_args`` (so nothing else of the command runs).

``blf-topic hz`` against a std_msgs/String publisher at 50 Hz in this session's ROS
domain: a rate line every second with min / max / std dev / window over ``--window``
intervals, ``--duration`` ends it, Ctrl-C ends it with exit 0, bad input fails clearly.
"""

import json
import os
import re
import signal
import subprocess
import sys
import time

import pytest

from proc import communicate, spawn, stop, wait_for_line, wait_until

from helpers import ROOT


def console_scripts():
    """{command: (module, function)} of every package, the first name of each target."""
    cmds, seen = {}, set()
    for setup in sorted(ROOT.glob("src/*/setup.py")):
        for name, mod, func in re.findall(r'"([\w-]+)\s*=\s*([\w.]+):(\w+)"', setup.read_text()):
            if (mod, func) not in seen:  # agent / blf-agent, sim / blf-sim: one target
                seen.add((mod, func))
                cmds[name] = (mod, func)
    return cmds


COMMANDS = console_scripts()

# Known gaps (none now): command -> the test's finding, marked xfail.
KNOWN_GAPS = {}
NO_PARSER = set()
KNOWN_DEFAULT_GAPS = {}

_DUMP = r"""
import argparse, importlib, json, os, sys

def dump(p):
    d = {"prog": p.prog, "description": p.description, "actions": [], "subparsers": {}, "subhelp": {}}
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            d["subhelp"] = {c.dest: c.help for c in a._choices_actions}
            d["subparsers"] = {n: dump(s) for n, s in a.choices.items()}
            continue
        default = a.default if isinstance(a.default, (int, float, str, list, type(None))) else repr(a.default)
        d["actions"].append({"name": "/".join(a.option_strings) or a.dest, "optional": bool(a.option_strings),
                             "help": a.help, "default": default, "kind": type(a).__name__})
    return d

def intercept(self, args=None, namespace=None):
    sys.stdout.write("PARSER " + json.dumps(dump(self)) + "\n")
    sys.stdout.flush()
    os._exit(0)

argparse.ArgumentParser.parse_known_args = intercept
mod, func, prog = sys.argv[1:4]
sys.argv = [prog]
sys.exit(getattr(importlib.import_module(mod), func)())
"""


def _parser_of(cmd):
    mod, func = COMMANDS[cmd]
    r = subprocess.run(
        [sys.executable, "-c", _DUMP, mod, func, cmd], capture_output=True, text=True, timeout=60, cwd=ROOT
    )
    line = next((ln for ln in r.stdout.splitlines() if ln.startswith("PARSER ")), None)
    assert line is not None, f"{cmd}: no argparse parser reached (exit {r.returncode}): {r.stderr[-500:]}"
    return json.loads(line[len("PARSER ") :])


def _whole_sentences(where, text):
    problems = []
    t = " ".join((text or "").split())
    if not t:
        return [f"{where}: no description"]
    if not t.endswith((".", ".)")):
        problems.append(f"{where}: description does not end with a full stop: ...{t[-60:]!r}")
    if t.count("(") != t.count(")") or t.count("``") % 2:
        problems.append(f"{where}: description cut (unbalanced brackets or quotes): {t!r}")
    if "``" in t:
        problems.append(f"{where}: reStructuredText markup in the description: {t[:80]!r}")
    return problems


def _walk(tree, path):
    yield path, tree
    for name, sub in tree["subparsers"].items():
        yield from _walk(sub, f"{path} {name}")


def _param(cmd, gaps):
    return pytest.param(cmd, marks=pytest.mark.xfail(reason=gaps[cmd], strict=False)) if cmd in gaps else cmd


def test_every_console_command_is_listed():
    # the test covers every package's commands; a new command shows up here by itself
    assert {
        "blf-run",
        "blf-check",
        "blf-report",
        "blf-compare",
        "blf-launch",
        "blf-bench",
        "blf-topic",
        "agent",
        "sim",
        "smoke",
    } <= set(COMMANDS), COMMANDS


@pytest.mark.parametrize("cmd", [_param(c, KNOWN_GAPS) for c in COMMANDS])
def test_help_exits_0_with_whole_sentences_and_help_on_every_option(cmd):
    mod, func = COMMANDS[cmd]
    run = f"import sys; sys.argv[0] = {cmd!r}; from {mod} import {func} as f; sys.exit(f())"
    try:
        r = subprocess.run(
            [sys.executable, "-c", run, "--help"],
            capture_output=True,
            text=True,
            timeout=20,
            cwd=ROOT,
            env=dict(os.environ, COLUMNS="100"),
        )
    except subprocess.TimeoutExpired:
        raise AssertionError(f"{cmd} --help did not exit within 20 s (it ran the command instead)") from None
    assert r.returncode == 0, f"{cmd} --help: exit {r.returncode}\n{r.stdout[-500:]}{r.stderr[-500:]}"
    assert r.stdout.startswith("usage:") and "Traceback" not in r.stderr, r.stdout + r.stderr
    tree = _parser_of(cmd)
    problems = []
    for where, p in _walk(tree, cmd):
        problems += _whole_sentences(where, p["description"])
        for a in p["actions"]:
            if a["help"] in (None, ""):
                problems.append(f"{where}: {a['name']} has no help text")
        for sub, h in p["subhelp"].items():
            if not h:
                problems.append(f"{where}: subcommand {sub} has no help text")
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("cmd", [_param(c, KNOWN_DEFAULT_GAPS) for c in COMMANDS if c not in NO_PARSER])
def test_every_option_with_a_default_states_it(cmd):
    problems = []
    for where, p in _walk(_parser_of(cmd), cmd):
        for a in p["actions"]:
            d, h = a["default"], a["help"] or ""
            if not a["optional"] or a["kind"] in ("_HelpAction", "_StoreTrueAction", "_StoreFalseAction"):
                continue
            if d is None or d is False or d == [] or d == "" or h == "==SUPPRESS==":
                continue
            if "default" not in h:
                problems.append(f"{where}: {a['name']} (default {d!r}) does not say its default: {h!r}")
    assert not problems, "\n".join(problems)


def test_bench_and_compare_help_is_whole():
    """The two parsers issue #14 names: no cut description, --out of blf-compare explained."""
    bench = _parser_of("blf-bench")
    assert "checks nothing" in bench["description"] and bench["description"].endswith(".")
    assert {a["name"] for a in bench["actions"]} >= {
        "--ros-n",
        "--ros-steps",
        "--offline-n",
        "--offline-steps",
        "--pings",
        "--json",
    }
    comp = {a["name"]: a["help"] for a in _parser_of("blf-compare")["actions"]}
    assert "output directory" in comp["--out"] and "runs/comparison" in comp["--out"]


# ---------------------------------------------------------------- blf-topic hz

PUBLISHER = r"""
import sys, rclpy
from rclpy.executors import ExternalShutdownException
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("blf_test_hz_pub", start_parameter_services=False)
pub = node.create_publisher(String, sys.argv[1], 10)
node.create_timer(1.0 / float(sys.argv[2]), lambda: pub.publish(String(data="tick")))
print("publishing", flush=True)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
finally:
    node.destroy_node()
    rclpy.try_shutdown()
"""

RATE = 50.0
LINE1 = re.compile(r"^average rate: (\d+\.\d+)$")
LINE2 = re.compile(r"^\tmin: (\d+\.\d+)s max: (\d+\.\d+)s std dev: (\d+\.\d+)s window: (\d+)$")


def _rates(text):
    """[(rate, min, max, std, window)] of hz's output; asserts every rate line has its stats line."""
    lines, out = text.splitlines(), []
    for i, ln in enumerate(lines):
        m = LINE1.match(ln)
        if m:
            assert i + 1 < len(lines), text
            s = LINE2.match(lines[i + 1])
            assert s, f"no 'min: .. max: .. std dev: .. window: ..' line after {ln!r}:\n{text}"
            out.append((float(m[1]), float(s[1]), float(s[2]), float(s[3]), int(s[4])))
    return out


def _hz(*args):
    return [sys.executable, "-m", "blf_agent.topic_tool", "hz", *args]


@pytest.fixture
def publisher():
    topic = f"/blf_test_hz_{os.getpid()}"
    p = spawn([sys.executable, "-c", PUBLISHER, topic, str(RATE)], cwd=ROOT)
    try:
        wait_for_line(p, "publishing", 60, stream="stdout")
        yield topic
    finally:
        stop(p)


@pytest.mark.ros
def test_hz_prints_a_rate_every_second_over_the_window_and_stops_after_duration(publisher):
    t0 = time.monotonic()
    code, out, err = communicate(
        spawn(_hz(publisher, "--window", "20", "--duration", "3", "--timeout", "30"), cwd=ROOT), 90
    )
    assert code == 0, out + err
    assert "Traceback" not in err, err
    rates = _rates(out)
    assert len(rates) >= 2, out
    for rate, lo, hi, std, window in rates:
        assert 0 < lo <= hi and std >= 0, out
        assert 2 <= window <= 21, out  # 20 intervals: 21 messages at most
        assert lo - 5e-4 <= 1.0 / rate <= hi + 5e-4, out  # printed to 3 decimals
    assert RATE * 0.7 <= rates[-1][0] <= RATE * 1.3, out
    assert rates[-1][4] == 21, out  # the window is full after 3 s at 50 Hz
    assert time.monotonic() - t0 < 60


@pytest.mark.ros
def test_hz_runs_until_ctrl_c_and_exits_0_without_traceback(publisher):
    p = spawn(_hz(publisher), cwd=ROOT)
    try:
        lines = wait_for_line(p, "average rate", 60, stream="stdout")
        assert wait_until(lambda: sum(ln.startswith("average rate") for ln in lines) >= 2, 30), lines
        p.send_signal(signal.SIGINT)
        try:
            code = p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            raise AssertionError("blf-topic hz did not stop within 15 s of SIGINT") from None
        err = p.stderr.read()
    finally:
        if p.poll() is None:
            stop(p)
    assert code == 0, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    rates = _rates("".join(lines))
    assert len(rates) >= 2 and RATE * 0.7 <= rates[-1][0] <= RATE * 1.3, lines
    assert rates[-1][4] > rates[0][4]  # default window 10000: it grows by the second


@pytest.mark.ros
def test_hz_of_a_topic_without_publisher_names_it_and_exits_1():
    code, out, err = communicate(spawn(_hz("/blf_test_no_such_topic", "--timeout", "2"), cwd=ROOT), 60)
    assert code == 1, out + err
    assert "/blf_test_no_such_topic" in err and "2 s" in err and "Traceback" not in err, err


@pytest.mark.parametrize(
    "args, what",
    [
        (["--window", "0"], "--window"),
        (["--window", "x"], "--window"),
        (["--duration", "-1"], "--duration"),
        (["--timeout", "0"], "--timeout"),
        (["--count", "-2"], "--count"),
        (["--window", "1e20"], "--window"),
        (["--window", str(10**9 + 1)], "--window/-w: must be in 1..1000000000, got 1000000001"),
        (["--count", str(10**9 + 1)], "--count: must be in 0..1000000000, got 1000000001"),
        (["--timeout", "inf"], "--timeout: must be a number of seconds in [0, 1e+06], got inf"),
        (["--duration", "1000000.5"], "--duration: must be a number of seconds in [0, 1e+06]"),
    ],
)
def test_hz_bad_options_are_usage_errors(args, what):
    r = subprocess.run(_hz("/clock", *args), capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "usage:" in r.stderr and what in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_hz_bounds_are_taken_at_their_value():
    from blf_agent.topic_tool import MAX_COUNT, MAX_SECONDS, build_parser

    args = build_parser().parse_args(
        ["hz", "/clock", "--window", str(MAX_COUNT), "--count", str(MAX_COUNT), "--duration", str(MAX_SECONDS)]
    )
    assert (args.window, args.count, args.duration) == (MAX_COUNT, MAX_COUNT, MAX_SECONDS)


def test_rate_window_statistics():
    from blf_agent.topic_tool import RateWindow, format_rate

    rw = RateWindow(3)
    assert rw.stats() is None
    for t in (0.0, 0.1, 0.3, 0.4, 0.5):  # intervals 0.1 0.2 0.1 0.1: the last 3 kept
        rw.add(t)
    rate, lo, hi, std, n = rw.stats()
    assert n == 4 and abs(rate - 1 / ((0.2 + 0.1 + 0.1) / 3)) < 1e-9
    assert abs(lo - 0.1) < 1e-12 and abs(hi - 0.2) < 1e-12 and std > 0
    assert format_rate((50.0, 0.019, 0.021, 0.0004, 21)) == (
        "average rate: 50.000\n\tmin: 0.019s max: 0.021s std dev: 0.00040s window: 21"
    )
