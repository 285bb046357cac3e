"""Process helpers for tests: every child is started in its own process group
and stopped with SIGINT, then SIGTERM, then SIGKILL, each after a grace period."""

import subprocess
import threading
import time

from blf_sim.processes import stop_groups


def spawn(cmd, **kw):
    """Start *cmd* in a new session (own process group), text pipes for output."""
    kw.setdefault("stdout", subprocess.PIPE)
    kw.setdefault("stderr", subprocess.PIPE)
    return subprocess.Popen(cmd, start_new_session=True, text=True, **kw)


def stop(proc, grace=3.0):
    """Stop *proc*'s whole process group with the launcher's escalation (SIGINT, SIGTERM,
    SIGKILL, blf_sim.processes.stop_groups); return its exit code."""
    stop_groups([proc], grace)
    return proc.wait(timeout=grace)


def wait_for_line(proc, text, timeout, stream="stderr"):
    """Wait at most *timeout* s for a line containing *text* on *proc*'s *stream* (a pipe).

    The stream is read by a daemon thread that keeps draining it afterwards (so the
    child never blocks on a full pipe); returns the lines read so far (a list that
    keeps growing). Raises AssertionError with them on time-out or if the stream ends first.
    """
    lines, seen = [], threading.Event()

    def read():
        try:
            for ln in getattr(proc, stream):
                lines.append(ln)
                if text in ln:
                    seen.set()
        except ValueError:  # the pipe was closed by the test (communicate) while this read
            pass
        seen.set()

    threading.Thread(target=read, daemon=True).start()
    seen.wait(timeout)
    if not any(text in ln for ln in lines):
        raise AssertionError(
            f"{proc.args}: no line containing {text!r} on {stream} within {timeout} s; got: {''.join(lines)!r}"
        )
    return lines


def communicate(proc, timeout):
    """Wait at most *timeout* s for *proc*; on time-out stop it and raise with its output."""
    try:
        out, err = proc.communicate(timeout=timeout)
        return proc.returncode, out, err
    except subprocess.TimeoutExpired:
        stop(proc)
        out, err = proc.communicate()
        raise AssertionError(f"{proc.args} did not finish within {timeout} s\nstdout:\n{out}\nstderr:\n{err}") from None


def wait_until(pred, timeout, interval=0.05):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(interval)
    return pred()


def swarm_processes(run_dir):
    """PIDs of live processes started for *run_dir* (their command line names its params.yaml)."""
    from blf_sim.processes import run_processes

    return list(run_processes(run_dir))
