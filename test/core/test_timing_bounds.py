"""The ranges of the timing section: each bound taken exactly at its value and refused just past
it, with the key and the value named; the work a run asks for bounded by what the machine serves
(blf_core.scenario.timing.check_work)."""

import pytest

from blf_core.errors import ConfigError
from blf_core.model.links import MAX_DELAY, Delay
from blf_core.scenario import timing as tm
from blf_core.scenario.config import load_scenario

from helpers import ROOT

S1 = ROOT / "config" / "s1_distributed_robust.yaml"


def _async(**kw):
    return tm.parse(dict({"mode": "async"}, **kw), 0.01)


@pytest.mark.parametrize(
    "key, inside, outside, says",
    [
        ("rtf", tm.RTF_RANGE[1], 100.01, "timing.rtf: must be in [0.01, 100], got 100.01"),
        ("rtf", tm.RTF_RANGE[0], 0.0099, "timing.rtf: must be in [0.01, 100], got 0.0099"),
        ("physics_step", tm.MIN_PHYSICS_STEP, 9.99e-6, "timing.physics_step: must be >= 1e-05 s, got 9.99e-06"),
        ("control_rate", 1000.0, 1000.1, "timing.control_rate: 1000.1 Hz is faster than the plant's steps"),
        ("leave_after", tm.MAX_TIME, tm.MAX_TIME + 1, "timing.leave_after: 1000001.0 s is more than 1e+06 s"),
        ("stale_after", tm.MAX_TIME, 2e6, "timing.stale_after: 2000000.0 s is more than"),
        ("switch_after", tm.MAX_TIME, 1e300, "timing.switch_after: 1e+300 s is more than"),
    ],
)
def test_a_timing_value_at_its_bound_is_taken_and_past_it_refused(key, inside, outside, says):
    assert getattr(_async(**{key: inside}), key) == inside
    with pytest.raises(ConfigError) as err:
        _async(**{key: outside})
    assert says in str(err.value)


def test_a_delay_at_its_bound_is_taken_and_past_it_refused():
    assert Delay(f"fixed:{MAX_DELAY:g}").sample() == MAX_DELAY
    assert Delay(f"uniform:0,{MAX_DELAY:g}").args == [0.0, MAX_DELAY]
    for spec in (f"fixed:{MAX_DELAY + 0.001}", "normal:0.01,1e300", "exponential:1e308"):
        with pytest.raises(ConfigError, match="values must be <= 3600 s"):
            Delay(spec)


def test_the_work_of_an_offline_run_is_bounded_at_max_events():
    t = _async()  # physics 1 ms, control 100 Hz: 1000 + 3 x 100 events per simulated second
    per_s = 1.0 / t.physics_step + 3 * t.control_rate
    tm.check_work(t, tm.MAX_EVENTS / per_s, 3)
    with pytest.raises(ConfigError, match=r"are 5\.005e\+07 events, more than the 5e\+07 an offline run serves"):
        tm.check_work(t, 1.001 * tm.MAX_EVENTS / per_s, 3)
    tm.check_work(tm.parse({}, 0.01), 1e12, 3)  # the lockstep: its steps are bounded by the record


def test_the_wall_rate_of_a_real_time_run_is_bounded_per_cpu():
    t = tm.parse({"mode": "realtime", "rtf": 50.0}, 0.01)
    per_s = 1.0 / t.physics_step + 10 * t.control_rate  # 2000 events per simulated second
    assert per_s * 50 == 1e5 == 2 * tm.MAX_WALL_RATE_PER_CPU
    tm.check_work(t, 10.0, 10, cpus=2)  # exactly what two CPUs serve
    with pytest.raises(ConfigError, match="more than the 5e\\+04 this machine's 1 CPUs serve"):
        tm.check_work(t, 10.0, 10, cpus=1)
    with pytest.raises(ConfigError, match="1e\\+05 events per wall-clock second"):
        tm.check_work(tm.parse({"mode": "realtime", "rtf": 50.0}, 0.01), 10.0, 10, cpus=1)


def test_a_scenario_asking_more_than_the_machine_serves_is_refused_when_loaded():
    with pytest.raises(ConfigError, match="events, more than the 5e\\+07 an offline run serves"):
        load_scenario(S1, ["timing.mode=async", "timing.physics_step=0.00001", "horizon=1000"])
    with pytest.raises(ConfigError, match="timing.rtf: must be in"):
        load_scenario(S1, ["timing.mode=realtime", "timing.rtf=1e308"])
    scn = load_scenario(S1, ["timing.mode=async", "timing.physics_step=0.00001", "horizon=100"])
    assert scn.timing.physics_step == 1e-5
