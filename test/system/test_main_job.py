"""The main job's promise (README): scripts/run.sh flies scenario 1 in the robust form
(config/s1_distributed_robust.yaml), which, like the paper form's tuned gains
(config/s1_distributed_tuned.yaml, --gains tuned), settles (|e| < 5 cm) within 5 s with a
steady-state error of at most 5 mm, every barrier held and every rotor thrust within [0,
twice hover]; the robust config also holds its fault set on seeds the tuner never saw; a
bad --gains is refused."""

import subprocess

import pytest

from blf_core.studies import tune
from blf_core.scenario.config import load_scenario
from blf_core.engine import run

from helpers import ROOT


@pytest.mark.parametrize("name", ["s1_distributed_robust", "s1_distributed_tuned"])
def test_the_main_jobs_scenarios_settle_within_5_s_to_5_mm_inside_every_limit(tmp_path, name):
    """60 s, the span of scripts/run.sh (measured: robust settled 3.94 s, 2.3 mm; tuned 4.68 s,
    2.0 mm, rotors 4.28 N max)."""
    scn = load_scenario(ROOT / "config" / f"{name}.yaml", ["horizon=60"])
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
    assert r.returncode == 2 and "--gains: expected robust, tuned or paper, got 'fast'" in r.stderr


@pytest.mark.slow
def test_the_robust_config_holds_its_fault_set_on_unseen_seeds(tmp_path):
    """10 % Bernoulli loss, 12 ms delay, 2 ms tick jitter (the blf-tune --robust set its gains
    were found against, seeds 0..4), offline asynchronous, 30 s, seeds 10..14: every barrier
    held in each; the tuned paper-form gains cross a_b5 under the same faults."""
    faults = ["timing.mode=async", "timing.loss=bernoulli:0.1", "timing.delay=fixed:0.012", "timing.jitter=0.002"]
    for seed in range(10, 15):
        sets = ["horizon=30", *faults, f"timing.seed={seed}"]
        m = run(
            load_scenario(ROOT / "config" / "s1_distributed_robust.yaml", sets), tmp_path / f"r{seed}", progress=False
        )
        assert m["completed"], (seed, m["stop_reason"])
    sets = ["horizon=30", *faults, "timing.seed=10"]
    m = run(load_scenario(ROOT / "config" / "s1_distributed_tuned.yaml", sets), tmp_path / "tuned", progress=False)
    assert not m["completed"] and "a_b5" in m["stop_reason"]
