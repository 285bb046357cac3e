"""The robust form's initial shift (control.shift): the polynomials against their factored
forms, the shift's acceleration and jerk within the budgets it is sized for, errors that start
at exactly zero, the scenario's reference bit for bit once it is over, and a forced large error
that crosses a_b5 without it and holds every barrier with it."""

import math

import numpy as np
import pytest
from numpy.polynomial import polynomial as P

from blf_core import kernels as kn
from blf_core.control import shift as sh
from blf_core.control.distributed import Agent
from blf_core.errors import ConfigError
from blf_core.scenario.config import load_scenario

from helpers import CONFIG, assert_swarm_equals_agents

S1 = CONFIG / "s1_distributed_robust.yaml"


def test_the_polynomials_are_the_factored_forms_with_their_end_conditions():
    phi = P.polymul(P.polypow([1, -1], 4), [1, 4, 10, 20])
    g = P.polymul(P.polymul([0, 1], P.polypow([1, -1], 4)), [1, 4, 10])
    np.testing.assert_array_equal(phi, sh.PHI)
    np.testing.assert_array_equal(g, sh.PSI)
    for c, at0 in ((phi, [1, 0, 0, 0]), (g, [0, 1, 0, 0])):
        for d in range(4):
            cd = P.polyder(c, d) if d else c
            assert P.polyval(0.0, cd) == at0[d] and abs(P.polyval(1.0, cd)) < 1e-12, d
    x = np.linspace(0, 1, 200001)  # the peaks, found on a grid rather than at the roots
    for c, dd, ddd in ((phi, sh.PHI_DD_MAX, sh.PHI_DDD_MAX), (g, sh.PSI_DD_MAX, sh.PSI_DDD_MAX)):
        assert np.abs(P.polyval(x, P.polyder(c, 2))).max() == pytest.approx(dd, rel=1e-8)
        assert np.abs(P.polyval(x, P.polyder(c, 3))).max() == pytest.approx(ddd, rel=1e-8)


@pytest.mark.parametrize("seed", range(6))
def test_acceleration_and_jerk_stay_within_the_budgets(seed):
    """Random errors, budgets and start times: on a fine grid of the shift's duration the norm of
    its acceleration stays within A and its jerk (differenced from the acceleration) within J;
    one of the four sizing conditions is tight."""
    rng = np.random.default_rng(seed)
    e0, v0 = rng.normal(0, rng.uniform(0.01, 3), 3), rng.normal(0, rng.uniform(0, 1), 3)
    A, J = rng.uniform(0.2, 3), rng.uniform(0.5, 20)
    s = sh.InitialShift(A, J)
    z = np.zeros(3)
    t0 = rng.uniform(0, 5)
    s.begin(t0, np.concatenate([e0, v0, np.zeros(6)]), z, z)
    t = t0 + np.linspace(0, s.T, 20001)[:-1]
    acc = np.array([s.apply(ti, z, z, z)[2] for ti in t])
    assert np.linalg.norm(acc, axis=1).max() <= A * (1 + 1e-9)
    jerk = np.diff(acc, axis=0) / np.diff(t)[:, None]
    assert np.linalg.norm(jerk, axis=1).max() <= J * (1 + 1e-3)
    ne, nv, T = np.linalg.norm(e0), np.linalg.norm(v0), s.T
    used = [
        ne * sh.PHI_DD_MAX / T**2 / (A / 2),
        nv * sh.PSI_DD_MAX / T / (A / 2),
        ne * sh.PHI_DDD_MAX / T**3 / (J / 2),
        nv * sh.PSI_DDD_MAX / T**2 / (J / 2),
    ]
    assert max(used) == pytest.approx(1.0, rel=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_the_path_is_the_shift_the_agent_tracks(seed):
    """sh.path (the join check's prediction of the true error) on its grid equals the
    position shift apply() gives the agent there (pd_s - pd); it starts at e0, ends at 0, and
    its slope at the start is v0; T = 0 gives the single sample e0."""
    rng = np.random.default_rng(seed)
    e0, v0 = rng.normal(0, 2, 3), rng.normal(0, 1, 3)
    s = sh.InitialShift(rng.uniform(0.2, 3), rng.uniform(0.5, 20))
    z, t0 = np.zeros(3), rng.uniform(0, 5)
    s.begin(t0, np.concatenate([e0, v0, np.zeros(6)]), z, z)
    t, p = sh.path(s.e0, s.v0, s.T, samples=101)
    assert t.shape == (101,) and p.shape == (101, 3) and t[-1] == pytest.approx(s.T)
    want = np.array([s.apply(t0 + ti, z, z, z)[0] if ti < s.T else z for ti in t])
    np.testing.assert_allclose(p, want, atol=1e-12)
    np.testing.assert_allclose(p[0], e0, atol=1e-12)
    np.testing.assert_allclose(p[-1], 0.0, atol=1e-12)
    np.testing.assert_allclose((p[1] - p[0]) / t[1], v0, rtol=0.05, atol=0.05 * np.abs(e0).max() / s.T)
    t1, p1 = sh.path(e0, v0, 0.0)
    assert t1.tolist() == [0.0] and p1.tolist() == [e0.tolist()]


def test_errors_start_at_zero_and_the_scenario_reference_returns_bit_for_bit():
    rng = np.random.default_rng(3)
    s = sh.InitialShift(0.5, 5.0)
    x = rng.normal(size=12)
    pd, vd, ad = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
    assert s.apply(1.0, pd, vd, ad)[0] is pd  # not started: the scenario's
    s.begin(1.0, x, pd, vd)
    ps, vs, as_ = s.apply(1.0, pd, vd, ad)
    np.testing.assert_allclose(ps, x[0:3], rtol=0, atol=1e-15)
    np.testing.assert_allclose(vs, x[3:6], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(as_, ad)  # phi''(0) = g''(0) = 0: no acceleration added
    s.begin(2.0, rng.normal(size=12), pd, vd)  # once started, a later state changes nothing
    assert s.t0 == 1.0
    out = s.apply(1.0 + s.T, pd, vd, ad)
    assert all(a is b for a, b in zip(out, (pd, vd, ad)))


def test_budgets_follow_the_agents_gains():
    scn = load_scenario(S1)
    g = scn.gains
    A, J = sh.budgets(0.2, g)
    assert A == pytest.approx(9.81 * math.tan(0.2 * g.max_tilt)) and J == pytest.approx(0.2 * 9.81 * g.k5 * g.kb5)
    assert sh.shift_duration(np.zeros(3), np.zeros(3), A, J) == 0.0


def _large_error(extra):
    """Scenario 1's robust config from a sweep sample at 85 % of the tightest barrier (N = 12)."""
    import yaml

    from blf_core.scenario.config import Scenario
    from blf_core.studies.sweep import draw_sample

    raw = yaml.safe_load(S1.read_text())
    raw["horizon"] = 4.0
    raw.setdefault("control", {}).update(extra)
    base = Scenario(raw, base_dir=str(S1.parent))
    r, d = draw_sample(raw, base, 0, 11, [12, 12], [0.85, 0.85], 0.2, [])
    return Scenario(r, base_dir=str(S1.parent)), d


def test_a_forced_large_error_holds_with_the_shift_and_crosses_a_b5_without():
    """An independent expectation at t = 0: with the shift, the first control's desired attitude
    is the one the same swarm asks for when it starts on its reference (zero errors); the run
    then holds every barrier (true margins), while the same sample without the shift crosses
    a_b5 in its first second."""
    import tempfile
    import pathlib

    from blf_core.engine import run

    with_shift, d = _large_error({})
    without, _ = _large_error({"initial_shift": False})
    assert d["fill"] == pytest.approx(0.85)
    x0 = with_shift.x0.copy()
    at_ref = x0.copy()
    pd, vd, _ = with_shift.trajectory(0.0)
    at_ref[:, 0:3], at_ref[:, 3:6] = pd, vd
    x5d = []
    for x in (x0, at_ref):
        agents = [
            Agent(a, with_shift.graph, with_shift.gains, with_shift.params[i], with_shift.trajectory, 0.01,
                  control=with_shift.control)
            for i, a in enumerate(with_shift.graph.agent_ids)
        ]  # fmt: skip
        msgs = {a.id: a.publish(0, x[a.i]) for a in agents}
        for a in agents:
            a.control({j: msgs[j] for j in a.nbr_ids})
        x5d.append(np.array([a.last["x5d"] for a in agents]))
    np.testing.assert_allclose(x5d[0], x5d[1], rtol=0, atol=1e-12)
    with tempfile.TemporaryDirectory() as tmp:
        held = run(with_shift, pathlib.Path(tmp) / "with", progress=False, log=lambda s: None)
        lost = run(without, pathlib.Path(tmp) / "without", progress=False, log=lambda s: None)
    assert held["completed"], held["stop_reason"]
    assert all(v > 0 for v in held["min_barrier_margin"].values()), held["min_barrier_margin"]
    assert not lost["completed"] and "a_b5" in lost["stop_reason"], lost["stop_reason"]


def test_the_swarm_step_equals_the_agents_with_the_shift_bit_for_bit():
    """Over the whole 4 s: every agent's shift starts, runs and ends (Swarm.shifting turns off)."""
    scn, _ = _large_error({})
    assert_swarm_equals_agents(scn)
    a = Agent(1, scn.graph, scn.gains, scn.params[0], scn.trajectory, scn.dt, control=scn.control)
    T = [
        sh.shift_duration(scn.x0[i, 0:3] - scn.trajectory(0.0)[0][i], scn.x0[i, 3:6] - scn.trajectory(0.0)[1][i],
                          a.shift.accel, a.shift.jerk)
        for i in range(scn.n)
    ]  # fmt: skip
    assert 0.0 < max(T) < scn.horizon - 1.0, T


@pytest.mark.parametrize(
    "value, said",
    [
        (0, "must be > 0"),
        (-0.1, "must be > 0"),
        (1.5, "must be in [0.001, 1]"),
        (1e-320, "|1e-320| is less than 1e-100"),  # a subnormal: refused before the range
        (0.0009, "must be in [0.001, 1]"),
        ("fast", "expected a number"),
        (True, "number"),
    ],
)
def test_a_bad_fraction_is_refused_by_name(value, said):
    with pytest.raises(ConfigError, match="control.initial_shift") as e:
        load_scenario(
            S1, [f"control.initial_shift={value}"] if not isinstance(value, str) else ["control.initial_shift=fast"]
        )
    assert said in str(e.value)


def test_false_switches_it_off_and_the_paper_form_has_none():
    assert load_scenario(S1, ["control.initial_shift=false"]).control.initial_shift == 0.0
    assert load_scenario(S1).control.initial_shift == 0.2
    with pytest.raises(ConfigError, match="only with control.form: robust"):
        load_scenario(CONFIG / "s1_distributed.yaml", ["control.initial_shift=0.2"])


def test_the_derivatives_it_gives_are_those_of_its_position():
    """vd_s and ad_s against central differences of pd_s and vd_s (the scenario's part removed):
    a wrong 1/T or T factor in a derivative is caught here, which the start and end conditions
    (where several of them vanish) cannot see."""
    rng = np.random.default_rng(5)
    s = sh.InitialShift(0.7, 4.0)
    z = np.zeros(3)
    s.begin(0.3, np.concatenate([rng.normal(size=6), np.zeros(6)]), z, z)
    h = 1e-6
    for t in 0.3 + s.T * np.array([0.1, 0.37, 0.5, 0.81]):
        p_m, v_m, _ = s.apply(t - h, z, z, z)
        p_p, v_p, _ = s.apply(t + h, z, z, z)
        _, v, a = s.apply(t, z, z, z)
        np.testing.assert_allclose(v, (p_p - p_m) / (2 * h), rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(a, (v_p - v_m) / (2 * h), rtol=1e-6, atol=1e-8)
    assert s.apply(0.29, z, z, z)[0] is z  # before t0: the scenario's, not the polynomial's


def test_the_asynchronous_agent_starts_its_shift_at_its_first_control():
    """An agent that publishes before it can control (a neighbour not heard yet) starts its shift
    at the state of its first control, not of its first publish: the errors it controls are zero
    there; after a control the shift is kept."""
    from blf_core.protocol import asynchronous as an

    scn = load_scenario(S1)
    a = Agent(2, scn.graph, scn.gains, scn.params[1], scn.trajectory, scn.dt, control=scn.control)
    aa = an.AsyncAgent(a, 10_000_000, 100_000_000, an.TimeBase(scn.dt, 10_000_000))
    rows = {}
    for aid in (1, 3):
        i = scn.graph.index(aid)
        o = Agent(aid, scn.graph, scn.gains, scn.params[i], scn.trajectory, scn.dt, control=scn.control)
        rows[aid] = o.publish_row(0, scn.x0[i]).copy()
    x_late = scn.x0[1].copy()
    x_late[0:3] += [0.05, -0.02, 0.01]  # where the fallback took it meanwhile
    aa.offer_state(0, scn.x0[1])
    aa.publish(1_000_000)
    assert aa.control(1_000_000) is None  # no neighbour heard yet
    aa.offer_state(30_000_000, x_late)
    for j in (1, 3):
        aa.offer_neighbour(j, 30_000_000, rows[j])
    me = aa.publish(31_000_000)
    assert a.shift.t0 == pytest.approx(0.03)
    assert me[kn.M_E1] == 0.0 and list(me[kn.M_E3 : kn.M_E3 + 2]) == [0.0, 0.0]
    assert aa.control(31_000_000) is not None
    aa.offer_state(40_000_000, x_late)
    aa.publish(41_000_000)
    assert a.shift.t0 == pytest.approx(0.03)  # kept once it has controlled


def test_the_form_round_trips_through_its_mapping():
    """ControlForm.as_dict (what the record's resolved scenario keeps) gives the same form back."""
    for sets in ([], ["control.initial_shift=0.35"], ["control.initial_shift=false"]):
        scn = load_scenario(S1, sets)
        again = load_scenario(S1, [f"control={scn.control.as_dict()}"])
        assert again.control == scn.control, sets
