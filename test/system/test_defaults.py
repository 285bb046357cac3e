"""The documented defaults, pinned: each expected value below is the one the docs state
(docs/RUN_RECORD.md, docs/DERIVATIONS.md, README), written out here, not read from the code.
A default that drifts from its documentation fails here."""

import numpy as np
import pytest
import yaml

from blf_core.scenario import config as cfg
from blf_core.params import QuadParams

from helpers import ROOT

CFG = ROOT / "config"


def scenario_without(name, *drop, mode=None):
    raw = yaml.safe_load((CFG / name).read_text())
    for key in drop:
        section, _, field = key.partition(".")
        if field:
            raw[section].pop(field, None)
        else:
            raw.pop(section, None)
    return cfg.Scenario(raw, base_dir=CFG, source=str(CFG / name), mode=mode)


def test_metric_defaults_are_the_documented_ones():
    # RUN_RECORD.md: metrics.settling_tolerance 0.05 m, metrics.steady_window 5 s
    scn = scenario_without("s1_centralized.yaml", "metrics")
    assert scn.metrics == {"settling_tolerance": 0.05, "steady_window": 5.0}


def test_run_record_uses_the_default_and_the_configured_metric_parameters(tmp_path):
    from blf_core.engine import run

    raw = yaml.safe_load((CFG / "s1_centralized.yaml").read_text())
    raw.pop("metrics", None)
    raw["horizon"] = 0.5
    m = run(cfg.Scenario(raw, base_dir=CFG, source="s1"), tmp_path / "a", progress=False)
    assert m["settling_time_s"]["tolerance_m"] == 0.05
    assert m["steady_state_error_m"]["window_s"] == 5.0
    raw["metrics"] = {"settling_tolerance": 0.5, "steady_window": 0.1}
    m = run(cfg.Scenario(raw, base_dir=CFG, source="s1"), tmp_path / "b", progress=False)
    assert m["settling_time_s"]["tolerance_m"] == 0.5 and m["steady_state_error_m"]["window_s"] == 0.1
    # the metrics are computed with them: recompute from the record by hand
    data = np.genfromtxt(tmp_path / "b" / "timeseries.csv", delimiter=",", names=True)
    t = data["t"]
    for a in ("1", "2", "3"):
        e = np.sqrt(sum((data[f"{c}_{a}"] - data[f"{c}d_{a}"]) ** 2 for c in "xyz"))
        assert m["steady_state_error_m"]["per_agent"][a] == pytest.approx(np.mean(e[t >= t[-1] - 0.1]), rel=1e-12)
        above = np.flatnonzero(e >= 0.5)
        expect = t[0] if above.size == 0 else (t[above[-1] + 1] if above[-1] < len(t) - 1 else None)
        got = m["settling_time_s"]["per_agent"][a]
        assert (got is None and expect is None) or got == pytest.approx(expect, abs=1e-12)


def test_gain_and_physical_defaults_are_the_documented_ones():
    # DERIVATIONS.md: gains.max_tilt default 0.5 rad; lift 2.98e-6 N s^2, drag 1.14e-7 N m s^2
    scn = scenario_without("s1_centralized.yaml", "gains.max_tilt", "params")
    assert scn.gains.max_tilt == 0.5
    p = QuadParams()
    assert (p.lift_coefficient, p.drag_coefficient) == (2.98e-6, 1.14e-7)
    assert all(q == p for q in scn.params) and len(scn.params) == 3
    # config docstring: the mode defaults to distributed
    assert scenario_without("s1_centralized.yaml", "mode").mode == "distributed"


@pytest.mark.parametrize(
    "name,dt,gains",
    [
        # DERIVATIONS.md, "Simulation setup": the paper's Section VI gains with the listed departures,
        # dt = 5 ms centralized, 10 ms distributed
        (
            "s1_centralized.yaml",
            0.005,
            dict(kb1=1.0, ke1=0.7, kb3=1.12, ke3=0.14, kb5=0.17, k1=1, k2=1, k3=1, k4=1, k5=1, k6=1),
        ),
        (
            "s2_centralized.yaml",
            0.005,
            dict(kb1=1.0, ke1=0.7, kb3=1.12, ke3=0.3, kb5=0.17, k1=1, k2=1, k3=1, k4=1, k5=1, k6=1),
        ),
        (
            "s1_distributed.yaml",
            0.01,
            dict(kb1=10.0, ke1=1.0, kb3=12.0, ke3=0.14, kb5=0.17, k1=1e-5, k2=10.0, k3=2.2e-5, k4=1, k5=10, k6=10),
        ),
        (
            "s2_distributed.yaml",
            0.01,
            dict(kb1=10.0, ke1=1.0, kb3=12.0, ke3=0.4, kb5=0.17, k1=1e-5, k2=10.0, k3=2.2e-5, k4=1, k5=10, k6=10),
        ),
        (
            "s1_printed_centralized.yaml",
            None,
            dict(kb1=1.0, ke1=0.43, kb3=1.12, ke3=0.14, kb5=0.17, k1=1, k2=1, k3=1, k4=1, k5=1, k6=1),
        ),
        (
            "s1_printed_distributed.yaml",
            None,
            dict(kb1=10.0, ke1=0.42, kb3=12.0, ke3=0.14, kb5=0.17, k1=1e-5, k2=50.0, k3=2.2e-5, k4=1, k5=10, k6=10),
        ),
    ],
)
def test_shipped_scenarios_carry_the_documented_gains_and_steps(name, dt, gains):
    scn = cfg.load_scenario(CFG / name)
    for k, v in gains.items():
        assert getattr(scn.gains, k) == v, (name, k)
    if dt is not None:
        assert scn.dt == dt


def test_scenario1_initial_conditions_are_the_papers():
    # Section VI-A (READING-NOTES): x5(0) = [0, 0, 0.08], x6(0) = 0, the path graph of Fig. 4
    for name in ("s1_centralized.yaml", "s1_distributed.yaml"):
        scn = cfg.load_scenario(CFG / name)
        np.testing.assert_array_equal(scn.x0[:, 6:9], np.tile([0.0, 0.0, 0.08], (3, 1)))
        np.testing.assert_array_equal(scn.x0[:, 9:12], 0.0)
        np.testing.assert_array_equal(scn.graph.laplacian, [[1, -1, 0], [-1, 2, -1], [0, -1, 1]])


def test_launcher_defaults_are_the_documented_ones():
    # README: --step-timeout 10 s; launch.py docstring / --help: --grace 3 s, startup 60 s
    from blf_sim.launch import parse_args

    a = parse_args(["scenario.yaml"])
    assert (a.step_timeout, a.grace, a.startup_timeout) == (10.0, 3.0, 60.0)
    assert a.agents_per_process == "auto" and not a.force and not a.no_mcap


def test_record_timing_defaults_are_the_documented_ones():
    # RUN_RECORD.md / FAILURE_MODES.md: rows flushed at least once a second, 16 KiB reserved
    from blf_core.record import store as record

    assert record.FLUSH_INTERVAL == 1.0 and record.METRICS_RESERVE == 16384


def test_every_test_the_failure_mode_table_names_exists():
    import re

    text = (ROOT / "docs" / "FAILURE_MODES.md").read_text()
    names = set(re.findall(r"`(test_[a-z0-9_]+)(?:\[[a-z]+\])?`", text)) | set(
        re.findall(r"`(test_[a-z0-9_]+)\.py`", text)
    )
    files = sorted((ROOT / "test").rglob("test_*.py"))
    source = "".join(p.read_text() for p in files)
    missing = [n for n in sorted(names) if f"def {n}(" not in source and n not in {p.stem for p in files}]
    assert len(names) > 20 and missing == [], missing
