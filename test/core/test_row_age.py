"""The robust form's asynchronous ingredients that use the rows' age (docs/DERIVATIONS.md, "Rows
with their age"): the delay damping (the velocity gain that keeps the fastest formation mode
stable when its coupling is formed from rows of a given age) and the row blend (a late row's
successor does not step the law).

Independent expectations: a direct simulation of the delayed coupling, the closed form of the
blend's exponential, the lockstep untouched, and the fault that the paper form's hold crosses.
"""

import math
import re

import numpy as np
import pytest

from blf_core.engine import run
from blf_core.errors import ConfigError
from blf_core.kernels.agent import DELAY_DAMPING_MAX, delay_damping, formation_damping
from blf_core.protocol import asynchronous as an
from blf_core.control.distributed import Agent
from blf_core.scenario.config import load_scenario
from helpers import CONFIG, read_table

ROBUST = CONFIG / "s1_distributed_robust.yaml"


def delayed_coupling_growth(omega, age, k, seconds=20.0, h=2e-4):
    """|e| over the last 2 s / |e(0)| of e'' + k e' + omega^2 (e + age e')(t - age) = 0, the
    coupling formed from rows *age* s old carried to now by their rates; semi-implicit Euler."""
    n, d = int(seconds / h), int(round(age / h))
    e, v = np.zeros(n), np.zeros(n)
    e[: d + 1] = 1.0
    for i in range(d, n - 1):
        held = e[i - d] + age * v[i - d]
        v[i + 1] = v[i] + h * (-k * v[i] - omega * omega * held)
        e[i + 1] = e[i] + h * v[i + 1]
    return np.max(np.abs(e[-int(2.0 / h) :]))


@pytest.mark.parametrize("omega, age", [(12.4, 0.1), (8.0, 0.15), (20.0, 0.05)])
def test_delay_damping_is_the_least_gain_that_holds_the_delayed_coupling(omega, age):
    k = delay_damping(omega, age)
    assert 0 < k < DELAY_DAMPING_MAX * omega
    assert delayed_coupling_growth(omega, age, 1.3 * k) < 0.5  # decays
    assert delayed_coupling_growth(omega, age, 0.7 * k) > 2.0  # grows


def test_delay_damping_is_zero_without_age_cubic_for_small_ages_and_capped_beyond_reach():
    assert delay_damping(12.4, 0.0) == 0.0
    for omega, age in ((12.4, 0.004), (30.0, 0.002)):
        x = omega * age
        assert delay_damping(omega, age) == pytest.approx(omega * x**3 / 3, rel=0.05)
    assert delay_damping(12.4, 0.3) == DELAY_DAMPING_MAX * 12.4  # omega age = 3.7: no gain holds it


def test_the_velocity_gain_adds_the_delay_damping_to_the_formation_damping():
    lam, ae3 = np.array([0.0, 1.0, 3.0]), 0.0196
    omega = math.sqrt(3.0 / ae3)
    for zeta, age in ((0.1, 0.1), (0.0, 0.05), (0.1, 0.0)):
        want = max(1.8, 2 * zeta * omega + delay_damping(omega, age))
        assert formation_damping(1.8, zeta, lam, ae3, age) == want
    assert formation_damping(1.8, 0.0, lam, ae3, 0.0) == 1.8  # the paper's k4


def async_agent(sets):
    scn = load_scenario(ROBUST, ["timing.mode=async"] + sets)
    agent = Agent(1, scn.graph, scn.gains, scn.params[0], scn.trajectory, scn.dt, control=scn.control)
    aa, _ = an.agent_side(scn, agent)
    return aa, scn


def test_row_blend_starts_where_the_last_control_was_and_decays_to_the_new_rows():
    aa, scn = async_agent([])
    tau, h = scn.control.row_blend, 0.01
    cols, rates = an.HELD, an.HELD_RATES
    nb = np.zeros((1, aa.rows.shape[1]))
    nb[0, cols], nb[0, rates] = [0.1, 0.2, -0.3], [1.0, 0.0, 2.0]
    first = nb.copy()
    aa._blend_rows(nb, h)
    np.testing.assert_array_equal(nb, first)  # nothing to blend from at the first control
    new = np.zeros_like(nb)
    new[0, cols], new[0, rates] = [0.5, 0.2, -0.3], [0.0, 0.0, 0.0]  # a late row's successor
    used = []
    for _ in range(30):
        nb = new.copy()
        aa._blend_rows(nb, h)
        used.append(nb[0, cols].copy())
    used = np.array(used)
    start = first[0, cols] + h * first[0, rates]  # where the last control's errors went on
    np.testing.assert_allclose(used[0], new[0, cols] + (start - new[0, cols]) * math.exp(-h / tau), rtol=1e-12)
    gap = used - new[0, cols]
    np.testing.assert_allclose(gap[1:], gap[:-1] * math.exp(-h / tau), rtol=1e-9, atol=1e-15)
    assert np.max(np.abs(np.diff(used[:, 0]))) < 0.4 * h / tau  # no step of the 0.4 m jump


def test_the_paper_form_and_blend_false_leave_the_rows_as_they_are():
    for sets in (["control.row_blend=false"],):
        aa, _ = async_agent(sets)
        nb = np.arange(2.0 * aa.rows.shape[1]).reshape(2, -1)
        for _ in range(2):
            want = nb.copy()
            aa._blend_rows(nb, 0.01)
            np.testing.assert_array_equal(nb, want)


def test_lockstep_records_do_not_see_the_asynchronous_ingredients(tmp_path):
    a = run(load_scenario(ROBUST, ["horizon=3"]), tmp_path / "a", progress=False, log=lambda s: None)
    b = run(
        load_scenario(ROBUST, ["horizon=3", "control.row_blend=false", "control.delay_damping=false"]),
        tmp_path / "b",
        progress=False,
        log=lambda s: None,
    )
    assert a["completed"] and b["completed"]
    assert (tmp_path / "a" / "timeseries.csv").read_bytes() == (tmp_path / "b" / "timeseries.csv").read_bytes()


FAULT = ["timing.mode=async", "timing.delay=fixed:0.1", "timing.loss=bernoulli:0.3", "timing.jitter=0.002"]


def test_100_ms_and_30_percent_loss_hold_with_the_age_ingredients_and_cross_a_b5_without(tmp_path):
    scn = load_scenario(ROBUST, FAULT + ["horizon=8"])
    m = run(scn, tmp_path / "with", progress=False, log=lambda s: None)
    assert m["completed"], m.get("stop_reason")
    cols = (tmp_path / "with" / "timeseries.csv").read_text().split("\n", 1)[0].split(",")
    data = read_table(tmp_path / "with")
    margins = [k for k, c in enumerate(cols) if c.startswith(("ab", "ae"))]
    assert len(margins) == 4 + 5 * scn.n  # true a_b1..a_e3, and per agent a_b5 and the estimates
    assert np.nanmin(data[:, margins]) > 0  # every recorded margin
    off = load_scenario(ROBUST, FAULT + ["horizon=8", "control.row_blend=false", "control.delay_damping=false"])
    m = run(off, tmp_path / "without", progress=False, log=lambda s: None)
    assert not m["completed"] and "a_b5" in m["stop_reason"]


@pytest.mark.parametrize(
    "value, said",
    [
        ("0.0009", "must be in [0.001, 10], got 0.0009"),
        ("10.5", "must be in [0.001, 10], got 10.5"),
        ("0", "must be > 0, got 0"),
        ("-1", "must be > 0, got -1"),
        (".nan", "must be finite"),
        ("true", "expected a number"),
    ],
)
def test_a_bad_row_blend_is_refused_by_name_at_its_bounds(value, said):
    with pytest.raises(ConfigError, match=r"control.row_blend: .*" + re.escape(said)):
        load_scenario(ROBUST, [f"control.row_blend={value}"])


def test_row_blend_bounds_are_accepted_and_delay_damping_wants_a_bool():
    for v in ("0.001", "10"):
        assert load_scenario(ROBUST, [f"control.row_blend={v}"]).control.row_blend == float(v)
    with pytest.raises(ConfigError, match=r"control.delay_damping: expected true or false, got 1"):
        load_scenario(ROBUST, ["control.delay_damping=1"])
    with pytest.raises(ConfigError, match=r"control.row_blend: only with control.form: robust"):
        load_scenario(CONFIG / "s1_distributed.yaml", ["control.row_blend=0.05"])
    c = load_scenario(ROBUST).control
    assert (c.row_blend, c.delay_damping) == (0.05, True)
    assert load_scenario(ROBUST).resolved()["control"]["row_blend"] == 0.05
