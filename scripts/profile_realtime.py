#!/usr/bin/env python3
"""Where a real-time tick's time goes: the ROS swarm in real time under cProfile (the main
thread's CPU time, ``BLF_PROFILE_CLOCK=thread``), each process's self time split into the parts
of a tick, and the CPU its middleware threads take beside it.

    python scripts/profile_realtime.py [--n 3 10 30] [--seconds 10] [--agents-per-process K]

For each N: ``blf-launch`` of the generated helix line (blf_core.scenario.generated.helix_line)
in real time for *seconds* of simulated time, with ``BLF_PROFILE_DIR``; each node forgets its
start (blf_ros.runtime.profile_mark at its first tick or physics step: imports, the kernels'
cache, discovery): microseconds of CPU per agent tick (agents) or physics step (simulator), per
part, and the process's CPU per second of the run. cProfile's own cost inflates Python-heavy
parts (read the split, not the sum). The floor beside it is ``scripts/bench_pingpong.py`` (an
rclpy publish/receive pair).

Parts (by the function's file and name):
  clock     the agent's clock: /clock handling (on_clock, the Clock message) before the agents
            had their own; then the epoch (on_swarm_status) and the deadline (next_tick_ns,
            sim_now_ns, on_tick_due)
  take      taking messages from rcl (rclpy's take, the executor's take loop)
  wire      the project's CDR codec (blf_ros.wire, blf_ros.cdr): decode and encode
  publish   Publisher.publish (rcl's serialization of typed messages, the write)
  law       blf_core: the asynchronous protocol, the laws, the kernels
  executor  the LeanExecutor's and rclpy's executor code, timers, wait sets, the handles of
            services looked at in every wake-up
  plant     (simulator) blf_core.engine.plant, stepping, the record and its writing
  other     the rest (the node classes' own code, logging, numpy outside blf_core)
  dds       the middleware's own threads (Fast DDS's receive and event threads): the process's
            CPU less its main thread's

Run it on a quiet machine: it prints a table and, with --json FILE, writes the figures.
"""

import argparse
import collections
import json
import os
import pathlib
import pstats
import subprocess
import sys
import tempfile

import yaml

ROOT = pathlib.Path(__file__).resolve().parent.parent
CLOCK = ("on_clock", "on_swarm_status", "next_tick_ns", "sim_now_ns", "on_tick_due")
PARTS = ("clock", "take", "wire", "publish", "law", "executor", "plant", "other", "dds")


EXECUTOR_CALLS = (
    "wait",
    "add_subscription",
    "add_timer",
    "add_guard",
    "add_service",
    "add_client",
    "get_ready_entities",
    "_rclpy_pybind11.ok",
    "is_ready",
    "call_timer",
    "time_until_next_call",
)


def part(filename, name):
    """The part of a tick a function's self time belongs to (module docstring)."""
    f = filename.replace("\\", "/")
    if name in CLOCK or "rosgraph_msgs" in f or "builtin_interfaces" in f:
        return "clock"
    if "blf_ros/wire.py" in f or "blf_ros/cdr.py" in f:
        return "wire"
    if (name == "publish" and "rclpy/publisher.py" in f) or "publish_raw" in name or "<method 'publish'" in name:
        return "publish"
    if "take" in name and ("rclpy" in f or "executor" in f or f == "~"):
        return "take"
    if any(m in f for m in ("blf_core/engine/plant.py", "blf_core/record", "stepping.py", "dynamics.py", "_npyio")):
        return "plant"
    if "blf_core" in f:
        return "law"
    if "executor" in f or any(f"rclpy/{m}.py" in f for m in ("timer", "task", "context", "service", "client")):
        return "executor"
    if any(c in name for c in EXECUTOR_CALLS):
        return "executor"
    return "other"


def split(prof_file):
    """{part: self CPU seconds} of one .prof (the main thread), its dds part (from the process's
    CPU file beside it), and the call counts of the ticks and physics steps."""
    st = pstats.Stats(str(prof_file))
    out = collections.Counter()
    calls = collections.Counter()
    for (filename, _, name), (_, ncalls, tottime, _, _) in st.stats.items():
        out[part(filename, name)] += tottime
        if name in ("on_clock", "tick", "rt_step"):
            calls[name] += ncalls
    cpu = json.loads(prof_file.with_suffix(".json").read_text())
    if not cpu["marked"]:
        raise SystemExit(f"{prof_file}: the node never marked its run's start (blf_ros.runtime.profile_mark)")
    out["dds"] = cpu["process_cpu_s"] - cpu["main_thread_cpu_s"]
    return out, cpu["process_cpu_s"], calls, cpu["wall_s"]


def one_run(n, seconds, per_process, tmp, env):
    """One profiled real-time run: per process kind, the parts' CPU seconds, the processes' CPU
    and the calls, and the slowest agent's rate."""
    sys.path.insert(0, str(ROOT / "src" / "blf_core"))
    from blf_core.scenario.generated import helix_line

    tag = f"n{n}_k{per_process}_s{seconds:g}"
    cfg = tmp / f"prof_{tag}.yaml"
    cfg.write_text(yaml.safe_dump(helix_line(n, 0.01, int(round(seconds / 0.01)))))
    out, prof = tmp / f"run_{tag}", tmp / f"prof_{tag}"
    cmd = [
        sys.executable, "-m", "blf_sim.launch", str(cfg), "--out", str(out), "--no-mcap", "--no-report",
        "--quiet", "--domain-id", env["ROS_DOMAIN_ID"], "--step-timeout", "30", "--startup-timeout", "180",
        "--agents-per-process", str(per_process), "--timing", "realtime",
    ]  # fmt: skip
    e = dict(env, BLF_PROFILE_DIR=str(prof), BLF_PROFILE_CLOCK="thread")
    subprocess.run(cmd, capture_output=True, text=True, env=e, timeout=900)
    m = json.loads((out / "metrics.json").read_text())
    agents = list(((m.get("timing") or {}).get("agents") or {}).values())
    res = {"completed": m.get("completed"), "rate_min_hz": min((a["control_rate_hz"] for a in agents), default=None)}
    for kind, pattern in (("agent", "agent-*.prof"), ("sim", "sim-*.prof")):
        parts, cpu, calls, wall = collections.Counter(), 0.0, collections.Counter(), 0.0
        for f in sorted(prof.glob(pattern)):
            o, c, k, w = split(f)
            parts.update(o)
            cpu += c
            calls.update(k)
            wall = max(wall, w)
        res[kind] = (parts, cpu, calls, wall)
    return res


def run(n, seconds, per_process, tmp, env):
    """The figures of N agents (module docstring)."""
    a = one_run(n, seconds, per_process, tmp, env)
    res = {"n": n, "agents_per_process": per_process, "seconds": seconds}
    res["completed"], res["rate_min_hz"] = a["completed"], a["rate_min_hz"]
    parts, cpu, calls, wall = a["agent"]
    ticks = max(1, calls["tick"])  # every agent's ticks in these processes
    res["agent_us_per_tick"] = {p: 1e6 * parts[p] / ticks for p in PARTS}
    res["agent_cpu_s_per_s"] = cpu / n / wall
    res["clock_messages_per_tick"] = calls["on_clock"] / ticks
    parts, cpu, calls, wall = a["sim"]
    steps = max(1, calls["rt_step"])
    res["sim_us_per_step"] = {p: 1e6 * parts[p] / steps for p in PARTS}
    res["sim_cpu_s_per_s"] = cpu / wall
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[3, 10, 30])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--agents-per-process", default="1", help="K or auto (blf-launch's option; default 1)")
    ap.add_argument("--json", help="write the figures to this file")
    args = ap.parse_args()
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.setdefault("ROS_DOMAIN_ID", "77")
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for n in args.n:
            r = run(n, args.seconds, args.agents_per_process, pathlib.Path(d), env)
            rows.append(r)
            a, s = r["agent_us_per_tick"], r["sim_us_per_step"]
            print(
                f"N = {n}: completed {r['completed']}, slowest agent {r['rate_min_hz']} Hz, agent CPU "
                f"{r['agent_cpu_s_per_s']:.3f} s/s each, /clock messages {r['clock_messages_per_tick']:.1f} "
                f"per tick, simulator CPU {r['sim_cpu_s_per_s']:.3f} s/s",
                flush=True,
            )
            print("  agent us/tick: " + ", ".join(f"{p} {a[p]:.0f}" for p in PARTS), flush=True)
            print("  simulator us/physics step: " + ", ".join(f"{p} {s[p]:.1f}" for p in PARTS), flush=True)
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
