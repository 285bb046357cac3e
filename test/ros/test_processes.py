"""The stop escalation (blf_sim.processes): SIGINT, SIGTERM, then SIGKILL to a process group.

Children that ignore SIGINT and SIGTERM (as an rclpy process stuck in its executor
can) must still be stopped, by SIGKILL, together with their own children; the
launcher says what it escalated. A node whose shutdown hangs ends by its exit guard
(blf_ros.runtime; imports rclpy, starts no node). No ROS graph needed.
"""

import os
import signal
import sys

import pytest

from blf_sim.launch import Child, stop_all
from blf_sim.processes import group_alive
from proc import spawn, stop, wait_for_line, wait_until

# a child of the group's leader that ignores SIGINT and SIGTERM
WITH_KID = r"""
import signal, subprocess, sys, time
kid = subprocess.Popen([sys.executable, "-c",
    "import signal, time\nfor s in (signal.SIGINT, signal.SIGTERM): signal.signal(s, signal.SIG_IGN)\n"
    "print('kid ready', flush=True)\ntime.sleep(600)"], stdout=sys.stdout)
time.sleep(0.5)
print("ready", flush=True)
time.sleep(600)
"""
# a parent and a grandchild in one group, both ignoring SIGINT and SIGTERM
STUBBORN = "import signal\nfor s in (signal.SIGINT, signal.SIGTERM):\n    signal.signal(s, signal.SIG_IGN)\n" + WITH_KID
# long enough for a polite child to exit on SIGINT on a loaded 2-core machine
GRACE = 2.0
POLITE = "import time\nprint('ready', flush=True)\ntime.sleep(600)"


@pytest.mark.timeout(60)
def test_launcher_escalates_to_sigkill_for_a_child_that_ignores_sigint_and_sigterm(tmp_path):
    said = []
    stubborn = Child("stubborn", [sys.executable, "-c", STUBBORN], tmp_path / "stubborn.log", None)
    polite = Child("polite", [sys.executable, "-c", POLITE], tmp_path / "polite.log", None)
    try:
        assert wait_until(
            lambda: (
                "kid ready" in (tmp_path / "stubborn.log").read_text()
                and "ready" in (tmp_path / "stubborn.log").read_text().replace("kid ready", "")
            ),
            20,
        )
        assert wait_until(lambda: "ready" in (tmp_path / "polite.log").read_text(), 20)
        left = stop_all([stubborn, polite], GRACE, said.append)
    finally:
        for c in (stubborn, polite):
            c.signal(signal.SIGKILL)
    assert left == []
    assert polite.proc.returncode == -signal.SIGINT  # the first step was enough for it
    assert stubborn.proc.returncode == -signal.SIGKILL
    assert not group_alive(stubborn.pid)  # the grandchild went with it
    assert said == [
        f"stubborn still running after {GRACE} s: SIGTERM",
        f"stubborn still running after {GRACE} s: SIGKILL",
    ]


def _open_paths():
    """The files this process holds open (/proc/self/fd)."""
    out = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            out.add(os.readlink(f"/proc/self/fd/{fd}"))
        except OSError:
            pass
    return out


@pytest.mark.timeout(60)
def test_the_launcher_holds_no_descriptor_of_its_childrens_logs(tmp_path):
    """A child writes its log through its own descriptor: the launcher keeps none, so a long run
    that starts many processes (restarts) does not gather open files (a soak run's launcher went
    from 12 to 22 over 10 restarts)."""
    before = _open_paths()
    kids = [Child(f"k{i}", [sys.executable, "-c", POLITE], tmp_path / f"k{i}.log", None) for i in range(5)]
    try:
        assert wait_until(lambda: all("ready" in (tmp_path / f"k{i}.log").read_text() for i in range(5)), 20)
        held = _open_paths() - before
        assert not [p for p in held if p.endswith(".log")], held
    finally:
        stop_all(kids, GRACE, lambda s: None)


@pytest.mark.timeout(60)
def test_test_helper_escalates_to_sigkill_too():
    p = spawn([sys.executable, "-c", STUBBORN])
    try:
        wait_for_line(p, "ready", 20, stream="stdout")
        assert wait_until(lambda: group_alive(p.pid), 5)
        code = stop(p, grace=GRACE)
    finally:
        if p.poll() is None:
            p.kill()
    assert code == -signal.SIGKILL
    assert not group_alive(p.pid)


@pytest.mark.timeout(60)
def test_a_child_that_exits_on_sigint_is_not_escalated():
    p = spawn([sys.executable, "-c", POLITE])
    wait_for_line(p, "ready", 20, stream="stdout")
    assert stop(p, grace=5.0) == -signal.SIGINT


# a leader that exits on SIGINT, leaving a child in its group that ignores SIGINT and SIGTERM
ORPHANING = WITH_KID


def group_gone(pgid):
    """No process (zombie or not) left in group *pgid*: the kernel's own answer."""
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return True
    return False


@pytest.mark.timeout(60)
def test_a_group_member_that_outlives_its_leader_is_still_stopped(tmp_path):
    said = []
    c = Child("leader", [sys.executable, "-c", ORPHANING], tmp_path / "leader.log", None)
    try:
        assert wait_until(lambda: "kid ready" in (tmp_path / "leader.log").read_text(), 20)
        left = stop_all([c], GRACE, said.append)
        assert left == []
        assert c.proc.returncode == -signal.SIGINT  # the leader went at the first step
        assert wait_until(lambda: group_gone(c.pid), 5)  # and its orphan by SIGKILL
        assert said == [
            f"leader still running after {GRACE} s: SIGTERM",
            f"leader still running after {GRACE} s: SIGKILL",
        ]
    finally:
        c.signal(signal.SIGKILL)


@pytest.mark.timeout(60)
def test_test_helper_stops_an_orphaned_group_member_too():
    p = spawn([sys.executable, "-c", ORPHANING])
    try:
        wait_for_line(p, "ready", 20, stream="stdout")
        assert stop(p, grace=GRACE) == -signal.SIGINT
        assert wait_until(lambda: group_gone(p.pid), 5)
    finally:
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def test_a_node_whose_shutdown_hangs_exits_with_its_code_after_the_exit_guard():
    """blf_ros.runtime.exit_guard: a process that armed it and then hangs (deaf to SIGTERM, as an
    rclpy shutdown can) still ends, with the code it was given and a line on stderr."""
    from proc import communicate

    hang = (
        "import signal, time\nfrom blf_ros.runtime import exit_guard\n"
        "signal.signal(signal.SIGTERM, signal.SIG_IGN)\nexit_guard(3, 0.5, 'blf_test')\ntime.sleep(600)\n"
    )
    code, out, err = communicate(spawn([sys.executable, "-c", hang]), 60)
    assert code == 3
    assert "blf_test: shutdown did not end within 0.5 s; exiting with code 3" in err


def test_a_node_that_ends_in_time_keeps_its_own_exit_code():
    """The guard does not change an exit that comes before it fires."""
    from proc import communicate

    quick = "import sys\nfrom blf_ros.runtime import exit_guard\nexit_guard(3, 30, 'blf_test')\nsys.exit(0)\n"
    code, out, err = communicate(spawn([sys.executable, "-c", quick]), 60)
    assert code == 0 and "shutdown did not end" not in err


HUNG = """
import sys, time
import rclpy
from blf_ros.runtime import hang_dump
rclpy.init()
node = rclpy.create_node("hung_node")
def stuck_in_a_call():
    print("stuck", flush=True)
    time.sleep(4)
    raise SystemExit(0)
hang_dump(node, after=1.5)
node.create_timer(0.5, stuck_in_a_call)
rclpy.spin(node)
"""


@pytest.mark.timeout(60)
def test_a_node_whose_executor_stops_says_where_it_hangs(tmp_path):
    """blf_ros.runtime.hang_dump: a callback that does not return for longer than the dump's
    delay gets every thread's stack written to stderr, naming the function it is stuck in."""
    p = spawn([sys.executable, "-c", HUNG])
    try:
        out, err = p.communicate(timeout=40)
    finally:
        stop(p)
    assert "stuck" in out
    assert "Timeout (0:00:01.500000)!" in err and "in stuck_in_a_call" in err, err[-2000:]
