"""Agents leaving and joining the ROS swarm in real time (blf-launch --timing realtime --kill/--start).

The launcher kills an agent's process (SIGKILL: it tells nobody) or starts a new one at the
simulated times the simulator tells it; the survivors find the silent neighbour gone after
timing.leave_after, agree on the members by max-consensus and go on; a restarted agent joins.
The assertions compare memberships, completion and tracking, not speeds, so that they hold on a
loaded 2-core machine."""

import json
import sys

import pytest

from proc import communicate, spawn

from helpers import ROOT, launch_cmd

HELIX4 = ROOT / "config" / "helix4_distributed.yaml"  # ring 1-2-3-4-1
S1 = ROOT / "config" / "s1_distributed.yaml"  # path 1-2-3
TUNED = ["gains.kb5=0.45", "gains.k1=1.0e-2", "gains.k3=1.0e-2", "gains.k2=5.0"]

pytestmark = pytest.mark.ros


def _launch(scenario, out, args, timeout=180, status=0):
    cmd = [
        *launch_cmd(str(scenario), str(out)),
        "--no-report",
        "--no-mcap",
        "--timing",
        "realtime",
        *args,
    ]
    for s in TUNED:
        cmd += ["--set", s]
    rc, stdout, stderr = communicate(spawn(cmd, cwd=ROOT), timeout)
    assert rc == status, stdout[-3000:] + stderr[-3000:]
    return json.loads((out / "metrics.json").read_text()), stdout


def test_a_swarm_whose_agents_are_all_killed_is_lost_with_exit_3(tmp_path):
    """Path of 3, every agent killed at t = 6 s of a 20 s run, once the formation has settled (in
    its transient, the fallback's half second without control can cross a_e3 first): the
    simulator finds no agent heard from within leave_after (0.5 s) and stops the run as lost;
    blf-launch exits 3, the record says why and keeps the rows up to the stop (the plant's time of
    the stop is at least 0.5 s after the kill, at most 1.5 s on a loaded machine: the kills land
    when the simulator says)."""
    kill = 6.0
    m, out = _launch(
        S1,
        tmp_path / "lost",
        ["--set", "horizon=20"] + [x for a in (1, 2, 3) for x in ("--kill", f"{a}@{kill:g}")],
        status=3,
    )
    assert not m["completed"] and m["stop_reason"].startswith("swarm lost: 0 of 3 agents"), m["stop_reason"]
    t = float(m["stop_reason"].split("(t = ")[1].split(" s)")[0])
    assert kill + 0.5 - 0.02 <= t <= kill + 1.5, t
    assert 0 < m["rows"] <= round(t / 0.01) + 1


@pytest.mark.slow
def test_a_killed_agent_of_a_ring_leaves_and_the_three_survivors_complete(tmp_path):
    """Ring of 4, agent 3 killed at t = 6 s: the run completes; the record holds the kill and the
    change of members to [1, 2, 4] found about leave_after (0.5 s) later; the survivors track, and
    their estimates agree with the true margins of the 3-agent swarm."""
    m, out = _launch(HELIX4, tmp_path / "kill", ["--set", "horizon=14", "--kill", "3@6"])
    assert m["completed"]
    mb = m["membership"]
    assert [f["kind"] for f in m["launcher"]["faults"]] == ["kill"]
    kill = mb["faults"][0]
    assert (kill["kind"], kill["agent"], kill["t"]) == ("kill", 3, 6.0)
    assert mb["changes"][0]["members"] == [1, 2, 4] and mb["changes"][0]["components"] == [[1, 2, 4]]
    # found after leave_after of silence, not before; at most a second later on a loaded machine
    assert 0.5 - 0.02 <= kill["plant_sees_s"] <= 1.5
    only = mb["members_only"]
    assert only["steady_state_error_m"]["3"] is None
    for a in ("1", "2", "4"):
        assert only["steady_state_error_m"][a] < 0.02, only
        for k, v in only["estimate_error"][a].items():
            assert v < 5e-3, (a, k, v)  # |estimate - true 3-agent margin|, m^2, last 5 s
    assert "killed blf_agent_3" in out


@pytest.mark.slow
def test_killing_the_middle_of_a_path_leaves_two_swarms_of_one(tmp_path):
    """Path 1-2-3, agent 2 killed at t = 6 s: the graph of the members falls apart; each end goes
    on as a swarm of its own (N = 1) and the run completes with both tracking over the last 5 s.
    The run goes on 10 s after the kill: on a loaded machine one survivor's process was seen
    held up for 0.9 s right after the kill (its control missing, the plant flying the fallback,
    0.5 m off at 8 s); tracking is judged after it had time to recover (5 mm by 14 s then)."""
    m, _ = _launch(S1, tmp_path / "mid", ["--set", "horizon=16", "--kill", "2@6"])
    assert m["completed"]
    ch = m["membership"]["changes"]
    assert ch[-1]["members"] == [1, 3] and ch[-1]["components"] == [[1], [3]]
    only = m["membership"]["members_only"]
    for a in ("1", "3"):
        assert only["steady_state_error_m"][a] < 0.05, only


@pytest.mark.slow
def test_a_join_outside_the_formation_barrier_is_refused_and_the_swarm_goes_on(tmp_path):
    """Agent 3 killed at t = 5 s and started again at t = 6.5 s: the killed quadcopter flew on
    under the plant's fallback (level, hover thrust) and drifted from the formation until the new
    process runs (about 2 s later, 4 s on a loaded machine); it would join outside the horizontal
    barriers (the formation barrier ke3 = 0.4 m after 2 s of drift, the tracking barrier kb3 too
    after 4 s; the vertical ones later), so its agent is refused with the reason, and the three
    others complete. The run goes on 17.5 s after the start: DDS discovery of a new participant
    in a running swarm has taken long on a loaded host (a CI run's new process logged its topics
    1.9 s after the start and had no state 3.6 s later; another had no /clock for the 7.5 s
    left of a 16 s horizon)."""
    m, _ = _launch(HELIX4, tmp_path / "refused", ["--set", "horizon=24", "--kill", "3@5", "--start", "3@6.5"])
    assert m["completed"]
    ref = m["membership"]["refused_joins"]
    assert ref and ref[0]["agent"] == 3 and "join refused" in ref[0]["reason"], ref
    assert any(f"({b})" in ref[0]["reason"] for b in ("a_e3", "a_b3", "a_e1", "a_b1")), ref
    assert m["membership"]["changes"][-1]["members"] == [1, 2, 4]


def _topology(path, timeout=30):
    """blf-topology FILE against the running simulator of this test's domain: (exit code, output)."""
    rc, out, err = communicate(
        spawn([sys.executable, "-m", "blf_sim.topology_tool", str(path), "--timeout", "20"], cwd=ROOT), timeout
    )
    return rc, out + err


@pytest.mark.slow
def test_topology_changes_at_run_time_scheduled_and_by_parameter_are_judged_and_recorded(tmp_path):
    """Ring of 4: the chord 1-3 scheduled at 3 s (--graph) is accepted and every agent takes it
    0.5 s later; while the run goes, the simulator's topology_file parameter (blf-topology) is
    set to a disconnected graph, refused with the reason (exit 1, nothing changes), then back to
    the ring, accepted as version 2; the run completes with every agent on the ring."""
    from proc import wait_for_line, wait_until

    chord, split = ROOT / "config" / "topology_ring4_chord.yaml", ROOT / "config" / "topology_ring4_split.yaml"
    ring = ROOT / "config" / "topology_ring4.yaml"
    out = tmp_path / "topo"
    cmd = [
        *launch_cmd(str(HELIX4), str(out)),
        "--no-report",
        "--no-mcap",
        "--timing",
        "realtime",
        "--set",
        "horizon=16",
        "--graph",
        f"{chord}@3",
    ]
    for s in TUNED:
        cmd += ["--set", s]
    proc = spawn(cmd, cwd=ROOT)
    try:
        lines = wait_for_line(proc, "progress: step", 120, stream="stdout")

        def sim_time():
            ts = [float(ln.split("t = ")[1].split()[0]) for ln in list(lines) if "progress: step" in ln]
            return max(ts, default=0.0)

        assert wait_until(lambda: sim_time() >= 4.5 or proc.poll() is not None, 60), lines
        rc, text = _topology(split)
        assert rc == 1 and "refused" in text and "not connected" in text and "[1, 2], [3, 4]" in text, text
        rc, text = _topology(ring)
        assert rc == 0 and "accepted" in text, text
        rc, stdout, stderr = communicate(proc, 120)
    finally:
        if proc.poll() is None:
            from proc import stop

            stop(proc)
    assert rc == 0, "".join(lines)[-3000:] + stderr[-3000:]
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"]
    tc = m["membership"]["topology_changes"]
    assert [(c["source"], c["accepted"], c.get("version")) for c in tc] == [
        (str(chord), True, 1),
        (str(split), False, None),
        (str(ring), True, 2),
    ], tc
    assert tc[0]["t"] == 3.0 and tc[0]["effective_t"] == 3.5 and tc[1]["t"] >= 4.5
    neighbours = {1: [2, 4], 2: [1, 3], 3: [2, 4], 4: [1, 3]}
    for a, evs in m["membership"]["agents"].items():
        took = [(e["version"], e["t"]) for e in evs if e["event"] == "topology"]
        assert [v for v, _ in took] == [1, 2], (a, evs)
        assert 3.5 <= took[0][1] < 3.5 + 0.3 and took[1][1] >= tc[2]["effective_t"]
        assert [e["neighbours"] for e in evs if e["event"] == "topology"][-1] == neighbours[int(a)]
        assert not [e for e in evs if e["event"] in ("left", "marked out")], (a, evs)  # an edge removed is no departure
    assert m["published"]["/blf/sim/topology"] == 2
    assert m["published"]["/swarm/topology"] == 3  # the typed twin: the refusal too


SLOW_HELIX = [
    "trajectory.path.x.sines=[[4.0, 0.0125, 0.0]]",
    "trajectory.path.y.sines=[[4.0, 0.0125, 1.5707963267948966]]",
    "trajectory.path.z.rate=-0.01",
    "initial.X2=[-0.005, -0.005, -0.005, -0.005]",
    "initial.X4=[0.19, 0, 0.19, 0, 0.19, 0, 0.19, 0]",
]
"""helix4 forty times slower (0.05 m/s): the killed quad hovers under the fallback for as long as
its new process takes to start (measured 2.3 s, 5.4 s on a loaded host) and drifts from its slot
with the formation's speed. Offline (docs/PERFORMANCE.md), this speed lets a restart at 6 s join
as late as 16 s and still be inside every barrier at its first control, and the swarm be within
0.02 m again 4 s after a join at up to 15 s; at 0.2 m/s a join after 10.9 s is refused (a_b5)."""


@pytest.mark.slow
def test_a_killed_agent_restarted_rejoins_and_the_run_completes(tmp_path):
    """Slow helix4, agent 3 killed at 5 s and started again at 6 s: it is found gone, its new process
    (incarnation 1) joins as epoch 3 once it runs and has heard its neighbours (measured 2.8 s after
    the start: the process start-up; 4.8 s with two busy-looping processes beside), every agent ends
    on the 4-agent view, and after the join's transient (the filters restart at 0: errors up to
    0.03 m a second after the loaded join) every agent tracks again at the end (measured 1e-4 m at
    18 s, 4e-4 m loaded)."""
    sets = ["--set", "horizon=18", "--kill", "3@5", "--start", "3@6"]
    for s in SLOW_HELIX:
        sets += ["--set", s]
    m, out = _launch(HELIX4, tmp_path / "restart", sets)
    assert m["completed"]
    mb = m["membership"]
    assert mb["refused_joins"] == []
    kill, start = mb["faults"]
    assert kill["kind"] == "kill" and 0.5 - 0.02 <= kill["detection_s"] <= 1.5
    assert start["kind"] == "start" and start["join_s"] > 0
    assert [c["epochs"] for c in mb["changes"]] == [[1, 1, 2, 1], [1, 1, 3, 1]]
    assert [e["epoch"] for e in mb["agents"]["3"] if e["event"] == "joined"] == [3]
    for a in ("1", "2", "3", "4"):
        assert [e["members"] for e in mb["agents"][a] if e["event"] == "view"][-1] == [1, 2, 3, 4]
    import numpy as np

    d = np.genfromtxt(tmp_path / "restart" / "timeseries.csv", delimiter=",", names=True)
    for a in (1, 2, 3, 4):
        e = np.sqrt(sum((d[f"{v}_{a}"][-1] - d[f"{v}d_{a}"][-1]) ** 2 for v in "xyz"))
        assert e < 0.02, (a, e)
    assert "started blf_agent_3_1_start" in out


ROBUST = ROOT / "config" / "s1_distributed_robust.yaml"


def _paused(out, who, pause_s, until=None):
    """A 14 s real-time run of the robust scenario 1 whose processes named by *who* (a part of their
    command line; '' for all) are paused with SIGSTOP for *pause_s* s once the run is 4 s in, then
    go on (SIGCONT): a stalled process, or a whole machine stopped (a suspended VM); with *until*
    (a log file name and a line in it), paused until that line is there, and *pause_s* s more
    (at most 30 s: a loaded host's simulated time may run slower than the wall clock). Returns
    the launcher's exit code, its output and the metrics."""
    import os
    import signal
    import time

    from proc import swarm_processes, wait_until

    cmd = [*launch_cmd(str(ROBUST), str(out)), "--no-report", "--no-mcap", "--timing", "realtime"]
    cmd += ["--set", "horizon=14", "--agents-per-process", "1"]  # a process per agent: one of them is paused
    p = spawn(cmd, cwd=ROOT)
    log = out / "logs" / "blf_sim.log"

    def simulated():
        lines = [ln for ln in (log.read_text().splitlines() if log.exists() else []) if "progress: step" in ln]
        return int(lines[-1].split("progress: step ")[1].split("/")[0]) if lines else 0

    try:
        assert wait_until(lambda: simulated() >= 400, 90), "the run never got 4 s in"
        pids = []
        for pid in swarm_processes(out):
            try:
                with open(f"/proc/{pid}/cmdline", "rb") as f:
                    if who in f.read().replace(b"\0", b" ").decode(errors="replace"):
                        pids.append(pid)
            except OSError:
                pass
        assert pids, who
        for pid in pids:
            os.kill(pid, signal.SIGSTOP)
        if until is not None:
            seen = out / "logs" / until[0]
            assert wait_until(lambda: until[1] in seen.read_text(), 30), f"{until[1]!r} never in {until[0]}"
        time.sleep(pause_s)
    finally:
        for pid in swarm_processes(out):
            try:
                os.kill(pid, signal.SIGCONT)
            except ProcessLookupError:
                pass
    rc, stdout, stderr = communicate(p, 150)
    return rc, stdout + stderr, json.loads((out / "metrics.json").read_text())


@pytest.mark.slow
def test_a_swarm_paused_as_a_whole_for_3_s_flies_on(tmp_path):
    """Every process of the run stopped for 3 s at once (a machine suspended): the simulator finds
    itself 3 s behind the wall clock and resumes its simulated time where it stopped (a stall, the
    3 s given up as slip) instead of integrating them on held controls, so no agent finds another
    silent for leave_after: nobody leaves, the run completes (exit 0) with the slip in its
    achieved real-time factor (measured 0.80 against 1 asked)."""
    rc, out, m = _paused(tmp_path / "r", "", 3.0)
    assert rc == 0 and m["completed"], out[-3000:]
    t = m["timing"]
    assert t["stalls"] >= 1 and t["slip_s"] >= 2.5 and t["rtf_achieved"] < 0.95, t
    assert "membership" not in m, m["membership"]  # (written when somebody left, joined or stalled)


@pytest.mark.slow
def test_an_agent_paused_past_leave_after_is_gone_and_takes_nobody_else_for_gone(tmp_path):
    """Agent 3 (an end of the path 1-2-3) stopped until agent 2 has found it gone (after
    leave_after of silence), and 0.3 s more: the swarm of 1-2 goes on. Agent 3's first tick after the pause sees its
    neighbours silent for 1 s, but that was its own stall: it records it (`stalled`, how long),
    takes nobody for gone, forgets the rows and state from before it and rejoins from fresh ones,
    or is refused (it drifted under the fallback: measured refused, (N/2) r_ae3 0.036 >= ke3^2
    0.0196), and the run completes, exit 0. (Before, it marked agent 2 out, whose rejoin and its
    own control from 1 s old rows crossed a_e3 30 ms later; and the launcher stopped the run on
    its exit 1.)"""
    left = ("blf_agent_2.log", "membership: left at t = ")
    rc, out, m = _paused(tmp_path / "r", "__ns:=/agent_3", 0.3, until=left)
    assert rc == 0 and m["completed"], out[-3000:]
    ev = m["membership"]["agents"]
    stalls = [e for e in ev["3"] if e["event"] == "stalled"]  # (queued clock messages may split it)
    assert [e for e in stalls if e["since_s"] > 0.5 and e["rejoins"]], stalls  # (late ticks may follow)
    assert [e["agent"] for e in ev["2"] if e["event"] == "left"] == [3]
    for a in ("1", "2"):
        assert not [e for e in ev[a] if e["event"] == "marked out"], ev[a]
    assert not [e for e in ev["3"] if e["event"] == "left"], ev["3"]
    refused = [r["agent"] for r in m["membership"]["refused_joins"]]
    joined = [e for e in ev["3"] if e["event"] == "joined"]
    assert refused == [3] or (len(joined) == 1 and not refused), (refused, joined)
