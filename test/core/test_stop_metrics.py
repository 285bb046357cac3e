"""A run's metrics count the crossing that stopped it (record.metrics.count_crossing): the table
ends before the crossing's row, so the stop reason is the only witness of it."""

import csv
import json
import math

import numpy as np
import pytest
import yaml

from blf_core.record import metrics as M

from helpers import ROOT

S1 = ROOT / "config" / "s1_distributed_robust.yaml"


def test_stop_reasons_are_parsed():
    b5 = M.parse_stop("agent 3: barrier margin a_b5 = -0.01 <= 0 at step 19 (t = 0.25 s)")
    assert b5 == {
        "stop": "barrier",
        "barrier": "a_b5",
        "barrier_kind": "true",
        "barrier_who": "agent 3",
        "crossed_t_s": 0.25,
        "crossed_step": 19,
        "crossed_value": -0.01,
    }
    e3 = M.parse_stop("swarm: barrier margin a_e3 (true) = -0.00230931 <= 0 at step 129 (t = 1.29 s)")
    assert (e3["barrier"], e3["barrier_kind"], e3["barrier_who"]) == ("a_e3", "true", "swarm")
    est = M.parse_stop("agent 2: barrier margin a_e1 (distributed estimate) = -8e-4 <= 0 at step 248 (t = 2.59413 s)")
    assert (est["barrier"], est["barrier_kind"], est["crossed_t_s"]) == ("a_e1", "estimate", 2.59413)
    assert M.margin_key("a_e1", "estimate") == "ae1_est" and M.margin_key("a_b5", "true") == "ab5"
    assert M.parse_stop(None) == {"stop": "completed"}
    assert M.parse_stop("agent 1: thrust u1 = -1 N <= 0 at step 3 (t = 0.03 s): B4 is singular")["stop"] == "fault"
    assert M.parse_stop("interrupted (Ctrl-C or SIGTERM) at step 12")["stop"] == "interrupted"


def _metrics():
    return {
        "barrier_violations": {"ab1": 0, "ae1": 0, "ab3": 0, "ae3": 0, "ab5": 2, "ae1_est": 0},
        "min_barrier_margin": {"ab1": 0.5, "ae1": 0.5, "ab3": 0.5, "ae3": 0.5, "ab5": -0.5, "ae1_est": 0.2},
    }


@pytest.mark.parametrize(
    "reason,key,who,count,least",
    [
        ("agent 3: barrier margin a_b5 = -0.01 <= 0 at step 19 (t = 0.19 s)", "ab5", "agent 3", 3, -0.5),
        ("swarm: barrier margin a_e3 (true) = -0.0023 <= 0 at step 129 (t = 1.29 s)", "ae3", "swarm", 1, -0.0023),
        (
            "agent 2: barrier margin a_e1 (distributed estimate) = 0 <= 0 at step 248 (t = 2.48 s)",
            "ae1_est",
            "agent 2",
            1,
            0.0,
        ),
        ("centralized: barrier margin a_b1 = -1e-05 <= 0 at step 7 (t = 0.07 s)", "ab1", "centralized", 1, -1e-05),
    ],
)
def test_the_crossing_is_counted_in_the_margin_it_names(reason, key, who, count, least):
    m = M.count_crossing(_metrics(), reason)
    assert m["barrier_violations"][key] == count
    assert m["min_barrier_margin"][key] == least  # a crossing above an earlier minimum leaves it
    others = {k: v for k, v in m["barrier_violations"].items() if k != key}
    assert others == {k: v for k, v in _metrics()["barrier_violations"].items() if k != key}
    step = int(reason.split("at step ")[1].split()[0])
    assert m["crossing"]["margin"] == key and m["crossing"]["who"] == who and m["crossing"]["step"] == step
    assert m["crossing"]["value"] == float(reason.split(" = ")[1].split()[0])
    json.dumps(m, allow_nan=False)


@pytest.mark.parametrize(
    "reason",
    [
        None,
        "interrupted (Ctrl-C or SIGTERM) at step 12",
        "agent 1: thrust u1 = -1 N <= 0 at step 3 (t = 0.03 s): B4 is singular",
        "the writer of this record (pid 12) stopped at step 40 before the run ended",
    ],
)
def test_a_stop_that_is_no_crossing_changes_nothing(reason):
    m = M.count_crossing(_metrics(), reason)
    assert m == _metrics()


def test_a_nan_margin_is_counted_and_written_as_null():
    m = M.count_crossing(_metrics(), "agent 1: barrier margin a_b5 = nan <= 0 at step 4 (t = 0.04 s)")
    assert m["barrier_violations"]["ab5"] == 3 and m["min_barrier_margin"]["ab5"] is None
    assert m["crossing"]["value"] is None
    json.dumps(m, allow_nan=False)


def test_a_run_stopped_by_a_b5_counts_it_once_in_metrics_json(tmp_path):
    """A sample at 85 % of the tightest barrier without the initial shift crosses a_b5 within a
    second; its metrics.json says so in barrier_violations and min_barrier_margin, where the
    table (read back from timeseries.csv) has no sample at or below zero."""
    from blf_core.engine import run
    from blf_core.scenario.config import Scenario
    from blf_core.studies.sweep import draw_sample

    raw = yaml.safe_load(S1.read_text())
    raw["horizon"] = 2.0
    raw.setdefault("control", {})["initial_shift"] = False
    base = Scenario(raw, base_dir=str(S1.parent))
    r, _ = draw_sample(raw, base, 0, 11, [12, 12], [0.85, 0.85], 0.2, [])
    m = run(Scenario(r, base_dir=str(S1.parent)), tmp_path / "run", progress=False, log=lambda s: None)
    assert not m["completed"] and "a_b5" in m["stop_reason"], m["stop_reason"]
    with open(tmp_path / "run" / "timeseries.csv") as f:
        rows = list(csv.DictReader(f))
    ab5 = np.array([[float(v) for k, v in row.items() if k.startswith("ab5_")] for row in rows])
    assert ab5.min() > 0  # the crossing is not in the table
    on_disk = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert on_disk["barrier_violations"]["ab5"] == 1
    assert on_disk["min_barrier_margin"]["ab5"] <= 0
    value = float(m["stop_reason"].split(" = ")[1].split()[0])
    assert math.isclose(on_disk["min_barrier_margin"]["ab5"], value, rel_tol=1e-5)
    assert on_disk["crossing"]["who"] == m["stop_reason"].split(":")[0]
    assert on_disk["crossing"]["step"] == len(rows)  # rows 0..k-1 kept, the crossing at step k
