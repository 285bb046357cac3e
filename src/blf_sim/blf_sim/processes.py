"""Stopping child processes: SIGINT, then SIGTERM, then SIGKILL to each child's
process group, each after a grace period.

Every child is expected to lead its own process group (``start_new_session=True``),
so that a signal reaches its own children too. An rclpy process stuck in its
executor can ignore SIGINT and SIGTERM; SIGKILL is the last step. SIGINT and
SIGTERM are followed by SIGCONT, so that a stopped process (``kill -STOP``, a
debugger's stop) handles them instead of waiting for SIGKILL. Used by the
launcher (:func:`blf_sim.launch.stop_all`) and by the tests' process helpers.
"""

import os
import pathlib
import signal
import time

ESCALATION = (signal.SIGINT, signal.SIGTERM, signal.SIGKILL)


def group_alive(pgid):
    """True if a live (non-zombie) process of process group *pgid* exists."""
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] not in ("Z", "X"):
            return True
    return False


def run_processes(run_dir):
    """{pid: command line bytes} of the live (non-zombie) processes of the run in *run_dir*:
    every node blf-launch starts names the run's params.yaml on its command line."""
    needle = str(pathlib.Path(run_dir) / "params.yaml").encode()
    out = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            cmd = pathlib.Path(f"/proc/{d}/cmdline").read_bytes()
            state = pathlib.Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if needle in cmd and state != "Z":
            out[int(d)] = cmd
    return out


def signal_group(pgid, sig):
    """Send *sig* to process group *pgid*; a group that is gone already is no error."""
    try:
        os.killpg(pgid, sig)
    except ProcessLookupError:
        pass


def running(proc):
    """True while *proc* (a subprocess.Popen leading its group) or anything in its group lives."""
    return proc.poll() is None or group_alive(proc.pid)


def stop_groups(procs, grace, say=None, name=None):
    """Stop every process group led by *procs* (subprocess.Popen objects).

    SIGINT to every live group, wait up to *grace* s; then SIGTERM to those still
    running, then SIGKILL, each followed by the same wait. Before SIGTERM and
    SIGKILL, *say* (if given) gets a line naming what is still running (``name(proc)``,
    default the pid). Returns the procs whose group still has a live process.
    """
    name = name or (lambda p: str(p.pid))
    for sig in ESCALATION:
        live = [p for p in procs if running(p)]
        if not live:
            break
        if sig != signal.SIGINT and say is not None:
            say(f"{', '.join(name(p) for p in live)} still running after {grace} s: {sig.name}")
        for p in live:
            signal_group(p.pid, sig)
            if sig != signal.SIGKILL:
                signal_group(p.pid, signal.SIGCONT)  # a stopped (frozen) process handles it only then
        end = time.monotonic() + grace
        while time.monotonic() < end and any(running(p) for p in live):
            time.sleep(0.05)
    return [p for p in procs if running(p)]
