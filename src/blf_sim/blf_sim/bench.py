"""``blf-bench``: benchmark (not a test) of the middleware floor, the ROS lockstep and
the offline engine. Prints a table and writes JSON (``--json``).

- floor: rclpy ping-pong round trips per second between two processes, with the
  lockstep's QoS, executor and message types (AgentState out, AgentControl back),
  for the nodes' LeanExecutor and for rclpy's SingleThreadedExecutor;
- ROS lockstep steps per second for N agents (one process per agent, no MCAP,
  no report) and the peak resident and private memory of each agent process; for N >= 6 also
  with the agents spread over as many processes as there are CPUs
  (``--agents-per-process``); N = 3 also with SingleThreadedExecutor and with the
  three agents in one process;
- offline engine steps per second and real-time factor, both modes, for the paper's
  60 s horizon (whole run with its record, and the stepping loop alone);
- the per-agent cost of the matrix M = (a_e I + a_b L)^-1 in the printed form
  (inverting the N x N matrix and its 2N x 2N twin) and in ours (1 + deg columns
  from the eigendecomposition);
- the fitted exponent b of cost ~ N^b for all of these;
- the ROS real-time mode (``--timing realtime``) for N agents, one process per agent
  and as ``--agents-per-process auto`` chooses: the slowest agent's control rate (in
  simulated time) against the 100 Hz asked, p99 tick jitter, p99 state-to-control
  latency (from the state's sampling to the control at the plant: the agent's clock
  phase is part of it) and p99 delivery (from the tick to the plant), the achieved
  real-time factor and the simulator's overruns, and per agent the RSS and PSS of its
  process (the largest sampled, shared among the agents it hosts) and its CPU seconds
  per second; N = 3 also at rtf 5; then the largest N holding 100 Hz (every agent at
  >= 99 Hz) with p99 delivery under 5 ms, per grouping.

    blf-bench [--ros-n 3 6 10 16] [--offline-n 3 10 30 100] [--realtime-n 3 10 20 30] [--json bench.json]
"""

import json
import math
import os
import pathlib
import subprocess
import sys
import tempfile
import time

import yaml

from blf_core.errors import ArgumentParser
from blf_core.scenario.generated import helix_line


def floor(count, env, executor="lean"):
    script = pathlib.Path(os.environ.get("BLF_SWARM_ROOT", ".")) / "scripts" / "bench_pingpong.py"
    r = subprocess.run(
        [sys.executable, str(script), "--count", str(count)],
        capture_output=True,
        text=True,
        env=dict(env, BLF_EXECUTOR=executor),
        timeout=180,
    )
    for line in r.stdout.splitlines():
        if line.startswith("round trips/s:"):
            return float(line.split(":")[1].split()[0])
    raise RuntimeError(f"ping-pong failed: {r.stdout[-300:]} {r.stderr[-300:]}")


def _kb(text, key):
    for line in text.splitlines():
        if line.startswith(key):
            return int(line.split()[1])
    return 0


def _agent_pids(needle):
    """(pid, command line split at NUL) of every agent process of the run whose params file is
    *needle* (bytes)."""
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            cmd = pathlib.Path(f"/proc/{d}/cmdline").read_bytes()
        except OSError:
            continue
        if needle in cmd and b"blf_agent.agent_node" in cmd:
            yield d, cmd.split(b"\0")


def _rss_peak(needle, peak, private):
    """Peak resident (VmHWM) and private (USS: not shared with other processes) kB of the agent processes."""
    for d, _ in _agent_pids(needle):
        try:
            peak[d] = max(peak.get(d, 0), _kb(pathlib.Path(f"/proc/{d}/status").read_text(), "VmHWM:"))
            roll = pathlib.Path(f"/proc/{d}/smaps_rollup").read_text()
            private[d] = max(private.get(d, 0), _kb(roll, "Private_Clean:") + _kb(roll, "Private_Dirty:"))
        except OSError:
            continue


def _launch_cmd(cfg, out, env, per_process):
    """blf-launch of scenario *cfg* into *out*, quiet, without MCAP and report, on env's domain."""
    return [
        sys.executable,
        "-m",
        "blf_sim.launch",
        str(cfg),
        "--out",
        str(out),
        "--no-mcap",
        "--no-report",
        "--quiet",
        "--domain-id",
        env["ROS_DOMAIN_ID"],
        "--step-timeout",
        "30",
        "--startup-timeout",
        "120",
        "--agents-per-process",
        str(per_process),
    ]


def ros_lockstep(n, steps, env, tmp, per_process=1, executor="lean"):
    cfg = tmp / f"bench_n{n}.yaml"
    cfg.write_text(yaml.safe_dump(helix_line(n, 0.01, steps)))
    out = tmp / f"ros_n{n}_k{per_process}_{executor}"
    cmd = _launch_cmd(cfg, out, env, per_process)
    p = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        env=dict(env, BLF_EXECUTOR=executor),
        text=True,
        start_new_session=True,
    )
    peak, private = {}, {}
    needle = str(out / "params.yaml").encode()
    deadline = time.monotonic() + 900
    while p.poll() is None and time.monotonic() < deadline:
        _rss_peak(needle, peak, private)
        time.sleep(0.5)
    if p.poll() is None:
        os.killpg(p.pid, 9)
    text = p.communicate()[0]
    m = json.loads((out / "metrics.json").read_text())
    if not m.get("completed"):
        raise RuntimeError(f"N = {n}: run did not complete: {m.get('stop_reason')} {text[-300:]}")
    return {
        "n": n,
        "agents_per_process": per_process,
        "executor": executor,
        "steps": m["steps"],
        "steps_per_s": m["steps_per_s"],
        "wall_s": m["wall_time_s"],
        "peak_rss_mb_per_agent": (max(peak.values()) / 1024.0 / per_process) if peak else None,
        "peak_private_mb_per_agent": (max(private.values()) / 1024.0 / per_process) if private else None,
    }


def _agent_processes(needle):
    """{pid: (agents hosted, RSS kB, PSS kB, CPU s)} of the agent processes of the run whose
    params file is *needle* (one with ``--agents a,b,c`` hosts several)."""
    out = {}
    tick = os.sysconf("SC_CLK_TCK")
    for d, args in _agent_pids(needle):
        try:
            hosted = len(args[args.index(b"--agents") + 1].split(b",")) if b"--agents" in args else 1
            roll = pathlib.Path(f"/proc/{d}/smaps_rollup").read_text()
            stat = pathlib.Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()
            cpu = (int(stat[11]) + int(stat[12])) / tick  # utime + stime
            out[d] = (hosted, _kb(roll, "Rss:"), _kb(roll, "Pss:"), cpu)
        except (OSError, ValueError, IndexError):
            continue
    return out


def ros_realtime(n, seconds, env, tmp, per_process=1, rtf=1.0):
    """One real-time run of helix_line(n) for *seconds* of simulated time; its timing figures, and
    per agent its process's RSS and PSS (the largest sampled, divided among the agents it hosts)
    and CPU time per second of wall time."""
    cfg = tmp / f"rt_n{n}.yaml"
    cfg.write_text(yaml.safe_dump(helix_line(n, 0.01, int(round(seconds / 0.01)))))
    out = tmp / f"rt_n{n}_k{per_process}_rtf{rtf:g}"
    cmd = [
        *_launch_cmd(cfg, out, env, per_process),
        "--timing",
        "realtime",
        "--set",
        f"timing.rtf={rtf}",
    ]
    p = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, text=True, start_new_session=True
    )
    needle, procs, first = str(out / "params.yaml").encode(), {}, {}
    sim_log, started = out / "logs" / "blf_sim.log", False
    deadline = time.monotonic() + 900
    while p.poll() is None and time.monotonic() < deadline:
        now = time.monotonic()
        # CPU from the run's start on (not the imports and the kernels' loading before it)
        started = started or (sim_log.exists() and "every agent connected; starting" in sim_log.read_text())
        for pid, v in _agent_processes(needle).items():
            if started:
                first.setdefault(pid, (now, v[3]))
            old = procs.get(pid)
            procs[pid] = (v[0], max(v[1], old[1] if old else 0), max(v[2], old[2] if old else 0), v[3], now)
        time.sleep(0.5)
    if p.poll() is None:
        os.killpg(p.pid, 9)
    stdout = p.communicate()[0]
    m = json.loads((out / "metrics.json").read_text())
    t = m.get("timing") or {}
    agents = list((t.get("agents") or {}).values())
    worst = lambda key, q: max((a[key][q] for a in agents if a[key][q] is not None), default=None)  # noqa: E731
    rates = [a["control_rate_hz"] or 0.0 for a in agents]  # an agent that made no control: 0 Hz
    return {
        "n": n,
        "agents_per_process": per_process,
        "rtf_asked": rtf,
        "completed": m.get("completed"),
        "stop_reason": m.get("stop_reason"),
        "rtf_achieved": t.get("rtf_achieved"),
        "overruns": t.get("overruns"),
        "slip_s": t.get("slip_s"),
        "rate_min_hz": min(rates, default=None),
        "rate_mean_hz": (sum(rates) / len(rates)) if rates else None,
        "jitter_p99_ms": worst("jitter_ms", "p99"),
        "latency_p99_ms": worst("latency_ms", "p99"),
        "delivery_p99_ms": worst("delivery_ms", "p99"),
        "grouping": _grouping(cfg, per_process),
        "agent_processes": len(procs),
        "rss_mb_per_agent": _per_agent(procs, 1),
        "pss_mb_per_agent": _per_agent(procs, 2),
        "cpu_per_agent": _cpu_per_agent(procs, first),
        "log_tail": "" if m.get("completed") else stdout[-400:],
    }


def _grouping(cfg, per_process):
    """What the launcher does with *per_process* (``auto``: blf_sim.plan.auto_grouping on this machine)."""
    if per_process != "auto":
        return f"{per_process} per process"
    from blf_core.scenario.config import load_scenario

    from .plan import auto_grouping, usable_cores

    scn = load_scenario(cfg)
    scn.timing.mode = "realtime"
    return "auto: " + auto_grouping(scn, usable_cores())[1]


def _per_agent(procs, i):
    """The largest of the agent processes' memory figure *i* (kB) per agent it hosts, MB."""
    return max((v[i] / v[0] / 1024.0 for v in procs.values()), default=None)


def _cpu_per_agent(procs, first):
    """CPU seconds per wall second per agent, the largest over the agent processes (from the first
    sample after the run started to the last sample of each)."""
    rates = [
        (v[3] - first[pid][1]) / (v[4] - first[pid][0]) / v[0]
        for pid, v in procs.items()
        if pid in first and v[4] - first[pid][0] > 1.0
    ]
    return max(rates, default=None)


def resolvent_cost(n, repeat=200):
    """Seconds per agent-step for M's columns: printed form (inv of N x N and 2N x 2N) vs
    :meth:`blf_core.control.distributed.Agent.resolvent_columns` (the middle agent of a path)."""
    import numpy as np
    from blf_core.scenario.config import Scenario
    from blf_core.control.distributed import Agent

    scn = Scenario(helix_line(n, 0.01, 10), mode="distributed")
    g, i = scn.graph, n // 2
    agent = Agent(
        g.agent_ids[i], g, scn.gains, scn.params[i], scn.trajectory, scn.dt, rows=scn.row_inputs, control=scn.control
    )
    cols, lam, L = agent.cols, g.eigvals, g.laplacian
    I1, I2, L2 = np.eye(n), np.eye(2 * n), np.kron(L, np.eye(2))

    def printed():
        return np.linalg.inv(0.7 * I1 + 1.3 * L)[:, cols], np.linalg.inv(0.7 * I2 + 1.3 * L2)

    def ours():
        return agent.resolvent_columns(0.7 + 1.3 * lam)

    out = {}
    for name, fn in (("printed", printed), ("ours", ours)):
        fn()
        reps = max(3, repeat // max(1, n // 10))
        t0 = time.perf_counter()
        for _ in range(reps):
            fn()
        out[name] = (time.perf_counter() - t0) / reps
    return out


def offline(n, steps, mode):
    """One offline run of *steps* (default 6000: the paper's 60 s at dt = 0.01 s), after a
    10-step warm-up run that loads the compiled kernels (timed separately, ``load_s``).
    ``steps_per_s`` / ``real_time_factor``: the whole ``run()`` call, barrier check and
    record writing included; ``loop_*``: the stepping loop alone (metrics wall_time_s)."""
    from blf_core.scenario.config import Scenario
    from blf_core.engine import run

    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        run(Scenario(helix_line(n, 0.01, 10), mode=mode), pathlib.Path(d) / "warm", progress=False)
        load = time.perf_counter() - t0
        scn = Scenario(helix_line(n, 0.01, steps), mode=mode)
        t0 = time.perf_counter()
        m = run(scn, pathlib.Path(d) / "run", progress=False)
        wall = time.perf_counter() - t0
    return {
        "n": n,
        "mode": mode,
        "steps": m["steps"],
        "steps_per_s": m["steps"] / wall,
        "real_time_factor": m["steps"] * scn.dt / wall,
        "loop_steps_per_s": m["steps"] / m["wall_time_s"],
        "loop_real_time_factor": m["real_time_factor"],
        "load_s": load,
    }


def exponent(ns, per_step_cost):
    import numpy as np

    if len(ns) < 2:
        return None
    b, _ = np.polyfit(np.log(ns), np.log(per_step_cost), 1)
    return float(b)


def _fmt(b):
    return "n/a" if b is None else f"{b:.2f}"


def _parser():
    ap = ArgumentParser(
        prog="blf-bench",
        description="Benchmark (not a test) of the middleware floor (rclpy ping-pong round trips per second), "
        "the ROS lockstep (steps per second and memory per agent process for N agents) and the "
        "offline engine (steps per second and real-time factor, both modes), plus the per-agent "
        "cost of the matrix M = (a_e I + a_b L)^-1 and the fitted exponent b of cost ~ N^b. "
        "Prints a table; checks nothing. A full run takes about 5 minutes.",
        epilog="Exit codes: 0 figures printed; 1 a benchmark failed (traceback); 2 bad input. Runs in a "
        "ROS_DOMAIN_ID of its own and with LOCALHOST discovery unless ROS_AUTOMATIC_DISCOVERY_RANGE is set. See "
        "docs/PERFORMANCE.md.",
    )
    ap.add_argument(
        "--ros-n",
        type=int,
        nargs="*",
        default=[3, 6, 10, 16],
        metavar="N",
        help="numbers of agents N of the ROS lockstep runs (default: 3 6 10 16; --ros-n alone: no ROS runs)",
    )
    ap.add_argument(
        "--ros-steps",
        type=int,
        default=1500,
        metavar="STEPS",
        help="lockstep steps per ROS run, at dt = 0.01 s (default 1500, i.e. 15 s simulated)",
    )
    ap.add_argument(
        "--offline-n",
        type=int,
        nargs="*",
        default=[3, 10, 30, 100],
        metavar="N",
        help="numbers of agents for the offline engine runs, each in both modes; also the N of the "
        "M cost, with N = 300 (default: 3 10 30 100; --offline-n alone: no offline runs)",
    )
    ap.add_argument(
        "--offline-steps",
        type=int,
        default=6000,
        metavar="STEPS",
        help="steps per offline run, at dt = 0.01 s (default 6000: the paper's 60 s horizon)",
    )
    ap.add_argument(
        "--pings",
        type=int,
        default=2000,
        metavar="COUNT",
        help="ping-pong round trips per floor measurement, each executor (default 2000)",
    )
    ap.add_argument(
        "--realtime-n",
        type=int,
        nargs="*",
        default=[3, 10, 20, 30],
        metavar="N",
        help="numbers of agents of the ROS real-time runs, each one process per agent and grouped "
        "(--agents-per-process auto); N = 3 also at rtf 5 (default: 3 10 20 30; --realtime-n alone: none)",
    )
    ap.add_argument(
        "--realtime-s",
        type=float,
        default=10.0,
        metavar="SECONDS",
        help="simulated seconds per real-time run (default 10)",
    )
    ap.add_argument("--json", metavar="FILE", help="also write every figure to FILE as JSON (default: print only)")
    return ap


def _bench_floor(args, env, res):
    """The middleware floor with both executors into *res*; returns LeanExecutor's round trips/s."""
    fl = floor(args.pings, env)
    res["floor_round_trips_per_s"] = fl
    res["floor_round_trips_per_s_single"] = floor(args.pings, env, "single")
    print(
        f"floor: {fl:.0f} rclpy round trips/s with LeanExecutor, "
        f"{res['floor_round_trips_per_s_single']:.0f} with SingleThreadedExecutor "
        f"(target for N = 3: 0.5 x floor / 1.5 = {fl / 3:.0f} steps/s)",
        flush=True,
    )
    return fl


def _bench_lockstep(args, env, tmp, cpus, res):
    """The ROS lockstep runs of ``--ros-n`` into res["ros"], each printed."""
    res["ros"] = []
    for n in args.ros_n:
        runs = [(1, "lean")]
        if n == 3:
            runs += [(1, "single"), (3, "lean")]  # rclpy's executor; all three agents in one process
        if n >= 6 and cpus > 1:
            runs.append((math.ceil(n / cpus), "lean"))
        for k, ex in runs:
            r = ros_lockstep(n, args.ros_steps, env, tmp, k, ex)
            res["ros"].append(r)
            procs = math.ceil(n / k)
            print(
                f"ROS lockstep N = {n:>3}: {r['steps_per_s']:7.1f} steps/s ({procs} agent process(es), "
                f"{'LeanExecutor' if ex == 'lean' else 'SingleThreadedExecutor'}), per agent: peak RSS "
                f"{r['peak_rss_mb_per_agent'] or float('nan'):.0f} MB, private "
                f"{r['peak_private_mb_per_agent'] or float('nan'):.0f} MB",
                flush=True,
            )


def _bench_realtime(args, env, tmp, cpus, res):
    """The ROS real-time runs of ``--realtime-n`` into res["realtime"], each printed."""
    res["realtime"] = []
    for n in args.realtime_n:
        runs = [(1, 1.0), ("auto", 1.0)] + ([(1, 5.0), ("auto", 5.0)] if n == 3 else [])
        for k, rtf in runs:
            r = ros_realtime(n, args.realtime_s, env, tmp, k, rtf)
            res["realtime"].append(r)
            f = lambda v, d=1: "-" if v is None else f"{v:.{d}f}"  # noqa: E731
            print(
                f"ROS real time N = {n:>3}, rtf {rtf:g} asked: {'completed' if r['completed'] else 'STOPPED'}"
                f", rtf {f(r['rtf_achieved'], 2)} achieved, {r['overruns']} overruns; control rate min "
                f"{f(r['rate_min_hz'])} Hz (100 asked); p99 jitter {f(r['jitter_p99_ms'])} ms, p99 latency "
                f"{f(r['latency_p99_ms'])} ms, p99 delivery {f(r['delivery_p99_ms'])} ms; per agent RSS "
                f"{f(r['rss_mb_per_agent'], 0)} MB, PSS {f(r['pss_mb_per_agent'], 0)} MB, CPU "
                f"{f(r['cpu_per_agent'], 3)} s/s ({r['agent_processes']} agent process(es), {r['grouping']})"
                + ("" if r["completed"] else f"; stop: {r['stop_reason']}"),
                flush=True,
            )


def _bench_offline(args, res):
    """The offline engine runs of ``--offline-n``, both modes, into res["offline"], each printed."""
    res["offline"] = []
    for mode in ("centralized", "distributed"):
        for n in args.offline_n:
            r = offline(n, args.offline_steps, mode)
            res["offline"].append(r)
            print(
                f"offline {mode:<11} N = {n:>3}: {r['steps_per_s']:8.0f} steps/s, "
                f"{r['real_time_factor']:7.2f} x real time (dt = 0.01 s, {r['steps']} steps, record written); "
                f"loop alone {r['loop_steps_per_s']:8.0f} steps/s; kernels loaded in {r['load_s']:.2f} s",
                flush=True,
            )


def _bench_resolvent(args, res):
    """The per-agent cost of M for ``--offline-n`` and N = 300 into res["resolvent"], each printed."""
    res["resolvent"] = []
    for n in sorted(set(args.offline_n) | {300}):
        c = resolvent_cost(n)
        res["resolvent"].append({"n": n, "printed_s": c["printed"], "ours_s": c["ours"]})
        print(
            f"M = (a_e I + a_b L)^-1 per agent-step, N = {n:>3}: printed form (2 inversions) "
            f"{c['printed'] * 1e6:9.1f} us, ours (1 + deg columns) {c['ours'] * 1e6:7.1f} us",
            flush=True,
        )


def _fit_exponents(res):
    """The exponents b of cost ~ N^b into *res*, printed; returns the lockstep runs with one
    agent per process and LeanExecutor (the ROS exponent's)."""
    single = [r for r in res["ros"] if r["agents_per_process"] == 1 and r["executor"] == "lean"]
    res["exponent_ros"] = exponent([r["n"] for r in single], [1.0 / r["steps_per_s"] for r in single])
    for mode in ("centralized", "distributed"):
        rows = [r for r in res["offline"] if r["mode"] == mode]
        res[f"exponent_offline_{mode}"] = exponent([r["n"] for r in rows], [1.0 / r["steps_per_s"] for r in rows])
    ns = [r["n"] for r in res["resolvent"]]
    res["exponent_resolvent_printed"] = exponent(ns, [r["printed_s"] for r in res["resolvent"]])
    res["exponent_resolvent_ours"] = exponent(ns, [r["ours_s"] for r in res["resolvent"]])
    top = res["resolvent"][-2:]  # the two largest N: the asymptotic slope
    res["slope_resolvent_printed_top"] = exponent([r["n"] for r in top], [r["printed_s"] for r in top])
    res["slope_resolvent_ours_top"] = exponent([r["n"] for r in top], [r["ours_s"] for r in top])
    print(
        f"cost ~ N^b: ROS step b = {_fmt(res['exponent_ros'])}, offline step centralized b = "
        f"{_fmt(res['exponent_offline_centralized'])}, distributed b = {_fmt(res['exponent_offline_distributed'])}; "
        f"per-agent M: printed b = {_fmt(res['exponent_resolvent_printed'])} (before), "
        f"ours b = {_fmt(res['exponent_resolvent_ours'])} (after); between the two largest N: printed "
        f"{_fmt(res['slope_resolvent_printed_top'])}, ours {_fmt(res['slope_resolvent_ours_top'])}"
    )
    return single


def _print_throughput_targets(res, single, fl):
    """The heading "targets:" and the step-rate targets: ROS lockstep N = 3 (against the floor
    *fl*) and N = 10, offline N = 3."""
    n3 = next((r for r in single if r["n"] == 3), None)
    n10 = [r for r in res["ros"] if r["n"] == 10 and r["executor"] == "lean"]
    off3 = next((r for r in res["offline"] if r["n"] == 3 and r["mode"] == "distributed"), None)
    print("targets:")
    n3g = next((r for r in res["ros"] if r["n"] == 3 and r["agents_per_process"] == 3), None)
    if n3:
        print(
            f"  ROS N = 3 >= {fl / 3:.0f} steps/s: {n3['steps_per_s']:.0f} (one process per agent) -> "
            f"{'met' if n3['steps_per_s'] >= fl / 3 else 'NOT met'}"
            + (f"; {n3g['steps_per_s']:.0f} with the three agents in one process" if n3g else "")
        )
    if n10:
        best = max(n10, key=lambda r: r["steps_per_s"])
        print(
            f"  ROS N = 10 >= 200 steps/s: {best['steps_per_s']:.0f} ({math.ceil(10 / best['agents_per_process'])} "
            f"agent processes) -> {'met' if best['steps_per_s'] >= 200 else 'NOT met'}"
        )
    if off3:
        print(
            f"  offline N = 3 >= 100 x real time: {off3['real_time_factor']:.1f} -> "
            f"{'met' if off3['real_time_factor'] >= 100 else 'NOT met'}"
        )


def _print_realtime_targets(res):
    """The targets of the ROS real-time mode: the largest N holding 100 Hz, N = 10's delivery, N = 3 at rtf 5."""
    rt = [r for r in res.get("realtime", []) if r["completed"] and r["rtf_asked"] == 1.0]
    for grouping in (1, "auto"):
        holds = [
            r["n"]
            for r in rt
            if r["agents_per_process"] == grouping
            and (r["rate_min_hz"] or 0) >= 99.0
            and r["delivery_p99_ms"] is not None
            and r["delivery_p99_ms"] < 5.0
        ]
        if rt:
            print(
                f"  real time, largest N holding 100 Hz (every agent >= 99 Hz) with p99 delivery < 5 ms, "
                f"{'one process per agent' if grouping == 1 else 'grouped (auto)'}: "
                f"{max(holds) if holds else 'none'} (of N = {sorted({r['n'] for r in rt})})"
            )
    r10 = [r for r in rt if r["n"] == 10]
    if r10:
        best = min(r10, key=lambda r: r["delivery_p99_ms"] or math.inf)
        print(
            f"  real time N = 10 at 100 Hz with p99 state-to-control under 5 ms: latency "
            f"{best['latency_p99_ms']:.1f} ms (the clock phases alone spread it over a period), delivery "
            f"{best['delivery_p99_ms']:.1f} ms, rate min {best['rate_min_hz']:.1f} Hz -> delivery "
            f"{'met' if best['delivery_p99_ms'] < 5 and best['rate_min_hz'] >= 99 else 'NOT met'}"
        )
    r35 = [r for r in res.get("realtime", []) if r["n"] == 3 and r["rtf_asked"] == 5.0]
    if r35:
        r = r35[0]
        ok = r["completed"] and (r["rtf_achieved"] or 0) >= 5 * 0.98 and (r["rate_min_hz"] or 0) >= 99
        print(
            f"  real time N = 3 at rtf >= 5, every agent at its rate in simulated time: rtf "
            f"{r['rtf_achieved'] or float('nan'):.2f}, rate min {r['rate_min_hz'] or float('nan'):.1f} Hz -> "
            f"{'met' if ok else 'NOT met'}"
        )


def check_args(args):
    """The error line of bad blf-bench *args* (None when they are good): agent numbers outside
    2..MAX_AGENTS (ROS runs: ..BENCH_MAX_ROS_AGENTS), steps and pings outside 1..BENCH_MAX_STEPS,
    real-time seconds outside (0, 3600], a --json FILE whose folder does not exist."""
    from blf_core.errors import short_repr
    from blf_core.limits import BENCH_MAX_ROS_AGENTS, BENCH_MAX_STEPS, MAX_AGENTS

    for opt, values, top in (
        ("--ros-n", args.ros_n, BENCH_MAX_ROS_AGENTS),
        ("--realtime-n", args.realtime_n, BENCH_MAX_ROS_AGENTS),
        ("--offline-n", args.offline_n, MAX_AGENTS),
    ):
        bad = [n for n in values if not 2 <= n <= top]
        if bad:
            return f"{opt}: {short_repr(bad[0])} agents; must be in 2..{top}"
    for opt, v in (("--ros-steps", args.ros_steps), ("--offline-steps", args.offline_steps), ("--pings", args.pings)):
        if not 1 <= v <= BENCH_MAX_STEPS:
            return f"{opt}: must be in 1..{BENCH_MAX_STEPS}, got {short_repr(v)}"
    if not 0 < args.realtime_s <= 3600:  # NaN fails too
        return f"--realtime-s: must be in (0, 3600] s, got {args.realtime_s}"
    if args.json is not None and not pathlib.Path(args.json).resolve().parent.is_dir():
        return f"--json {args.json}: its folder does not exist"
    return None


def main(argv=None):
    args = _parser().parse_args(argv)
    error = check_args(args)
    if error:
        print(f"blf-bench: error: {error}", file=sys.stderr)
        return 2
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import domain_coordinator

    cpus = os.cpu_count() or 1
    from blf_core import kernels

    res = {"machine": {"cpus": cpus}, "compiled_kernels": kernels.JIT}
    print(f"kernels: {'compiled (numba)' if kernels.JIT else 'interpreted (BLF_JIT=0 or no numba)'}", flush=True)
    with domain_coordinator.domain_id() as dom, tempfile.TemporaryDirectory() as tmp:
        env["ROS_DOMAIN_ID"] = str(dom)
        tmp = pathlib.Path(tmp)
        fl = _bench_floor(args, env, res)
        _bench_lockstep(args, env, tmp, cpus, res)
        _bench_realtime(args, env, tmp, cpus, res)
    _bench_offline(args, res)
    _bench_resolvent(args, res)
    single = _fit_exponents(res)
    _print_throughput_targets(res, single, fl)
    _print_realtime_targets(res)
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
