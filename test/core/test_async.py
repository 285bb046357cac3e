"""The asynchronous protocol offline (blf-run --timing async, blf_core.protocol.asynchronous): its
degenerate case is the lockstep bit for bit; its clocks, links, fallback and the law's
handling of unequal steps behave as documented."""

import json
import subprocess
import sys

import numpy as np
import pytest

from blf_core.protocol import asynchronous as an
from blf_core import kernels as kn
from blf_core.scenario.config import load_scenario
from blf_core.control.distributed import Agent
from blf_core.engine import run
from blf_core.engine.logs import TICK_COLS
from blf_core.errors import ConfigError
from blf_core.model.dynamics import Plant
from blf_core.scenario.timing import Timing, parse

from helpers import ROOT, read_table, position_rmse

S1 = ROOT / "config" / "s1_distributed.yaml"
S2 = ROOT / "config" / "s2_distributed.yaml"
# gains that converge in ~10 s and keep every barrier with room (the file's own barely start inside)
TUNED = ["gains.kb5=0.45", "gains.k1=1.0e-2", "gains.k3=1.0e-2", "gains.k2=5.0"]
DEGENERATE = ["timing.mode=async", "timing.phase=zero", "timing.physics_step={dt}"]


def _run(path, tmp, sets, name="run"):
    scn = load_scenario(path, sets)
    out = tmp / name
    m = run(scn, out, progress=False, log=lambda s: None)
    return m, out


@pytest.mark.parametrize(
    "path, sets",
    [
        (S1, ["horizon=10"]),
        (ROOT / "config" / "helix4_distributed.yaml", ["horizon=5"]),
        (S2, ["horizon=5"]),
        # the robust form with its command filter, advanced over the agent's elapsed h1 (1.5 s: it
        # crosses a_e3 at 1.57 s); without the row blend, an asynchronous ingredient that smooths
        # the hold's one-period prediction error even when every row is fresh (test_row_age.py)
        (
            ROOT / "config" / "s1_distributed_robust.yaml",
            ["horizon=1.5", "control.attitude_filter=true", "control.row_blend=false"],
        ),
    ],
)
def test_no_delays_equal_clocks_and_a_physics_step_of_dt_is_the_lockstep_bit_for_bit(tmp_path, path, sets):
    scn = load_scenario(path, sets)
    lock, dl = _run(path, tmp_path, sets, "lockstep")
    deg = [s.format(dt=scn.dt) for s in DEGENERATE]
    asy, da = _run(path, tmp_path, sets + deg, "async")
    assert lock["completed"] and asy["completed"]
    assert (dl / "timeseries.csv").read_bytes() == (da / "timeseries.csv").read_bytes()
    # and the asynchronous record says what it was: one control per agent per step, none late
    t = asy["timing"]
    assert t["mode"] == "async" and t["consensus"]["lost"] == 0
    for a in t["agents"].values():
        assert a["ticks"] == scn.steps + 1 and a["fallback_steps"] == 0 and a["skipped_ticks"] == 0
        assert a["jitter_ms"]["p99"] == 0.0 and a["latency_ms"]["p99"] == 0.0


def test_a_seed_fixes_the_run_and_another_seed_changes_it(tmp_path):
    sets = TUNED + [
        "horizon=5",
        "timing.mode=async",
        "timing.delay=uniform:0,0.03",
        "timing.loss=ge:0.1,0.3",
        "timing.jitter=0.001",
        "timing.skew_ppm=300",
    ]
    _, a = _run(S1, tmp_path, sets + ["timing.seed=4"], "a")
    _, b = _run(S1, tmp_path, sets + ["timing.seed=4"], "b")
    _, c = _run(S1, tmp_path, sets + ["timing.seed=5"], "c")
    assert (a / "timeseries.csv").read_bytes() == (b / "timeseries.csv").read_bytes()
    assert (a / "ticks.csv").read_bytes() == (b / "ticks.csv").read_bytes()
    assert (a / "timeseries.csv").read_bytes() != (c / "timeseries.csv").read_bytes()


def test_agents_on_their_own_clocks_without_faults_track_like_the_lockstep(tmp_path):
    """Random phases, a 1 ms physics step, no delays: the RMSE over 30 s within 5 % of the lockstep's."""
    lock, _ = _run(S1, tmp_path, TUNED + ["horizon=30"], "lockstep")
    asy, _ = _run(S1, tmp_path, TUNED + ["horizon=30", "timing.mode=async"], "async")
    assert asy["completed"] and lock["completed"]
    assert abs(position_rmse(asy) - position_rmse(lock)) <= 0.05 * position_rmse(lock)
    phases = [a["clock_phase_ms"] for a in asy["timing"]["agents"].values()]
    assert len(set(phases)) == len(phases) and all(0 <= p < 10 for p in phases)


def test_timing_faults_in_the_millisecond_range_keep_every_barrier(tmp_path):
    """Jitter, skew and varying state and control delays of a few ms (what one host's DDS shows)
    leave the tracking as it is: the first-order hold of the neighbours' errors and the
    differences over the samples' times (docs/DERIVATIONS.md, "Elapsed time")."""
    lock, _ = _run(S1, tmp_path, TUNED + ["horizon=30"], "lockstep")
    m, _ = _run(
        S1,
        tmp_path,
        TUNED
        + [
            "horizon=30",
            "timing.mode=async",
            "timing.jitter=0.002",
            "timing.skew_ppm=500",
            "timing.state_delay=uniform:0,0.005",
            "timing.control_delay=uniform:0,0.003",
            "timing.delay=uniform:0,0.005",
        ],
        "f",
    )
    assert m["completed"], m["stop_reason"]
    assert abs(position_rmse(m) - position_rmse(lock)) <= 0.05 * position_rmse(lock)


def test_the_consensus_links_lose_what_the_loss_model_says(tmp_path):
    m, _ = _run(S1, tmp_path, TUNED + ["horizon=10", "timing.mode=async", "timing.loss=bernoulli:0.3"])
    c = m["timing"]["consensus"]
    p, n = 0.3, c["sent"]
    assert n >= 4 * 1000  # 4 directed links at 100 Hz for 10 s
    assert abs(c["lost"] / n - p) <= 5 * np.sqrt(p * (1 - p) / n)


def test_a_lost_row_does_not_arrive_its_neighbour_holds_the_older_one(tmp_path):
    """The effect, not the counter: an end agent of the path (one neighbour) with ideal clocks
    sees its neighbour's row at a fixed age delta when it arrives, and delta + k periods after k
    losses in a row; so the ticks at the smallest age are those whose last row arrived, a
    fraction 1 - p of them, whatever the `lost` count says. At p = 1 no row ever arrives: no
    agent gets the rows it needs for a control and the run stops, its swarm lost."""
    p = 0.3
    m, out = _run(S1, tmp_path, TUNED + ["horizon=3", "timing.mode=async", f"timing.loss=bernoulli:{p}"])
    assert m["completed"], m["stop_reason"]
    ticks = read_table(out, "ticks.csv")
    period = 0.01
    for end in (1, 3):
        age = ticks[ticks[:, 0] == end, 6]
        k = (age - age.min()) / period  # consecutive losses before each tick
        assert np.allclose(k, np.round(k), atol=1e-6), (end, np.unique(np.round(k, 3)))
        fresh, n = np.mean(np.round(k) == 0), len(k)
        assert n >= 290 and abs(fresh - (1 - p)) <= 5 * np.sqrt(p * (1 - p) / n), (end, fresh)
        assert np.round(k).max() >= 2  # runs of losses do happen at 30 %
    m1, _ = _run(S1, tmp_path, TUNED + ["horizon=1", "timing.mode=async", "timing.loss=bernoulli:1"], "all")
    c = m1["timing"]["consensus"]
    assert c["lost"] == c["sent"] > 0
    assert not m1["completed"] and m1["stop_reason"].startswith("swarm lost: 0 of 3"), m1["stop_reason"]


def test_a_fixed_delay_shows_in_the_neighbour_ages(tmp_path):
    m, out = _run(S1, tmp_path, TUNED + ["horizon=5", "timing.mode=async", "timing.delay=fixed:0.05"])
    assert m["completed"], m["stop_reason"]
    for a, s in m["timing"]["agents"].items():
        # a row is at least the link's 50 ms old, and at most that plus the sender's period and state age
        assert 50.0 <= s["neighbour_age_ms"]["p50"] <= 50.0 + 2 * 10.0 + 1e-6, (a, s["neighbour_age_ms"])
    ticks = read_table(out, "ticks.csv")
    assert ticks.shape[1] == len(TICK_COLS) and np.all(ticks[:, 7] >= 0.05 - 1e-12)


def test_a_control_link_slower_than_the_timeout_gets_the_fallback(tmp_path):
    """Every control arrives 0.15 s after its tick, past the 0.1 s timeout: the plant flies the
    fallback all along (hover thrust, levelling torques) and counts it."""
    m, out = _run(S1, tmp_path, TUNED + ["horizon=0.5", "timing.mode=async", "timing.control_delay=fixed:0.15"])
    steps = int(round(0.5 / 0.001))  # every physics step integrated (none after the last row)
    for s in m["timing"]["agents"].values():
        assert s["fallback_steps"] == steps and s["fallback_s"] == pytest.approx(0.5)
    scn = load_scenario(S1, TUNED)
    data = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
    pa = Plant(scn.x0, scn.params).pa
    for i, a in enumerate(scn.graph.agent_ids):
        x0 = scn.x0[i]
        np.testing.assert_allclose(data[f"u1_{a}"][0], an.fallback_control(x0, pa, i)[0], rtol=1e-12)
        assert data[f"u1_{a}"][0] == pytest.approx(scn.params[i].mass * 9.81 / (np.cos(x0[6]) * np.cos(x0[7])))


def test_an_unequal_step_backward_difference_is_exact_for_a_parabola_and_the_equal_one_is_unchanged():
    f = lambda t: np.array([2.0 * t * t - t + 3.0, -t * t, 0.5 * t])  # noqa: E731
    df = lambda t: np.array([4.0 * t - 1.0, -2.0 * t, 0.5])  # noqa: E731
    t, h1, h2 = 0.7, 0.009, 0.013
    out = np.empty(3)
    kn.backward_difference(f(t), f(t - h1), f(t - h1 - h2), 2.0, h1, h2, out)
    np.testing.assert_allclose(out, df(t), rtol=1e-9, atol=1e-9)
    h = 0.01
    kn.backward_difference(f(t), f(t - h), f(t - 2 * h), 2.0, h, h, out)
    assert list(out) == list((3.0 * f(t) - 4.0 * f(t - h) + f(t - 2 * h)) / (2.0 * h))


def _agent(sets=()):
    scn = load_scenario(S1, TUNED + list(sets))
    a = Agent(2, scn.graph, scn.gains, scn.params[1], scn.trajectory, scn.dt)
    return scn, an.AsyncAgent(a, 10_000_000, 100_000_000, an.TimeBase(scn.dt, 10_000_000))


def _rows(scn, t):
    """Messages of agents 1 and 3 as their own Agents publish them from the initial state."""
    out = {}
    for aid in (1, 3):
        i = scn.graph.index(aid)
        o = Agent(aid, scn.graph, scn.gains, scn.params[i], scn.trajectory, scn.dt)
        out[aid] = o.publish_row(0, scn.x0[i]).copy()
    return out


def test_neighbour_errors_are_carried_to_the_own_sample_time():
    scn, aa = _agent()
    rows = _rows(scn, 0.0)
    aa.offer_state(7_000_000, scn.x0[1])
    aa.offer_neighbour(1, 7_000_000, rows[1])  # sampled when the own state was
    aa.offer_neighbour(3, 0, rows[3])  # 7 ms before it
    aa.publish(9_000_000)
    assert aa.control(9_000_000) is not None
    nb = aa.agent.nb
    np.testing.assert_array_equal(nb[0, kn.M_E1 :], rows[1][kn.M_E1 :])
    d = 0.007
    assert nb[1, kn.M_E1] == rows[3][kn.M_E1] + d * rows[3][kn.M_E1D]
    assert list(nb[1, kn.M_E3 : kn.M_E3 + 2]) == list(
        rows[3][kn.M_E3 : kn.M_E3 + 2] + d * rows[3][kn.M_E3D : kn.M_E3D + 2]
    )
    np.testing.assert_array_equal(nb[1, kn.M_E1D : kn.M_E1D + 1], rows[3][kn.M_E1D : kn.M_E1D + 1])
    np.testing.assert_array_equal(nb[1, kn.M_QAB1 :], rows[3][kn.M_QAB1 :])


def test_the_filters_step_by_the_elapsed_sample_time_and_a_repeated_state_makes_no_control():
    scn, aa = _agent()
    rows = _rows(scn, 0.0)
    filt = [kn.S_QAB1, kn.S_QAE1, kn.S_QAB3, kn.S_QAE3] + list(range(kn.S_QA2, kn.s_rows(scn.n)))
    aa.offer_state(0, scn.x0[1])
    for j in (1, 3):
        aa.offer_neighbour(j, 0, rows[j])
    S0 = aa.agent.S[filt].copy()
    aa.publish(1_000_000)
    assert aa.control(1_000_000) is not None
    R0 = aa.agent.R[filt].copy()
    np.testing.assert_allclose(aa.agent.S[filt], S0 + 0.01 * R0, rtol=1e-12, atol=1e-15)  # predicted: 1 period
    aa.publish(11_000_000)
    assert aa.control(11_000_000) is None and aa.same_state == 1  # no newer state
    aa.offer_state(13_000_000, scn.x0[1])  # the next sample came 13 ms after the first
    aa.publish(21_000_000)
    assert aa.control(21_000_000) is not None
    R1 = aa.agent.R[filt]
    np.testing.assert_allclose(aa.agent.S[filt], S0 + 0.013 * R0 + 0.01 * R1, rtol=1e-12, atol=1e-15)
    assert aa.agent.P[kn.P_H1] == 0.013 and aa.agent.P[kn.P_H2] == 0.01


def test_a_timer_fires_late_never_early_and_skew_changes_its_rate():
    t = Timing(mode="async", jitter=0.002, skew_ppm=0.0, phase="random")
    s = an.Schedule(10_000_000, t, 1)
    for _ in range(2000):
        due, fire = s.next()
        assert 0 <= fire - due <= 5_000_000
    fast = an.Schedule(10_000_000, Timing(mode="async", skew_ppm=50_000, phase="zero"), 3)
    assert fast.skew != 0.0 and abs(fast.skew) <= 0.05
    k = 10_000
    assert fast.nominal(k) == round(k * 10_000_000 / (1 + fast.skew))


@pytest.mark.parametrize(
    "d, where",
    [
        ({"mode": "async", "physics_step": 0.003}, "timing.physics_step"),
        ({"mode": "async", "delay": "gauss:1"}, "delay 'gauss:1'"),
        ({"mode": "async", "loss": "bernoulli:1.5"}, "loss 'bernoulli:1.5'"),
        ({"mode": "sometimes"}, "timing.mode"),
        ({"mode": "async", "phsics_step": 0.001}, "unknown key(s) ['phsics_step']"),
        ({"mode": "async", "jitter": 0.5}, "timing.jitter"),
        ({"mode": "async", "seed": -1}, "timing.seed"),
        ({"mode": "async", "control_rate": 0.0}, "timing.control_rate"),
        ({"mode": "async", "qos": "fast"}, "timing.qos"),
    ],
)
def test_bad_timing_is_refused_naming_the_key(d, where):
    with pytest.raises(ConfigError) as e:
        parse(d, 0.01)
    assert where in str(e.value)


@pytest.mark.parametrize(
    "args, needle",
    [
        (
            ["--timing", "async", "--set", "timing.physics_step=0.003"],
            "timing.physics_step: 0.003 s does not divide dt = 0.01 s",
        ),
        (["--set", "timing.mode=realtime"], "'realtime' is the ROS swarm's mode"),
        (["--timing", "async", "--mode", "centralized"], "mode 'centralized' runs only in the lockstep"),
    ],
)
def test_the_cli_refuses_bad_timing_in_one_line(tmp_path, args, needle):
    argv = [str(S1), "--out", str(tmp_path / "x"), *args]
    p = subprocess.run(
        [sys.executable, "-c", f"import sys; from blf_core.tools.cli import run_main; sys.exit(run_main({argv!r}))"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 2, p.stderr
    assert needle in p.stderr and "Traceback" not in p.stderr
    assert p.stderr.count("\n") == 1


def test_async_metrics_are_plain_json_with_percentiles(tmp_path):
    _, out = _run(S1, tmp_path, TUNED + ["horizon=2", "timing.mode=async", "timing.jitter=0.001"])
    m = json.loads((out / "metrics.json").read_text())
    for s in m["timing"]["agents"].values():
        for key in ("jitter_ms", "latency_ms", "neighbour_age_ms"):
            assert s[key]["p50"] <= s[key]["p99"]
        assert s["lateness_ms"]["p99"] <= 5.0
    assert m["timing"]["settings"]["jitter"] == 0.001


def test_the_tick_log_keeps_every_tick_in_order_across_its_blocks(monkeypatch):
    """TickLog in float64 blocks: 2.5 blocks of ticks come back as the rows added, in order,
    None as NaN, and the summary counts them per agent (an independent list of tuples as the
    expectation)."""
    from blf_core.engine.logs import TICK_COLS, TickLog
    from blf_core.model.graph import from_dict

    monkeypatch.setattr(TickLog, "BLOCK", 4)
    g = from_dict({"agent_ids": [1, 2], "edges": [1, 2], "weights": [1.0]})
    log, want = TickLog(g), []
    assert len(log) == 0 and log.table().shape == (0, len(TICK_COLS))
    for k in range(10):
        a, stats = (
            1 + k % 2,
            {"h": 0.01, "state_age": k * 1e-3, "nbr_age_max": 0.02, "nbr_age_mean": 0.01, "stale": k % 3},
        )
        lat = None if k == 7 else 0.004
        log.add(a, k * 0.005, 1e-4, stats, lat)
        want.append((a, k * 0.005, 0.01, 1e-4, k * 1e-3, np.nan if lat is None else lat, 0.02, 0.01, k % 3))
    assert len(log) == 10 and len(log.blocks) == 3
    np.testing.assert_array_equal(log.table(), np.array(want, dtype=float))
    s = log.summary(0.05, 100.0)
    assert s["1"]["ticks"] == 5 and s["2"]["ticks"] == 5


def test_a_held_control_is_applied_up_to_its_timeout_and_the_fallback_one_ns_after():
    """HeldControls: a control made at tick s is applied while t - s <= control_timeout
    (t = s + timeout itself included), and from one nanosecond later the fallback of
    fallback_control is, counted in fallback_steps (count=False does not count it)."""
    from blf_core.model.dynamics import ParamArrays

    scn = load_scenario(S1, ["timing.mode=async"])
    pa = ParamArrays(scn.params)
    held = an.HeldControls(scn.graph.agent_ids, pa, timeout_ns=100_000)
    x = np.array(scn.x0, dtype=float)
    u = np.array([[14.0, 0.1, 0.2, 0.3]] * scn.n)
    for i, a in enumerate(scn.graph.agent_ids):
        assert held.offer(a, 1_000_000, u[i])
    np.testing.assert_array_equal(held.controls(1_100_000, x), u)
    assert held.fallback_steps.tolist() == [0] * scn.n
    out = held.controls(1_100_001, x).copy()
    for i in range(scn.n):
        np.testing.assert_array_equal(out[i], an.fallback_control(x[i], pa, i))
    assert held.fallback_steps.tolist() == [1] * scn.n
    held.controls(1_100_001, x, count=False)
    assert held.fallback_steps.tolist() == [1] * scn.n
