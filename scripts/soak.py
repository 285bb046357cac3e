#!/usr/bin/env python3
"""Soak run: a real-time swarm for a long time under a fault schedule, with a report.

    scripts/soak.py --out runs/soak                 # 6 agents, 30 min, faults every 3 min
    scripts/soak.py --out runs/soak --minutes 5     # a short trial

The swarm is ``blf-launch --timing realtime`` of a six-agent helix (helix4's formation and
gains, twenty times slower, so that a restarted quadcopter is still inside its barriers when its
new process joins; ring topology). Its fault schedule repeats every ``--period`` s: one agent
killed and restarted a second later (a new process that must join), a run-time topology change
(the ring with chords, then the ring again). Near the end the disk fills: the run directory is a
tmpfs of its own (root only; without root the run simply ends at its horizon) and a filler file
takes what is left, so the run must stop naming the file and keep every whole row.

Every ``--sample`` s the script records each process of the swarm (the launcher and its
children, restarted agents included): resident memory and open file handles. The report
(``soak.md``, ``soak.json``, ``soak.png`` in ``--out``) gives their growth over the run, every
scheduled fault against what ``metrics.json`` recorded, and whether the record has every row
from t = 0 to its stop. The growth checks fit the second half of the run: they mean something
from about 10 minutes on (in a shorter run the start-up's allocations dominate). Not part of
the test suite (it takes the run's length); its result is in docs/PERFORMANCE.md. Every
process it starts it stops; the tmpfs is unmounted at the end.
Exit 0 when every check holds, 1 otherwise, 2 on bad options.
"""

import argparse
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
HELIX = ROOT / "config" / "helix4_distributed.yaml"
GAINS = {"kb5": 0.45, "k1": 1.0e-2, "k3": 1.0e-2, "k2": 5.0}
"""The membership tests' gains on helix4 (test_membership_ros.py, TUNED)."""


def scenario(n, folder):
    """A helix of *n* agents 0.5 m apart in a vertical line, helix4 twenty times slower (0.1 m/s), its
    ring and ring-with-chords topology files in *folder*; returns (scenario, ring, chords) paths."""
    s = yaml.safe_load(HELIX.read_text())
    s["name"] = f"helix{n}_soak"
    s["horizon"] = 60.0
    s["trajectory"]["path"] = {
        "x": {"sines": [[4.0, 0.025, 0.0]]},
        "y": {"sines": [[4.0, 0.025, math.pi / 2]]},
        "z": {"rate": -0.01},
    }
    s["trajectory"]["offsets"] = [[0.0, 0.0, 0.5 * (n - 1 - k)] for k in range(n)]
    dz = [-0.1, 0.05, 0.0, 0.05, -0.05, 0.0]
    s["initial"] = {
        "X1": [0.5 * (n - 1 - k) + dz[k % len(dz)] for k in range(n)],
        "X2": [-0.005] * n,
        "X3": [0.0, 3.9] * n,  # x, y of each agent (the path starts at (0, 4))
        "X4": [0.095, 0.0] * n,  # vx, vy (the path's: 0.1, 0)
        "x5": [0.0, 0.0, 0.1],
        "x6": [0.0, 0.0, 0.0],
    }
    s["gains"].update(GAINS)
    ids = list(range(1, n + 1))
    ring = [(a, a % n + 1) for a in ids]
    chords = ring + [(a, a + n // 2) for a in ids[: n // 2] if a + n // 2 != a % n + 1]

    def topology(name, edges):
        p = folder / name
        flat = [v for e in edges for v in e]
        doc = {
            "/**": {"ros__parameters": {"topology": {"agent_ids": ids, "edges": flat, "weights": [1.0] * len(edges)}}}
        }
        p.write_text(yaml.safe_dump(doc))
        return p

    ring_file = topology("topology_ring.yaml", ring)
    chords_file = topology("topology_chords.yaml", chords)
    s["topology"] = ring_file.name
    path = folder / f"helix{n}_soak.yaml"
    path.write_text(yaml.safe_dump(s, sort_keys=False))
    return path, ring_file, chords_file


def schedule(n, horizon, period, ring, chords):
    """The fault options and the list of scheduled faults: per period an agent (2..n in turn)
    killed at 60 s + k period and started 1 s later, a topology change 90 s after the kill."""
    opts, faults = [], []
    k = 0
    while 60.0 + k * period + 100.0 < horizon:
        t = 60.0 + k * period
        a = 2 + k % (n - 1)
        opts += ["--kill", f"{a}@{t:g}", "--start", f"{a}@{t + 1:g}"]
        faults += [("kill", a, t), ("start", a, t + 1)]
        graph = chords if k % 2 == 0 else ring
        opts += ["--graph", f"{graph}@{t + 90:g}"]
        faults.append(("graph", graph.name, t + 90))
        k += 1
    return opts, faults


class Proc:
    """A process read from /proc (Linux): its pid, command line, resident memory, open files."""

    def __init__(self, pid):
        self.pid = pid

    def cmdline(self):
        return Path(f"/proc/{self.pid}/cmdline").read_bytes().decode(errors="replace").split("\0")

    def rss_mb(self):
        for line in Path(f"/proc/{self.pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
        return 0.0

    def fds(self):
        return len(os.listdir(f"/proc/{self.pid}/fd"))


def tree(pid):
    """The processes of *pid* and its descendants (those still alive), from /proc."""
    parent = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = Path(f"/proc/{d}/stat").read_text()
                parent[int(d)] = int(stat[stat.rindex(")") + 2 :].split()[1])
            except (OSError, ValueError):
                continue
    out, todo = [], [pid] if pid in parent else []
    while todo:
        p = todo.pop()
        out.append(Proc(p))
        todo += [c for c, pp in parent.items() if pp == p]
    return out


def label(p):
    """A stable name for process *p*: launcher, blf_sim, blf_agent N (restarted agents share it)."""
    try:
        cmd = p.cmdline()
    except OSError:  # gone meanwhile
        return None
    text = " ".join(cmd)
    if "blf_sim.launch" in text or "blf-launch" in text:
        return "launcher"
    if "blf_sim.sim_node" in text:
        return "blf_sim"
    if "blf_agent.agent_node" in text:
        for c in cmd:
            if c.startswith("agent_id:="):
                return f"agent {c.split('=')[1]}"
        return "agent"
    if "bag_node" in text:
        return "recorder"
    return None


def sample(pid, t0):
    """One sample of every swarm process: {label: {pid, rss_mb, fds}}."""
    out = {}
    for p in tree(pid):
        name = label(p)
        if name is None:
            continue
        try:
            out[name] = {"pid": p.pid, "rss_mb": p.rss_mb(), "fds": p.fds()}
        except OSError:  # ended between listing and reading
            continue
    return {"t": time.monotonic() - t0, "procs": out}


def last_time(csv):
    """t of the last whole row of *csv* (None before the first)."""
    try:
        with open(csv, "rb") as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            f.seek(max(0, size - 65536))
            lines = f.read().split(b"\n")
        whole = [ln for ln in lines[:-1] if ln and not ln.startswith(b"t")]
        return float(whole[-1].split(b",")[0]) if whole else None
    except (OSError, ValueError):
        return None


def disk_size(n, horizon, dt=0.01, rate=100.0):
    """Bytes of a tmpfs that holds the whole record of an *n*-agent run of *horizon* s with a
    quarter to spare (rows of 24 characters a number; ticks.csv; the small files): the filler
    then has little to write and fills it within a second or two."""
    from blf_core.record.store import AGENT_COLS, GLOBAL_COLS

    cols = len(GLOBAL_COLS) + n * len(AGENT_COLS)
    rows = horizon / dt + 1
    ticks = n * rate * horizon
    return int(1.25 * (rows * cols * 24 + ticks * 9 * 16) + 64 * 2**20)


def fill(folder):
    """Write a filler file in *folder* until its file system has no byte left (ENOSPC, and
    statvfs says 0 free); (bytes written, free bytes after, the error that stopped it)."""
    import errno

    path, n, why = folder / "filler.bin", 0, None
    with open(path, "ab", buffering=0) as f:
        for block in (1 << 20, 1 << 12, 1):
            while True:
                try:
                    w = f.write(b"\0" * block)
                except OSError as exc:
                    why = errno.errorcode.get(exc.errno, str(exc.errno))
                    break
                n += w or 0
                if not w:
                    break
    st = os.statvfs(folder)
    return n, st.f_bavail * st.f_frsize, why


def growth(series):
    """(first, last, slope per hour, value where the second half starts) of a (t, value) series;
    the slope is a least-squares fit over the second half (a process's start-up is left out)."""
    import numpy as np

    t = np.array([s[0] for s in series], float)
    v = np.array([s[1] for s in series], float)
    half = t >= t[0] + (t[-1] - t[0]) / 2
    slope = float(np.polyfit(t[half], v[half], 1)[0] * 3600) if half.sum() >= 3 else float("nan")
    return float(v[0]), float(v[-1]), slope, float(v[half][0])


def parse(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, required=True, help="folder for the report and the run (must not exist)")
    ap.add_argument("--minutes", type=float, default=30.0, help="length of the run (default 30)")
    ap.add_argument("--agents", type=int, default=6, help="N (default 6)")
    ap.add_argument("--period", type=float, default=180.0, help="s between fault rounds (default 180)")
    ap.add_argument("--sample", type=float, default=10.0, help="s between samples (default 10)")
    ap.add_argument("--no-disk-fill", action="store_true", help="let the run end at its horizon")
    a = ap.parse_args(argv)
    if not 2 <= a.minutes <= 24 * 60:
        ap.error(f"--minutes: must be in [2, 1440], got {a.minutes:g}")
    if not 4 <= a.agents <= 12:
        ap.error(f"--agents: must be in [4, 12], got {a.agents}")
    if not 110 <= a.period <= 3600:
        ap.error(f"--period: must be in [110, 3600] s, got {a.period:g}")
    if not 1 <= a.sample <= 300:
        ap.error(f"--sample: must be in [1, 300] s, got {a.sample:g}")
    if a.out.exists():
        ap.error(f"--out {a.out}: exists (give a new folder)")
    return a


def main(argv=None):
    a = parse(argv)
    a.out.mkdir(parents=True)
    horizon = a.minutes * 60.0
    scn, ring, chords = scenario(a.agents, a.out)
    opts, faults = schedule(a.agents, horizon, a.period, ring, chords)
    disk = a.out / "disk"
    disk.mkdir()
    mounted = False
    if not a.no_disk_fill and os.geteuid() == 0:
        size = disk_size(a.agents, horizon)
        subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "blfsoak", str(disk)], check=True, timeout=30)
        mounted = True
    run_dir = disk / "run"
    fill_at = horizon - 60.0 if mounted else None
    cmd = [
        sys.executable, "-m", "blf_sim.launch", str(scn), "--out", str(run_dir), "--timing", "realtime",
        "--no-mcap", "--no-report", "--set", f"horizon={horizon:g}", *opts,
    ]  # fmt: skip
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    print(f"[soak] {' '.join(cmd)}", flush=True)
    log = open(a.out / "launch.log", "w")
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    samples, filled, code = [], None, None
    deadline = t0 + horizon * 1.5 + 300
    try:
        while time.monotonic() < deadline:
            try:
                code = proc.wait(timeout=a.sample)
                break
            except subprocess.TimeoutExpired:
                pass
            samples.append(sample(proc.pid, t0))
            st = last_time(run_dir / "timeseries.csv")
            if fill_at is not None and st is not None and st >= fill_at:
                n, free, why = fill(disk)  # and again at every sample: the disk stays full
                if filled is None:
                    filled = {"sim_t": st, "wall_s": time.monotonic() - t0, "bytes": n, "free": free, "why": why}
                    print(
                        f"[soak] disk filled at t = {st:.1f} s ({n / 2**20:.0f} MiB; {free} B free, {why})", flush=True
                    )
            if len(samples) % 6 == 0:
                rss = sum(p["rss_mb"] for p in samples[-1]["procs"].values())
                print(f"[soak] {samples[-1]['t']:.0f} s wall, t = {st or 0:.0f} s, RSS {rss:.0f} MiB", flush=True)
        else:
            print("[soak] the launcher did not end in time: stopped", flush=True)
    finally:
        if proc.poll() is None:
            for sig, wait in ((signal.SIGINT, 10), (signal.SIGTERM, 5), (signal.SIGKILL, 5)):
                try:
                    os.killpg(proc.pid, sig)
                    proc.wait(timeout=wait)
                    break
                except (subprocess.TimeoutExpired, ProcessLookupError):
                    continue
        code = proc.poll() if code is None else code
        log.close()
        if mounted:
            (disk / "filler.bin").unlink(missing_ok=True)
            if run_dir.exists():
                shutil.copytree(run_dir, a.out / "run")
            subprocess.run(["umount", str(disk)], timeout=60)
        elif run_dir.exists():
            shutil.move(str(run_dir), a.out / "run")
    report = judge(a, code, samples, faults, filled, a.out / "run")
    (a.out / "soak.json").write_text(json.dumps(report | {"samples": samples}, indent=1))
    write_report(a.out, report, samples)
    print((a.out / "soak.md").read_text())
    return 0 if report["ok"] else 1


def judge(a, code, samples, faults, filled, run):
    """The checks of the soak: growth of memory and handles, faults recorded, rows complete."""
    import numpy as np

    rep = {"exit": code, "minutes": a.minutes, "agents": a.agents, "filled": filled, "checks": {}}
    m = json.loads((run / "metrics.json").read_text()) if (run / "metrics.json").exists() else {}
    rep["stop_reason"] = m.get("stop_reason")
    rep["completed"] = m.get("completed")
    procs = {}
    for s in samples:
        for name, p in s["procs"].items():
            procs.setdefault(name, []).append((s["t"], p["rss_mb"], p["fds"], p["pid"]))
    rep["processes"] = {}
    for name, rows in procs.items():
        last_pid = rows[-1][3]
        mine = [r for r in rows if r[3] == last_pid]  # one process (a restarted agent: its newest)
        r0, r1, rs, _ = growth([(r[0], r[1]) for r in mine]) if len(mine) >= 6 else (None,) * 4
        f0, f1, fs, fh = growth([(r[0], r[2]) for r in mine]) if len(mine) >= 6 else (None,) * 4
        rep["processes"][name] = {
            "samples": len(mine), "pids": sorted({r[3] for r in rows}),
            "rss_mb": [r0, r1], "rss_slope_mb_per_h": rs,
            "fds": [f0, f1], "fds_max": max(r[2] for r in mine), "fds_slope_per_h": fs, "fds_half": fh,
        }  # fmt: skip
    # memory: no process grows by more than 10 % an hour over the second half, beyond what the
    # simulator keeps by design until the end: every control tick (engine.logs.TickLog, 72 B each)
    tick_log = 72 * a.agents * 100.0 * 3600 / 2**20  # MiB/h
    rep["tick_log_mb_per_h"] = tick_log
    long_lived = {k: v for k, v in rep["processes"].items() if v["rss_slope_mb_per_h"] is not None}
    rep["checks"]["no memory growth (beyond the tick log)"] = all(
        v["rss_slope_mb_per_h"] <= 0.1 * v["rss_mb"][0] + (tick_log if k == "blf_sim" else 0.0)
        for k, v in long_lived.items()
    ) and bool(long_lived)
    # handles: none more at the end than where the second half began (start-up left out)
    rep["checks"]["no handle growth"] = all(
        v["fds"][1] <= v["fds_half"] + 2 and v["fds_slope_per_h"] <= 6 for v in long_lived.values()
    ) and bool(long_lived)
    # faults: every scheduled one that came due before the stop is in the record
    end = None
    if (run / "timeseries.csv").exists():
        t = np.loadtxt(run / "timeseries.csv", delimiter=",", skiprows=1, usecols=0, ndmin=1)
        dt = float(yaml.safe_load((run / "config.yaml").read_text()).get("dt", 0.01))
        k = np.round(t / dt).astype(int)
        rep["rows"] = {"n": int(len(t)), "t_end": float(t[-1]) if len(t) else None,
                       "gaps": int(np.sum(np.diff(k) != 1)), "starts_at_0": bool(len(k) and k[0] == 0)}  # fmt: skip
        rep["checks"]["every row from t = 0 to the stop"] = rep["rows"]["gaps"] == 0 and rep["rows"]["starts_at_0"]
        end = rep["rows"]["t_end"]
    else:
        rep["checks"]["every row from t = 0 to the stop"] = False
    mb = m.get("membership", {})
    kills = [f for f in mb.get("faults", []) if f.get("kind") == "kill"]
    starts = [f for f in mb.get("faults", []) if f.get("kind") == "start"]
    changes = mb.get("topology_changes", [])
    due = [f for f in faults if end is not None and f[2] < end - 1.0]
    rep["faults"] = {
        "scheduled_due": len(due),
        "kills_due": sum(1 for f in due if f[0] == "kill"), "kills_recorded": len(kills),
        "kills_detected": sum(1 for f in kills if f.get("detection_s") is not None),
        "starts_due": sum(1 for f in due if f[0] == "start"), "starts_recorded": len(starts),
        "joins": sum(1 for f in starts if f.get("join_s") is not None),
        "refused_joins": len(mb.get("refused_joins", [])),
        "graph_due": sum(1 for f in due if f[0] == "graph"), "graph_recorded": len(changes),
        "graph_accepted": sum(1 for c in changes if c.get("accepted")),
        "detection_s": [f.get("detection_s") for f in kills],
        "join_s": [f.get("join_s") for f in starts],
    }  # fmt: skip
    fz = rep["faults"]
    rep["checks"]["every fault detected and recorded"] = (
        fz["kills_recorded"] >= fz["kills_due"]
        and fz["kills_detected"] >= fz["kills_due"]
        and fz["starts_recorded"] >= fz["starts_due"]
        and fz["joins"] + fz["refused_joins"] >= fz["starts_due"]
        and fz["graph_recorded"] >= fz["graph_due"]
    )
    if filled is not None:
        reason = rep["stop_reason"] or ""
        rep["checks"]["the full disk stops the run naming the file"] = (
            "No space left on device" in reason and "timeseries.csv" in reason and code == 1
        )
    else:
        rep["checks"]["completed"] = bool(rep["completed"]) and code == 0
    rep["ok"] = all(rep["checks"].values())
    return rep


def write_report(out, rep, samples):
    """soak.md and soak.png in *out*."""
    lines = [f"# Soak: {rep['agents']} agents, {rep['minutes']:g} min, real time", ""]
    lines += [f"- exit {rep['exit']}; completed: {rep['completed']}; stop reason: {rep['stop_reason']}"]
    if rep.get("filled"):
        f = rep["filled"]
        lines += [
            f"- disk filled at t = {f['sim_t']:.1f} s ({f['bytes'] / 2**20:.0f} MiB of filler, "
            f"{f['free']} B free after); the run stopped at t = {rep.get('rows', {}).get('t_end')} s"
        ]
    if rep.get("rows"):
        r = rep["rows"]
        lines += [f"- rows: {r['n']}, t = 0 .. {r['t_end']}, gaps {r['gaps']}"]
    fz = rep["faults"]
    lines += [
        f"- faults due: {fz['kills_due']} kills (recorded {fz['kills_recorded']}, detected {fz['kills_detected']}, "
        f"detection {', '.join(f'{x:.2f}' for x in fz['detection_s'] if x is not None)} s), "
        f"{fz['starts_due']} restarts (recorded {fz['starts_recorded']}, joined {fz['joins']}, refused "
        f"{fz['refused_joins']}), {fz['graph_due']} topology changes (recorded {fz['graph_recorded']}, "
        f"accepted {fz['graph_accepted']})",
        "",
        f"The simulator keeps every control tick until the end by design: {rep['tick_log_mb_per_h']:.0f} MiB/h "
        "for these agents at 100 Hz (the memory check allows it).",
        "",
        "| process | samples | pids | RSS first / last MiB | RSS slope MiB/h | fds first / last / max | fds slope /h |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]

    def f(x, p=1):
        return "-" if x is None else f"{x:.{p}f}"

    for name, v in sorted(rep["processes"].items()):
        lines.append(
            f"| {name} | {v['samples']} | {len(v['pids'])} | {f(v['rss_mb'][0])} / {f(v['rss_mb'][1])} | "
            f"{f(v['rss_slope_mb_per_h'], 2)} | {f(v['fds'][0], 0)} / {f(v['fds'][1], 0)} / {v['fds_max']} | "
            f"{f(v['fds_slope_per_h'], 2)} |"
        )
    lines += ["", "| check | holds |", "| --- | --- |"]
    lines += [f"| {k} | {'yes' if v else 'NO'} |" for k, v in rep["checks"].items()]
    (out / "soak.md").write_text("\n".join(lines) + "\n")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    names = sorted({n for s in samples for n in s["procs"]})
    for n in names:
        pts = [(s["t"] / 60, s["procs"][n]["rss_mb"], s["procs"][n]["fds"]) for s in samples if n in s["procs"]]
        ax1.plot([p[0] for p in pts], [p[1] for p in pts], label=n)
        ax2.plot([p[0] for p in pts], [p[2] for p in pts], label=n)
    ax1.set_ylabel("RSS (MiB)")
    ax2.set_ylabel("open file handles")
    ax2.set_xlabel("wall time (min)")
    ax1.legend(fontsize=7, ncol=4)
    ax1.set_title(f"soak: {rep['agents']} agents, {rep['minutes']:g} min; kills, restarts, topology changes")
    fig.tight_layout()
    fig.savefig(out / "soak.png", dpi=90)


if __name__ == "__main__":
    sys.exit(main())
