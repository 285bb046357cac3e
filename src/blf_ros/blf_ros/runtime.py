"""Life of a blf node process: its normal or faulty end, the last messages in flight, profiling."""
import os
import pathlib
import time


class Finished(Exception):
    """A node's normal or faulty end: *code* is the process exit code, the message says why."""

    def __init__(self, code, message):
        super().__init__(message)
        self.code = code


def linger(ex, seconds=0.5):
    """Keep spinning briefly after a node finished, so that reliable messages in flight
    (its last control, the simulator's status) reach their readers."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            ex.spin_once(timeout_sec=0.05)
        except Finished:
            pass


def profiled(main, name):
    """Run ``main()``; with ``BLF_PROFILE_DIR`` set, under cProfile, the statistics
    written to ``$BLF_PROFILE_DIR/<name>-<pid>.prof`` (read them with ``python -m pstats``).
    ``BLF_PROFILE_CLOCK=cpu`` profiles process CPU time instead of wall time (with more
    processes than cores, wall time also counts the time a process was preempted)."""
    d = os.environ.get("BLF_PROFILE_DIR")
    if not d:
        return main()
    import cProfile
    prof = cProfile.Profile(time.process_time) if os.environ.get("BLF_PROFILE_CLOCK") == "cpu" else cProfile.Profile()
    try:
        return prof.runcall(main)
    finally:
        pathlib.Path(d).mkdir(parents=True, exist_ok=True)
        prof.dump_stats(str(pathlib.Path(d) / f"{name}-{os.getpid()}.prof"))
