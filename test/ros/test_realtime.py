"""The ROS swarm in real time (blf-launch --timing realtime): the plant on its own timer, every
agent on its own clock. A real-time run is one draw of the offline asynchronous engine under
the timing the run measured (tick lateness, delivery delays): its tracking and its barrier
verdicts agree with that engine's over several seeds. (With ideal timing that engine is the
lockstep bit for bit: test/core/test_async.py.)

The assertions hold on a loaded 2-core machine: they compare tracking and barrier verdicts,
not speeds (speeds are blf-bench's)."""

import json

import numpy as np
import pytest

from blf_core.engine.logs import TICK_COLS
from blf_core.scenario.config import load_scenario
from blf_core.engine import run
from proc import communicate, spawn, stop

from helpers import ROOT, delayed, launch_cmd, measured_timing, position_rmse, read_table

S1 = ROOT / "config" / "s1_distributed_robust.yaml"
"""The main job's scenario in the robust form (the default): the machinery of real time is what
these tests check, and the paper form's fragility under timing noise (the opening transient
near a_b5) is the robustness studies' subject (docs/PERFORMANCE.md); on a heavily loaded host a
paper-form run crossed a_b5 at 13 s at the grid point below."""
PAPER = ROOT / "config" / "s1_distributed.yaml"
TUNED = ["gains.kb5=0.45", "gains.k1=1.0e-2", "gains.k3=1.0e-2", "gains.k2=5.0"]
"""The tuned paper form, for the faster clock: its slower attitude gains (k5 3.7 against the
robust config's 20) ride out the doubled tick jitter that a loaded host gives at rtf 2 (the
robust config crossed a_b5 at 0.7 s there, beside two busy loops)."""

pytestmark = pytest.mark.ros
AT_REFERENCE = [  # scenario 1's helix (eq. 50) and formation at t = 0: no initial error
    "initial.X1=[0.5, 1.0, 0.0]",
    "initial.X2=[-0.1, -0.1, -0.1]",
    "initial.X3=[0.0, 4.0, 0.0, 4.0, 0.0, 4.0]",
    "initial.X4=[2.0, 0.0, 2.0, 0.0, 2.0, 0.0]",
    "initial.x5=[0.0, 0.0, 0.1]",
]


SLOW_AT_REFERENCE = [
    "trajectory={path: {x: {sines: [[4.0, 0.05, 0.0]]}, y: {sines: [[4.0, 0.05, 1.5707963267948966]]}, "
    "z: {rate: -0.01}}, offsets: [[0, 0, 0.5], [0, 0, 1.0], [0, 0, 0]], yaw: 0.1}",
    "initial.X1=[0.5, 1.0, 0.0]",
    "initial.X2=[-0.01, -0.01, -0.01]",
    "initial.X3=[0.0, 4.0, 0.0, 4.0, 0.0, 4.0]",
    "initial.X4=[0.2, 0.0, 0.2, 0.0, 0.2, 0.0]",
    "initial.x5=[0.0, 0.0, 0.1]",
]
"""Eq. (50) ten times slower (0.2 m/s), the swarm on it at t = 0."""


def _launch(out, sets, timeout, scenario=S1):
    args = [
        *launch_cmd(str(scenario), str(out)),
        "--no-report",
        "--no-mcap",
        "--timing",
        "realtime",
    ]
    for s in sets:
        args += ["--set", s]
    rc, stdout, stderr = communicate(spawn(args, cwd=ROOT), timeout)
    assert rc == 0, stdout[-3000:] + stderr[-3000:]
    return json.loads((out / "metrics.json").read_text()), stdout


def _offline(tmp, sets, name):
    scn = load_scenario(S1, sets)
    return run(scn, tmp / name, progress=False, log=lambda s: None)


SEEDS = 6


def _offline_seeds(tmp, sets, name):
    """The offline asynchronous engine over SEEDS seeds (its links' and clocks' draws): the
    metrics of each run, and the mean RMSE a real-time run is compared with (one real-time
    run is one draw of the same distribution, so it is compared with the distribution's mean,
    not with one other draw)."""
    runs = [_offline(tmp, sets + [f"timing.seed={k}"], f"{name}{k}") for k in range(SEEDS)]
    return runs, float(np.mean([position_rmse(r) for r in runs]))


@pytest.fixture(scope="module")
def realtime_30s(tmp_path_factory):
    out = tmp_path_factory.mktemp("realtime") / "run"
    m, stdout = _launch(out, ["horizon=30"], 200)
    return m, out, stdout


@pytest.mark.timeout(300)
def test_real_time_without_faults_completes_on_its_own_clocks(realtime_30s):
    """The run completes on the agents' own clocks and reports its timing. How it tracks is
    compared with the offline engine under the timing it measured (the next test), not with the
    lockstep: a loaded host's tick lateness and delivery delays are part of a real-time run (on a
    loaded CI host the RMSE was 14 % above the lockstep's, and within 10 % of the offline
    asynchronous engine's under the measured timing)."""
    m, out, stdout = realtime_30s
    assert m["completed"], m["stop_reason"]
    t = m["timing"]
    assert t["mode"] == "realtime" and t["rtf_asked"] == 1.0
    assert "timing: realtime" in stdout and "lockstep:" not in stdout
    for a, s in t["agents"].items():
        assert s["ticks"] > 0.5 * 30 * 100, (a, s["ticks"])  # at least half the asked rate, in sim time
        assert s["fallback_s"] < 0.5, (a, s["fallback_s"])  # only until the first neighbour rows
        assert s["latency_ms"]["p50"] >= s["delivery_ms"]["p50"] >= 0.0
    ticks = read_table(out, "ticks.csv")
    assert ticks.shape[1] == len(TICK_COLS)
    assert set(ticks[:, 0].astype(int)) == {1, 2, 3}
    assert np.all(ticks[:, 4] >= 0.0)  # no state is used before its time


@pytest.mark.timeout(300)
def test_offline_async_with_the_measured_delays_agrees_with_the_real_time_run(realtime_30s, tmp_path):
    m, out, _ = realtime_30s
    sets = ["horizon=30", "timing.mode=async"] + measured_timing(out)
    runs, mean = _offline_seeds(tmp_path, sets, "async")
    assert abs(mean - position_rmse(m)) <= 0.10 * mean, (mean, position_rmse(m), sets)
    # the same barrier verdicts: every run completes, every true margin stays above 0
    for off in runs:
        assert off["completed"] == m["completed"]
        for k in ("ab1", "ae1", "ab3", "ae3", "ab5"):
            assert (off["min_barrier_margin"][k] > 0) == (m["min_barrier_margin"][k] > 0)


@pytest.mark.timeout(200)
@pytest.mark.slow
def test_best_effort_links_and_a_faster_clock(tmp_path):
    """Best-effort consensus (depth 1, what Wi-Fi swarms use) at twice real time: the run
    completes, and every agent keeps ticking on the simulated time.

    The swarm starts on a reference ten times slower than eq. (50) (SLOW_AT_REFERENCE): at
    twice real time a loaded host's tick jitter doubles in simulated time, and beside another
    real-time test suite the agents fell to 29-34 Hz of simulated time, under which the paper
    form crossed a_b5 at 0.4 s on the helix's own speed (its desired tilt near the barrier,
    moving fast: docs/PERFORMANCE.md, robustness with tick jitter). What this test checks is the
    transport and the clock, not the control law under starvation."""
    sets = TUNED + SLOW_AT_REFERENCE + ["horizon=10", "timing.qos=best_effort", "timing.rtf=2"]
    m, _ = _launch(tmp_path / "be", sets, 150, PAPER)
    t = m["timing"]
    assert m["completed"] and t["qos"] == "best_effort" and t["rtf_asked"] == 2.0
    assert t["rtf_achieved"] > 1.0
    for a, s in t["agents"].items():
        assert s["ticks"] > 0.5 * 10 * 100, (a, s["ticks"])


RELAY_DELAY, RELAY_LOSS = 0.005, 0.1
STALE_OK = 0.01
"""The largest fraction of an agent's ticks with a stale neighbour row that the relay test takes as
its grid point flown (module test_a_delayed_lossy_link_...)."""
"""The grid point the relayed run flies (s, fraction). Offline, in the robust form (seeds 0-5,
transport 1.5 ms on each link), 5 ms with 10 % loss holds every barrier with tick jitter up to
8 ms; 10 ms with 10 % crosses a_b5 in 1 of 6 seeds at 8 ms of jitter, and 20 ms with 30 % in
every seed already at 2 ms (the x5d jumps of late rows, amplified in Adot6: docs/PERFORMANCE.md)"""


def _relayed_realtime(tmp, sets):
    """One real-time run of scenario 1 whose consensus goes through the relay, RELAY_DELAY late
    and RELAY_LOSS lost (Bernoulli, seed 3): the simulator's exit code, the end of its log, its
    metrics (also of a run that stopped)."""
    from test_reliability import params_file, relayed_swarm

    pfile, scn = params_file(tmp, S1.name, 10.0, sets)
    code, sim_log = relayed_swarm(
        tmp, pfile, scn, RELAY_DELAY, "-p", f"loss_model:=bernoulli:{RELAY_LOSS}", "-p", "seed:=3", timeout=200
    )
    return code, sim_log.read_text()[-2000:], json.loads((tmp / "run" / "metrics.json").read_text())


@pytest.mark.timeout(600)
@pytest.mark.slow
def test_a_delayed_lossy_link_on_the_ros_swarm_matches_its_offline_grid_point(tmp_path):
    """A point of the robustness map confirmed on the ROS real-time swarm: every consensus
    message through the fault-injecting relay, 5 ms late and 10 % lost (Bernoulli, per
    sender: RELAY_DELAY, RELAY_LOSS); offline, the same delay (plus the transport measured in
    the run, which the relay adds to) and loss per link, with the run's measured timing noise.
    The real-time verdict is the one most offline seeds give; RMSE within 10 % of theirs.
    (Points near the map's edge, 20 ms and 30 %, cross a barrier in some seeds of either
    engine: docs/PERFORMANCE.md.)

    The run must have flown that point: with 10 % independent loss a neighbour's row is older
    than timing.stale_after (0.1 s: nine losses in a row) with probability 1e-9, so a stale
    tick means the loaded host held the relay or an agent up, a burst the point does not
    model (offline, bursts of that length cross a_b5: docs/PERFORMANCE.md). A run with more
    than STALE_OK of one agent's ticks stale (also one that stopped after such a tick) is
    repeated once; two in a row fail the test. Below it (beside another suite on 2 cores, 0.1-0.4 %
    of the ticks: a hold-up of a few ticks) the offline links carry the measured delivery's
    tail (its quantiles, helpers.measured_timing) after the relay's delay."""
    sets = ["horizon=20", "timing.mode=realtime"]
    for attempt in (1, 2):
        tmp = tmp_path / f"attempt{attempt}"
        tmp.mkdir()
        code, log, m = _relayed_realtime(tmp, sets)
        stale = {a: s["stale_fraction"] for a, s in m["timing"]["agents"].items()}
        if max(stale.values()) <= STALE_OK:
            assert code == 0, log
            break
        print(f"attempt {attempt}: stale ticks {stale} ({m['stop_reason']}): not the grid point")
    else:
        pytest.fail(f"two runs with stale neighbour rows (a held-up relay or agent): {stale}")
    transport = measured_timing(tmp / "run")
    sets = [
        "horizon=20",
        "timing.mode=async",
        f"timing.loss=bernoulli:{RELAY_LOSS}",
        delayed(transport[1], RELAY_DELAY),  # the relay's delay after the measured transport
    ] + [s for s in transport if "timing.delay=" not in s]
    runs, _ = _offline_seeds(tmp_path, sets, "offline")
    assert m["completed"], m["stop_reason"]
    # the real-time run is one draw: its verdict is the one most offline draws give (under a
    # loaded host's measured timing one seed in six crossed a_b5 at 2 s in a CI run)
    held = [off for off in runs if off["completed"]]
    assert len(held) > len(runs) / 2, [off["stop_reason"] for off in runs]
    mean = float(np.mean([position_rmse(off) for off in held]))
    assert abs(mean - position_rmse(m)) <= 0.10 * mean, (mean, position_rmse(m))
    ages = [s["neighbour_age_ms"]["p50"] for s in m["timing"]["agents"].values()]
    assert min(ages) >= 1e3 * RELAY_DELAY  # the relay's delay is in every row used


GRAPH = """
import json, sys, time
import rclpy
rclpy.init()
node = rclpy.create_node("blf_graph_probe")
names = lambda t: sorted(i.node_name for i in node.get_subscriptions_info_by_topic(t))
end = time.monotonic() + 60
while time.monotonic() < end and len([n for n in names("/swarm/status") if n.startswith("blf_agent")]) < 3:
    rclpy.spin_once(node, timeout_sec=0.1)
print(json.dumps({"clock": names("/clock"), "status": names("/swarm/status")}), flush=True)
node.destroy_node()
rclpy.try_shutdown()
"""


@pytest.mark.timeout(300)
def test_agents_tick_on_their_own_clocks_and_follow_a_stalled_simulator(tmp_path):
    """No agent reads /clock; each reads the epoch of /swarm/status. The simulator stopped for
    1.5 s (SIGSTOP) slips its simulated time and announces the new epoch: the agents' time
    stood still with it (the hold on the newest state) and follows it after. An agent ticks at
    its own clock phase after its period's state: the age of the state each tick used is that
    phase, the same before the stall and after it. An agent left on the old epoch (1.5 s ahead)
    would be held on every state and tick the moment each arrives: its state ages would all
    shrink to the delivery time (the simulator stamps such a tick at its arrival)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from proc import wait_until

    out = tmp_path / "run"
    args = [*launch_cmd(str(S1), str(out)), "--no-report", "--no-mcap", "--timing", "realtime", "--set", "horizon=12"]
    swarm = spawn(args, cwd=ROOT)
    log = out / "logs" / "blf_sim.log"
    try:
        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        probe = subprocess.run([sys.executable, "-c", GRAPH], capture_output=True, text=True, timeout=90, env=env)
        graph = json.loads(probe.stdout.strip().splitlines()[-1])
        started = wait_until(lambda: log.exists() and "every agent connected; starting" in log.read_text(), 120)
        assert started, "the run never started"
        r = subprocess.run(["pgrep", "-f", f"blf_sim.sim_node.*{out}"], capture_output=True, text=True)
        sim = int(r.stdout.split()[0])
        time.sleep(4.0)  # 4 s into the run
        os.kill(sim, signal.SIGSTOP)
        time.sleep(1.5)
        os.kill(sim, signal.SIGCONT)
        rc, stdout, stderr = communicate(swarm, 200)
    finally:
        stop(swarm)
    assert rc == 0, stdout[-3000:] + stderr[-3000:]
    assert not any(n.startswith("blf_agent") for n in graph["clock"]), graph
    assert {"blf_agent_1", "blf_agent_2", "blf_agent_3"} <= set(graph["status"]), graph
    m = json.loads((out / "metrics.json").read_text())
    t = m["timing"]
    assert m["completed"] and t["stalls"] >= 1 and t["slip_s"] > 1.0, t
    ticks = read_table(out, "ticks.csv")
    agent, tt = ticks[:, TICK_COLS.index("agent")], ticks[:, TICK_COLS.index("t")]
    age = ticks[:, TICK_COLS.index("state_age")]
    assert np.all(age >= 0.0)
    before = {a: np.median(age[(agent == a) & (tt > 1.0) & (tt < 3.5)]) for a in (1, 2, 3)}
    after = {a: np.median(age[(agent == a) & (tt > tt.max() - 3.0)]) for a in (1, 2, 3)}
    latest = max(before, key=before.get)  # the agent whose phase is furthest after its state
    assert before[latest] > 0.005, before  # (seed 0: it can tell the two apart)
    assert abs(after[latest] - before[latest]) < 0.002, (before, after)
