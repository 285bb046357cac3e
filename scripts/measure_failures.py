#!/usr/bin/env python3
"""Measure how fast the swarm detects a failure and how long until every node is gone.

    scripts/measure_failures.py [--repeat 3] [--step-timeout 3] [--keep DIR]

Runs the real swarm (``blf-launch``, scenario 1, a free ROS domain) once per fault
and repeat, injects the fault once the lockstep runs, and prints one line per
fault: detection time (fault -> the first line that names it, from the launcher
or a node's log) and end time (fault -> every process of the run gone), min /
median / max over the repeats, and what the record kept. The faults:

- ``agent-kill``:   SIGKILL of agent 2 (the launcher notices its exit)
- ``sim-kill``:     SIGKILL of the simulator (the launcher notices; rebuilds the metrics)
- ``launcher-kill``: SIGKILL of the launcher (every node notices it is re-parented)
- ``agent-freeze``: SIGSTOP of agent 2 (its neighbours time out after step_timeout)

Run it with the environment of ``scripts/env.sh``. Figures go to docs/PERFORMANCE.md.
"""

import argparse
import json
import os
import pathlib
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]

from blf_sim.processes import run_processes as processes_of  # noqa: E402


def wait_for(pred, timeout, interval=0.02):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(interval)
    return False


DETECT = {
    "agent-kill": r"blf_agent_2 \(pid \d+\) killed by SIGKILL",
    "sim-kill": r"blf_sim \(pid \d+\) killed by SIGKILL",
    "launcher-kill": r"the launcher \(pid \d+\) is gone",
    "agent-freeze": r"timed out after .* waiting for (consensus of step \d+ from neighbour\(s\) \[2\]|the control of "
    r"agent\(s\) \[2\])",
}


def one(fault, step_timeout, workdir):
    run_dir = workdir / f"{fault}-{time.monotonic_ns()}"
    cmd = [
        sys.executable,
        "-m",
        "blf_sim.launch",
        str(ROOT / "config" / "s1_distributed.yaml"),
        "--set",
        "horizon=60",
        "--out",
        str(run_dir),
        "--step-timeout",
        str(step_timeout),
        "--grace",
        "2",
        "--no-report",
    ]
    lines = []  # (monotonic time, line) of the launcher's output
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    reader = threading.Thread(target=lambda: [lines.append((time.monotonic(), ln)) for ln in p.stdout], daemon=True)
    reader.start()
    try:
        log = run_dir / "logs" / "blf_sim.log"
        if not wait_for(lambda: log.exists() and "progress: step 600/" in log.read_text(), 120):
            raise RuntimeError(f"{fault}: the run did not reach step 600")
        procs = processes_of(run_dir)
        target = {"agent-kill": b"agent_id:=2", "agent-freeze": b"agent_id:=2", "sim-kill": b"blf_sim.sim_node"}
        if fault == "launcher-kill":
            victim, sig = p.pid, signal.SIGKILL
        else:
            victim = next(pid for pid, c in procs.items() if target[fault] in c)
            sig = signal.SIGSTOP if fault == "agent-freeze" else signal.SIGKILL
        t0 = time.monotonic()
        os.kill(victim, sig)
        pattern = re.compile(DETECT[fault])

        def detected():
            if any(pattern.search(ln) for _, ln in lines):
                return next(t for t, ln in lines if pattern.search(ln))
            for f in (run_dir / "logs").iterdir():
                if pattern.search(f.read_text(errors="replace")):
                    return time.monotonic()
            return None

        t_detect = None
        end = time.monotonic() + 4 * step_timeout + 30
        while time.monotonic() < end:
            t_detect = t_detect or detected()
            if (
                not processes_of(run_dir)
                and p.poll() is not None
                or (fault == "launcher-kill" and not processes_of(run_dir))
            ):
                break
            time.sleep(0.02)
        t_end = time.monotonic()
        t_detect = t_detect or detected()
        if fault == "launcher-kill":
            p.wait(timeout=10)
    finally:
        for pid in processes_of(run_dir):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
        p.wait(timeout=10)
    m = json.loads((run_dir / "metrics.json").read_text()) if (run_dir / "metrics.json").exists() else {}
    return {
        "detect": (t_detect - t0) if t_detect else None,
        "end": t_end - t0,
        "rows": m.get("rows"),
        "completed": m.get("completed"),
        "stop_reason": m.get("stop_reason"),
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--step-timeout", type=float, default=3.0)
    ap.add_argument("--faults", default=",".join(DETECT))
    ap.add_argument("--keep", help="keep the run directories here")
    args = ap.parse_args(argv)
    work = pathlib.Path(args.keep) if args.keep else pathlib.Path(tempfile.mkdtemp(prefix="blf-faults-"))
    work.mkdir(parents=True, exist_ok=True)
    print(f"step_timeout {args.step_timeout} s, {args.repeat} repeats; runs in {work}", flush=True)
    for fault in args.faults.split(","):
        res = []
        for i in range(args.repeat):
            r = one(fault, args.step_timeout, work)
            res.append(r)
            det = f"{r['detect']:.2f} s" if r["detect"] is not None else "never"
            print(
                f"  {fault} #{i + 1}: detected after {det}, all gone after {r['end']:.2f} s; "
                f"rows kept {r['rows']}, completed {r['completed']}",
                flush=True,
            )
        det = [r["detect"] for r in res if r["detect"] is not None]
        ends = [r["end"] for r in res]
        fmt = lambda v: f"{min(v):.2f} / {statistics.median(v):.2f} / {max(v):.2f} s" if v else "never"  # noqa
        print(
            f"{fault}: detection {fmt(det)}, everything stopped {fmt(ends)} (min / median / max); "
            f"stop_reason: {res[-1]['stop_reason']}",
            flush=True,
        )
    if not args.keep:
        import shutil

        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
