"""The simulator node and the offline engine run one per-step sequence
(blf_core.protocol.stepping.StepSequence): under --force a run that starts outside a barrier
stops at the same step, with the same reason and the same rows, in both."""

import json

import pytest

from proc import communicate, spawn

from helpers import ROOT, launch_cmd

pytestmark = [pytest.mark.ros]


@pytest.mark.timeout(240)
@pytest.mark.parametrize(
    "scenario, sets",
    [
        ("s1_printed_distributed.yaml", []),  # the true a_e1 < 0 at t = 0
        ("s1_distributed.yaml", ["gains.kb3=0.5"]),  # the true a_b3 < 0 at t = 0
    ],
)
def test_forced_infeasible_start_stops_at_the_same_step_in_ros_and_offline(tmp_path, scenario, sets):
    from blf_core.scenario.config import load_scenario
    from blf_core.engine import run

    cfg = ROOT / "config" / scenario
    args = [a for s in ["horizon=1", *sets] for a in ("--set", s)]
    ros = tmp_path / "ros"
    p = spawn(
        [
            *launch_cmd(cfg, ros, *args, "--force"),
            "--step-timeout",
            "5",
            "--no-mcap",
            "--no-report",
        ],
        cwd=ROOT,
    )
    rc, out, err = communicate(p, 180)
    assert rc == 1, out + err
    offline = run(
        load_scenario(cfg, ["horizon=1", *sets]), tmp_path / "offline", progress=False, force=True, log=lambda s: None
    )
    m = json.loads((ros / "metrics.json").read_text())
    assert offline["completed"] is False and m["completed"] is False
    assert "(true)" in offline["stop_reason"] and "step 0" in offline["stop_reason"]
    assert m["stop_reason"] == offline["stop_reason"]
    assert m["rows"] == offline["rows"] == 0
    assert (ros / "timeseries.csv").read_text() == (tmp_path / "offline" / "timeseries.csv").read_text()
