"""The studies' verdicts read the column that decides them. Each test holds a run that stopped
for a reason other than a barrier (a fault, a lost swarm) with every margin positive: a verdict
drawn from the margins or the crossings alone would count it as held, the right one does not."""

import math

from blf_core.scenario.config import apply_overrides, load_scenario, read_yaml
from blf_core.studies import robustness as rb
from blf_core.studies import sweep, tune

from helpers import ROOT

S1 = ROOT / "config" / "s1_distributed_robust.yaml"
LOST = ["timing.mode=async", "timing.faults=kill 1@0.05,kill 2@0.05,kill 3@0.05", "horizon=2"]


def _row(d, seed, completed, stop, crossed_t=math.nan):
    r = {
        "delay_ms": d,
        "loss_pct": 0.0,
        "seed": seed,
        "completed": completed,
        "stop": stop,
        "barrier": "a_b5" if stop == "barrier" else "",
        "barrier_kind": "true" if stop == "barrier" else "",
        "crossed_t_s": crossed_t,
        "rmse_m": 0.01,
        "settling_s": 3.0,
        "steady_state_m": 1e-4,
        "sent": 100,
        "lost": 0,
    }
    r.update({f"min_{k}": 0.5 for k in rb.MARGINS})
    return r


def test_the_robustness_map_fails_a_delay_whose_run_stopped_without_crossing():
    """At 10 ms one run stopped on a fault (no crossing): that delay did not hold, so the largest
    delay held is 0 ms and 10 ms is the first failing one, though no barrier was crossed there."""
    rows = [
        _row(0.0, 0, True, "completed"),
        _row(0.0, 1, True, "completed"),
        _row(10.0, 0, True, "completed"),
        _row(10.0, 1, False, "fault"),
        _row(20.0, 0, False, "barrier", 1.2),
        _row(20.0, 1, False, "barrier", 0.8),
    ]
    table = rb.aggregate(rows, [0.0, 10.0, 20.0], [0.0])
    at10 = table[1]
    assert (at10["runs"], at10["completed"], at10["crossed"], at10["faults"]) == (2, 1, 0, 1)
    assert table[2]["crossed"] == 2 and table[2]["first_crossing_t_s"] == 0.8
    (x,) = rb.largest_delays(table, [0.0, 10.0, 20.0], [0.0], 2)
    assert x["largest_delay_ms"] == 0.0 and x["first_failing_delay_ms"] == 10.0
    assert not x["every_tested_delay_held"]


def test_a_lost_swarm_with_positive_margins_is_no_success_of_the_sweep():
    base = apply_overrides(read_yaml(S1, "scenario"), LOST)
    scn = load_scenario(S1, LOST)
    row = sweep.run_sample(base, str(S1.parent), scn.mode, {"sample": 0, "n": 3}, 1e9)
    assert row["stop_reason"].startswith("swarm lost"), row["stop_reason"]
    assert row["min_margin_fraction"] > 0  # no barrier crossed: the margins alone would say held
    assert row["outcome"] == "failure" and row["completed"] is False


def test_a_trial_whose_run_stopped_without_crossing_is_infeasible(tmp_path):
    from blf_core.engine import run

    scn = load_scenario(S1, LOST)
    m = run(scn, tmp_path / "r", progress=False, log=lambda s: None)
    assert not m["completed"] and m["stop_reason"].startswith("swarm lost")
    obj, cons, met = tune.score(scn, m, 0.05, 1e9)
    assert met["min_margin_fraction"] > 0.05  # the safety constraint alone would hold
    assert cons["safety"] < 0 and cons["completed"] == 1.0  # the completed one does not
    robust, more = tune.robust_score([(obj, cons, met)], 0.05)
    assert robust >= 1.0 and more["robust_completed"] == 0
    assert more["robust_stop_reason"].startswith("swarm lost")
