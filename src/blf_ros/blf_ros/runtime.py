"""Life of a blf node process: its normal or faulty end, the last messages in flight, profiling."""

import json
import os
import pathlib
import sys
import time

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

RCLError = _rclpy.RCLError
"""rclpy's error of a failed rcl call (e.g. publishing on a context a signal shut down)."""

from .identity import LAUNCHER_PID  # noqa: E402, F401 (read by launcher_gone; set by blf-launch)


def launcher_gone():
    """The reason to end, if this node was started by blf-launch and the launcher has died
    (even by SIGKILL: the node is then re-parented), else None. Nodes check it on a timer,
    so none runs on unsupervised."""
    pid = os.environ.get(LAUNCHER_PID)
    if not pid or not pid.isdigit() or os.getppid() == int(pid):
        return None
    return f"the launcher (pid {pid}) is gone"


def node_arguments(argv, prog, description):
    """Parse a node's own command-line arguments (those before ``--ros-args``).

    A node is configured by ROS parameters; its own arguments are ``--help`` (the
    usage and the *description*, exit 0) and what the caller adds to the returned
    parser before calling ``parse_args`` on the second value.

    Returns
    -------
    (argparse.ArgumentParser, list of str): the parser and the arguments left after
    removing the ROS ones.
    """
    import argparse
    from rclpy.utilities import remove_ros_args

    ap = argparse.ArgumentParser(
        prog=prog,
        description=description,
        epilog="ROS parameters: --ros-args -p NAME:=VALUE, --params-file FILE; the "
        "ones every node reads are documented in blf_ros/interface.py "
        "(declare_run_parameters), a node's own where its module declares them "
        "(ros2 param describe, with BLF_PARAM_SERVICES=1).",
    )
    return ap, remove_ros_args(argv)[1:]


def wall_timer(node, period, callback):
    """A timer of *node* on the steady clock (rclcpp's ``create_wall_timer``).

    The nodes' timers are watchdogs and polls of wall time: on the node's own clock
    they would follow ``/clock`` under ``use_sim_time:=true`` and stop while the
    simulated time stands still (before the first step, or while a step waits).
    """
    from rclpy.clock import Clock, ClockType

    return node.create_timer(period, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


class Finished(Exception):
    """A node's normal or faulty end: *code* is the process exit code, the message says why."""

    def __init__(self, code, message):
        super().__init__(message)
        self.code = code


def exit_guard(code, seconds=15.0, who="node"):
    """From now on the process has *seconds* to end: a daemon timer then says so on stderr and
    exits with *code* at once (os._exit, no further clean-up). For the shutdown of a finished
    node, where rclpy has been seen to hang (spinning at 100 % CPU, deaf to SIGTERM): its
    result is decided, and nobody should have to kill it to learn it.

    The timer is a Python thread: it needs the GIL, and a hang inside a C call that holds it
    (an agent in a network namespace was seen to outlive its 20 s guard by 10 s, silent) keeps
    it from running. So faulthandler's watchdog, a C thread that needs no GIL, is armed too,
    EXIT_GUARD_SLACK s later: it dumps every thread's stack to stderr (where the hang is) and
    exits with status 1 (it cannot give *code*)."""
    import faulthandler
    import threading

    def fire():
        try:
            sys.stderr.write(f"{who}: shutdown did not end within {seconds:g} s; exiting with code {code}\n")
            sys.stderr.flush()
        finally:
            os._exit(code)

    t = threading.Timer(seconds, fire)
    t.daemon = True
    t.start()
    faulthandler.dump_traceback_later(seconds + EXIT_GUARD_SLACK, repeat=False, file=sys.stderr, exit=True)
    return t


EXIT_GUARD_SLACK = 3.0
"""s after exit_guard's timer at which its GIL-free watchdog ends the process (status 1)."""


HANG_DUMP_AFTER = 10.0
"""s without a callback of the node's executor after which its threads' Python stacks go to stderr."""


def hang_dump(node, after=HANG_DUMP_AFTER):
    """Dump every thread's Python stack to stderr (the node's log) if *node*'s executor runs no
    callback for *after* s: a 1 s wall timer re-arms ``faulthandler.dump_traceback_later``, whose
    watchdog is a C thread that needs no GIL, so a process hung inside a call (rclpy, Fast DDS)
    still says where. Once per hang: the dump is armed again only by the next callback."""
    import faulthandler

    def rearm():
        faulthandler.dump_traceback_later(after, repeat=False, file=sys.stderr, exit=False)

    rearm()
    return wall_timer(node, 1.0, rearm)


def cancel_hang_dump():
    """Disarm hang_dump (a finished node's shutdown has exit_guard instead)."""
    import faulthandler

    faulthandler.cancel_dump_traceback_later()


def linger(ex, seconds=0.5):
    """Keep spinning briefly after a node finished, so that reliable messages in flight
    (its last control, the simulator's status) reach their readers."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            ex.spin_once(timeout_sec=0.05)
        except Finished:
            pass


class _Unfailing:
    """A text stream whose writes never raise: a node's log on a full disk loses lines,
    the node goes on (and its run record says what happened)."""

    def __init__(self, stream):
        self._stream = stream

    def write(self, text):
        try:
            return self._stream.write(text)
        except (OSError, ValueError):
            return len(text)

    def flush(self):
        try:
            self._stream.flush()
        except (OSError, ValueError):
            pass

    def __getattr__(self, name):
        return getattr(self._stream, name)


def unfailing_output():
    """Make this process's stdout and stderr writes never raise (every node calls it)."""
    if not isinstance(sys.stdout, _Unfailing):
        sys.stdout, sys.stderr = _Unfailing(sys.stdout), _Unfailing(sys.stderr)


_PROFILE = {}
"""The running profiler of this process (``profiled``) and the CPU figures at its last mark."""


def _cpu_now():
    return {"process_cpu_s": time.process_time(), "main_thread_cpu_s": time.thread_time(), "wall_s": time.monotonic()}


def profile_mark():
    """Under ``profiled``: forget what was profiled so far, once (the first call; the later ones
    return at once): a node calls it when its run starts, so that the profile and the CPU figures
    beside it are of the run, without the start (imports, the kernels' cache, discovery)."""
    prof = _PROFILE.pop("prof", None)
    if prof is not None:
        prof.clear()
        _PROFILE["base"] = _cpu_now()


def profiled(main, name):
    """Run ``main()``; with ``BLF_PROFILE_DIR`` set, under cProfile, the statistics
    written to ``$BLF_PROFILE_DIR/<name>-<pid>.prof`` (read them with ``python -m pstats``) and
    the process's CPU seconds beside them (``<name>-<pid>.json``: ``process_cpu_s`` of every
    thread, ``main_thread_cpu_s``, ``wall_s``; ``marked``: from the node's :func:`profile_mark` on,
    else from the start). ``BLF_PROFILE_CLOCK=cpu`` profiles process CPU time instead of wall time
    (with more processes than cores, wall time also counts the time a process was preempted),
    ``thread`` the main thread's CPU time (what the middleware's own threads spend is then the
    difference of the two CPU figures)."""
    unfailing_output()
    d = os.environ.get("BLF_PROFILE_DIR")
    if not d:
        return main()
    import cProfile

    clock = {"cpu": time.process_time, "thread": time.thread_time}.get(os.environ.get("BLF_PROFILE_CLOCK"))
    prof = cProfile.Profile(clock) if clock else cProfile.Profile()
    _PROFILE.update(prof=prof, base=_cpu_now())
    try:
        return prof.runcall(main)
    finally:
        out = pathlib.Path(d)
        out.mkdir(parents=True, exist_ok=True)
        prof.dump_stats(str(out / f"{name}-{os.getpid()}.prof"))
        end, base = _cpu_now(), _PROFILE["base"]
        cpu = {k: end[k] - base[k] for k in end}
        cpu["marked"] = "prof" not in _PROFILE
        (out / f"{name}-{os.getpid()}.json").write_text(json.dumps(cpu))
