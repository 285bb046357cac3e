"""The main job's promise (README): scripts/run.sh flies scenario 1 with the tuned gains of
config/s1_distributed_tuned.yaml, which settle (|e| < 5 cm) within 5 s with a steady-state
error of at most 5 mm, every barrier held and every rotor thrust within [0, twice hover];
a bad --gains is refused."""

import subprocess

from blf_core.studies import tune
from blf_core.scenario.config import load_scenario
from blf_core.engine import run

from helpers import ROOT


def test_the_tuned_scenario_settles_within_5_s_to_5_mm_inside_every_limit(tmp_path):
    """60 s, the span of scripts/run.sh (measured: settled 4.68 s, 2.0 mm, rotors 4.28 N max)."""
    scn = load_scenario(ROOT / "config" / "s1_distributed_tuned.yaml", ["horizon=60"])
    m = run(scn, tmp_path / "r", progress=False, log=lambda s: None)
    assert m["completed"], m["stop_reason"]
    assert m["settling_time_s"]["max"] is not None and m["settling_time_s"]["max"] <= 5.0
    assert m["steady_state_error_m"]["mean"] <= 0.005
    assert all(v == 0 for v in m["barrier_violations"].values())
    hover = scn.params[0].mass * 9.81 / 4
    _, cons, met = tune.score(scn, m, 0.05, 2 * hover)
    assert cons["safety"] <= 0 and cons["rotors"] <= 0, (cons, met)


def test_a_bad_gains_choice_is_refused_before_any_set_up():
    r = subprocess.run(
        ["bash", str(ROOT / "scripts" / "run.sh"), "--gains", "fast"], capture_output=True, text=True, timeout=30
    )
    assert r.returncode == 2 and "--gains: expected tuned or paper, got 'fast'" in r.stderr
