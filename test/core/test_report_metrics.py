"""Metrics against hand-computed series; figures and report of a short run; comparison methods."""

import json

import numpy as np
import pytest

from blf_core.record import metrics as M

from helpers import ROOT

CFG = ROOT / "config"


def test_rmse_steady_state_and_settling_time_by_hand():
    t = np.arange(0.0, 10.01, 1.0)  # 11 samples, 0..10 s
    e = np.stack([np.exp(-t), np.full_like(t, 0.2), np.where(t < 4, 1.0, 0.01)], axis=1)
    np.testing.assert_allclose(M.rmse(e)[1], 0.2)
    np.testing.assert_allclose(M.rmse(e)[2], np.sqrt((4 * 1.0 + 7 * 0.01**2) / 11))
    # last 3 s: samples at 7, 8, 9, 10
    np.testing.assert_allclose(M.steady_state_error(t, e, 3.0), [np.mean(np.exp(-t[7:])), 0.2, 0.01])
    st = M.settling_time(t, e, 0.05)
    assert st[0] == 3.0  # exp(-3) = 0.0498 < 0.05, exp(-2) = 0.135
    assert np.isnan(st[1])  # never below 0.05
    assert st[2] == 4.0
    assert M.settling_time(t, np.zeros((11, 1)), 0.05)[0] == 0.0


def test_control_statistics_effort_and_distance_by_hand():
    t = np.linspace(0.0, 2.0, 201)
    u = np.stack([np.full_like(t, 3.0), np.sin(np.pi * t)], axis=1)
    st = M.signal_stats(t, u, window=0.5)
    np.testing.assert_allclose(st["peak"], [3.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(st["rms"], [3.0, np.sqrt(100 / 201)], rtol=1e-12)  # sum of sin^2 over the grid = 100
    np.testing.assert_allclose(st["steady"][0], 3.0)
    np.testing.assert_allclose(M.control_effort(t, u), [18.0, 1.0], rtol=1e-4)  # int 9 dt, int sin^2 dt over 2 s
    pos = np.zeros((3, 3, 3))
    pos[:, 1, 0] = [5.0, 4.0, 3.0]
    pos[:, 2, 1] = [2.0, 1.0, 2.0]
    d, pair = M.min_pair_distance(pos)
    assert d == pytest.approx(1.0) and pair == (0, 2)


def test_settling_and_violation_counts_at_their_thresholds():
    """docs/RUN_RECORD.md: settling = the error stays *below* the tolerance (a sample equal to it
    is not settled); barrier_violations counts samples where a margin is <= 0 (0 counts)."""
    t = np.arange(0.0, 5.0, 1.0)
    e = np.array([[0.5], [0.05], [0.01], [0.05], [0.0]])  # equals the tolerance at t = 1 and 3
    assert M.settling_time(t, e, 0.05)[0] == 4.0
    assert M.settling_time(t, e, np.nextafter(0.05, 1.0))[0] == 1.0
    cols = ["t", "ab1", "ae1", "ab3", "ae3"] + [
        f"{c}_7" for c in ("x", "y", "z", "xd", "yd", "zd", "ab5", "u1", "tau_phi", "tau_theta", "tau_psi", "saturated")
    ]
    rows = np.zeros((5, len(cols)))
    rows[:, 0] = t
    rows[:, 1:5] = 1.0
    rows[:, cols.index("ab5_7")] = 1.0
    rows[2, cols.index("ae1")] = 0.0  # exactly on the barrier: a violation
    rows[[1, 3], cols.index("ab3")] = [-1e-300, 0.0]
    rows[:, cols.index("x_7")] = e[:, 0]  # position error = e
    rows[4, cols.index("saturated_7")] = 1.0
    m = M.summarize_table(cols, rows, [7], "centralized", 0.05, 2.0)
    assert m["barrier_violations"] == {"ab1": 0, "ae1": 1, "ab3": 2, "ae3": 0, "ab5": 0}
    assert m["min_barrier_margin"]["ae1"] == 0.0 and m["min_barrier_margin"]["ab3"] == -1e-300
    assert m["settling_time_s"] == {"max": 4.0, "per_agent": {"7": 4.0}, "tolerance_m": 0.05}
    assert m["steady_state_error_m"]["per_agent"]["7"] == pytest.approx(np.mean([0.05, 0.0, 0.01]))  # t >= 2
    assert m["saturated_steps"] == 1


@pytest.fixture(scope="module")
def short_records(tmp_path_factory):
    from blf_core.scenario.config import load_scenario
    from blf_core.engine import run
    from blf_core.tools.report import make_report

    base = tmp_path_factory.mktemp("rep")
    out = {}
    for name in ("s1_centralized", "s1_distributed"):
        d = base / name
        run(load_scenario(CFG / f"{name}.yaml", ["horizon=3"]), d, progress=False)
        out[name] = (d, make_report(d))
    return out


@pytest.mark.parametrize("name,count", [("s1_centralized", 8), ("s1_distributed", 9)])
def test_short_run_produces_every_figure_and_a_report(short_records, name, count):
    from blf_core.tools.report import FIGURES

    d, made = short_records[name]
    assert len(made) == count
    expect = [f for f in FIGURES if count == 9 or f != "consensus_estimates"]
    assert made == expect
    for f in made:
        png = d / "figures" / f"{f}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    md = (d / "report.md").read_text()
    assert md.startswith(f"# Run report: {name}")
    for f in made:
        assert f"![{f}](figures/{f}.png)" in md
    m = json.loads((d / "metrics.json").read_text())
    assert "| position RMSE [m] |" in md and f"{m['rmse_position_m']['mean']:.4g}" in md
    for key in ("controls", "torque_norm_N_m", "min_inter_agent_distance_m", "barrier_violations"):
        assert key in m
    assert set(m["controls"]) == {"u1", "tau_phi", "tau_theta", "tau_psi"}
    expect_keys = {"ab1", "ae1", "ab3", "ae3", "ab5"}
    if name.endswith("distributed"):
        expect_keys |= {"ab1_est", "ae1_est", "ab3_est", "ae3_est"}
    assert set(m["barrier_violations"]) == expect_keys, m["barrier_violations"]  # not vacuous
    assert all(v == 0 for v in m["barrier_violations"].values())


def test_report_of_a_missing_record_is_a_clear_error(tmp_path):
    from blf_core.tools.report import main

    assert main([str(tmp_path)]) == 2


@pytest.mark.parametrize("mode", ["backstepping", "finite_time"])
def test_comparison_methods_track_scenario_1(tmp_path, mode):
    from blf_core.scenario.config import load_scenario
    from blf_core.engine import run

    m = run(load_scenario(CFG / "s1_centralized.yaml", ["horizon=15"], mode), tmp_path, progress=False)
    assert m["completed"] and m["mode"] == mode
    assert m["settling_time_s"]["max"] is not None and m["settling_time_s"]["max"] < 10
    assert m["steady_state_error_m"]["mean"] < 0.01


def test_finite_time_followers_solve_the_formation_error_dynamics():
    """a_F = 1 a_L + (L_F + B)^-1 v makes (L_F + B)(a_F - 1 a_L) = v: check the algebra on the path graph."""
    from blf_core.control.baselines import FiniteTimeController
    from blf_core.scenario.config import load_scenario

    scn = load_scenario(CFG / "s1_centralized.yaml", [], "finite_time")
    c = FiniteTimeController(scn.graph, scn.gains, scn.params, scn.trajectory, scn.dt)
    # followers 2, 3: agent 2 links to the leader and to 3, agent 3 only to 2
    np.testing.assert_array_equal(c.H, [[2.0, -1.0], [-1.0, 1.0]])
    assert np.all(np.linalg.eigvalsh(c.H) > 0)
