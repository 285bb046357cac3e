"""The robust form's attitude command filter (kernels.command_filter, laws.CommandFilter) and
the attitude loop that tracks it: the filter against closed forms and an independent matrix
exponential, stable for any step; the control form's configuration; the kernel agent against
its numpy twin in the robust form; the paper form untouched by the switch."""

import math

import numpy as np
import pytest
from scipy.linalg import expm

from blf_core import kernels as kn
from blf_core.control.distributed import Agent
from blf_core.control.laws import CommandFilter
from blf_core.control.reference import ReferenceAgent
from blf_core.errors import BarrierViolation, ConfigError
from blf_core.kernels.command_filter import filter_accel, filter_advance
from blf_core.model.dynamics import Plant
from blf_core.scenario.config import load_scenario

from helpers import CONFIG, assert_swarm_equals_agents

ROBUST = ["control.form=robust"]
FILTERED = ROBUST + ["control.attitude_filter=true"]


def run_kernel(xc, z, inputs, h, wn, zeta, rate):
    """The kernel filter driven by *inputs* (each held h s): the states after each."""
    out = []
    for xd in inputs:
        xc, z = filter_advance(xc, z, xd, wn, zeta, rate, h)
        out.append((xc, z))
    return np.array(out)


@pytest.mark.parametrize("h", [0.001, 0.01, 0.1, 1.0])
def test_critically_damped_step_response_is_the_closed_form_at_any_step(h):
    """zeta = 1, no rate limit, a unit step from rest: x_c(t) = 1 - (1 + wn t) e^(-wn t) and
    z = wn^2 t e^(-wn t), to rounding, also where wn h = 25 (one step of 25 sub-steps)."""
    wn = 25.0
    states = run_kernel(0.0, 0.0, [1.0] * 20, h, wn, 1.0, math.inf)
    t = h * np.arange(1, 21)
    np.testing.assert_allclose(states[:, 0], 1.0 - (1.0 + wn * t) * np.exp(-wn * t), rtol=0, atol=1e-12)
    np.testing.assert_allclose(states[:, 1], wn**2 * t * np.exp(-wn * t), rtol=0, atol=1e-10)


@pytest.mark.parametrize("zeta", [0.5, 0.9999999, 1.0, 1.7])
def test_linear_filter_equals_the_matrix_exponential(zeta):
    """Without the rate limit the filter is linear: each held input is an exact step of
    d/dt [x_c, z, x_d] = [[0, 1, 0], [-wn^2, -2 zeta wn, wn^2], [0, 0, 0]] (scipy's expm)."""
    wn, h = 12.0, 0.037
    rng = np.random.default_rng(7)
    inputs = rng.uniform(-0.4, 0.4, 30)
    A = np.array([[0.0, 1.0, 0.0], [-(wn**2), -2 * zeta * wn, wn**2], [0.0, 0.0, 0.0]])
    Phi = expm(A * h)
    s = np.array([0.1, -0.3, 0.0])
    got = run_kernel(0.1, -0.3, inputs, h, wn, zeta, math.inf)
    for k, xd in enumerate(inputs):
        s[2] = xd
        s = Phi @ s
        np.testing.assert_allclose(got[k], s[:2], rtol=1e-11, atol=1e-12, err_msg=f"input {k}")


def test_rate_limit_bounds_the_rate_and_the_ramp_slope():
    """A large step from rest: z rises monotonically to the limit R and never past it, and x_c
    moves at slope R while the rate command is clipped."""
    R, wn, h = 1.5, 30.0, 0.01
    states = run_kernel(0.0, 0.0, [3.0] * 400, h, wn, 1.0, R)  # 3 rad at 1.5 rad/s: 2 s
    z = states[:, 1]
    assert np.all(z <= R) and np.all(np.diff(z[:20]) >= 0)
    assert z[20] > 0.999 * R
    slope = np.diff(states[20:60, 0]) / h  # x_c < 3 - 2 zeta R / wn there: clipped
    np.testing.assert_allclose(slope, R, rtol=1e-3)
    assert abs(states[-1, 0] - 3.0) < 1e-6


def test_filter_is_stable_for_any_elapsed_time():
    """One step of 10 s at wn = 50 (wn h = 500): the state settles on the held input."""
    xc, z = filter_advance(0.0, 2.0, 0.3, 50.0, 1.0, math.inf, 10.0)
    assert abs(xc - 0.3) < 1e-12 and abs(z) < 1e-12
    xc, z = filter_advance(0.0, 2.0, 0.3, 50.0, 0.6, 4.0, 10.0)
    assert abs(xc - 0.3) < 1e-12 and abs(z) < 1e-12


def test_critically_damped_reference_stays_inside_its_inputs():
    """zeta = 1 from rest: the reference is a positive average of its start and its inputs
    (the impulse response t e^(-wn t) >= 0), so desired tilts clipped to max_tilt give a
    reference inside max_tilt, whatever the inputs do (here: +-max_tilt at random)."""
    tilt, rng = 0.5, np.random.default_rng(3)
    inputs = tilt * rng.choice([-1.0, 1.0], 400)
    for h in (0.002, 0.01, 0.05):
        states = run_kernel(0.0, 0.0, inputs, h, 40.0, 1.0, math.inf)
        assert np.max(np.abs(states[:, 0])) <= tilt


def test_numpy_twin_equals_the_kernel():
    """laws.CommandFilter (vectorised over axes) and the scalar kernel, with the rate limit
    switching on and off along random inputs and elapsed times."""
    rng = np.random.default_rng(11)
    wn, zeta, R = 18.0, 0.8, 0.9
    f = CommandFilter(wn, zeta, R)
    f.xc, f.z = np.zeros((1, 3)), np.zeros((1, 3))
    xs, zs = np.zeros(3), np.zeros(3)
    for _ in range(200):
        xd, h = rng.uniform(-0.6, 0.6, 3), rng.uniform(0.001, 0.08)
        acc = f.accel(xd[None, :])[0]
        for c in range(3):
            assert filter_accel(xs[c], zs[c], xd[c], wn, zeta, R) == pytest.approx(acc[c], abs=1e-12)
            xs[c], zs[c] = filter_advance(xs[c], zs[c], xd[c], wn, zeta, R, h)
        f.advance(xd[None, :], h)
        np.testing.assert_allclose(f.xc[0], xs, rtol=0, atol=1e-12)
        np.testing.assert_allclose(f.z[0], zs, rtol=0, atol=1e-11)


# ---------------------------------------------------------------- the control form
@pytest.mark.parametrize(
    "sets, words",
    [
        (["control.form=fancy"], ["control.form", "fancy"]),
        (["control.attitude_filter={wn: 10}"], ["control.attitude_filter", "robust"]),
        (ROBUST + ["control.attitude_filter={wn: -1}"], ["control.attitude_filter.wn", "-1"]),
        (ROBUST + ["control.attitude_filter={zeta: .nan}"], ["control.attitude_filter.zeta", "nan"]),
        (ROBUST + ["control.attitude_filter={rate: 0}"], ["control.attitude_filter.rate", "0"]),
        (ROBUST + ["control.attitude_filter={wm: 10}"], ["unknown", "wm"]),
        (ROBUST + ["control.extra=1"], ["unknown", "extra"]),
        (ROBUST + ["control.formation_damping=-0.1"], ["control.formation_damping", "-0.1"]),
        (["control.formation_damping=0.1"], ["control.formation_damping", "robust"]),
        (ROBUST + ["control.attitude_filter={wn: 1.0e+6}"], ["control.attitude_filter.wn", "1000"]),
        (ROBUST + ["control.attitude_filter=null"], ["control.attitude_filter", "true, false or a mapping"]),
        (ROBUST + ["control.attitude_filter=0"], ["control.attitude_filter", "true, false or a mapping"]),
    ],
)
def test_bad_control_entries_are_refused_by_name(sets, words):
    with pytest.raises(ConfigError) as e:
        load_scenario(CONFIG / "s1_distributed.yaml", sets)
    for w in words:
        assert w in str(e.value), str(e.value)


def test_robust_form_is_refused_outside_the_distributed_mode():
    with pytest.raises(ConfigError, match="distributed"):
        load_scenario(CONFIG / "s1_centralized.yaml", ROBUST)


def test_control_form_round_trips_through_the_resolved_config():
    from blf_core.scenario.config import Scenario

    for sets in (
        ROBUST,
        ROBUST + ["control.attitude_filter={wn: 33, rate: .inf}"],
        FILTERED + ["control.formation_damping=false"],
    ):
        scn = load_scenario(CONFIG / "s1_distributed.yaml", sets)
        raw = scn.resolved()
        for k in ("steps", "source", "topology_file", "agents"):
            raw.pop(k)
        assert Scenario(raw).control == scn.control
    paper = load_scenario(CONFIG / "s1_distributed.yaml").resolved()
    assert "control" not in paper  # the paper form's record is the one it always was


def test_paper_form_parameters_switch_the_filter_off():
    """The paper form's (and an ablation's with attitude_filter: false) parameter block has
    P_CF = 0: agent_control takes the backward-difference path of the paper form."""
    for sets in ([], ROBUST + ["control.attitude_filter=false"]):
        scn = load_scenario(CONFIG / "s1_distributed.yaml", sets)
        a = Agent(1, scn.graph, scn.gains, scn.params[0], scn.trajectory, scn.dt, control=scn.control)
        assert a.P[kn.P_CF] == 0.0
    scn = load_scenario(CONFIG / "s1_distributed.yaml", FILTERED)
    a = Agent(1, scn.graph, scn.gains, scn.params[0], scn.trajectory, scn.dt, control=scn.control)
    assert a.P[kn.P_CF] == 1.0 and a.P[kn.P_CF_WN] == scn.control.filter_wn


# ---------------------------------------------------------------- the agent in the robust form
def _agents(cls, scn):
    return [
        cls(a, scn.graph, scn.gains, scn.params[i], scn.trajectory, scn.dt, rows=scn.row_inputs, control=scn.control)
        for i, a in enumerate(scn.graph.agent_ids)
    ]


@pytest.mark.parametrize(
    "filt",
    ["{wn: 20, rate: 2}", "{wn: 60, zeta: 0.7, rate: .inf}", "false"],
)
def test_robust_kernel_agent_equals_its_numpy_twin_along_a_run(filt):
    """Kernel Agents and ReferenceAgents (whose Adot6 comes from -g^-1 (d/dt g) g^-1, not the
    kernel's closed form) fed the same closed-loop states agree to rounding for 2 s, or up to
    the step where both stop on the same barrier; with and without the filter, the formation
    damping raising k4 from 0.75 to 2 zeta_f sqrt(3 / a_e3) = 2.5 on this path of three."""
    scn = load_scenario(CONFIG / "s1_distributed_tuned.yaml", ROBUST + [f"control.attitude_filter={filt}", "horizon=2"])
    fast, ref = _agents(Agent, scn), _agents(ReferenceAgent, scn)
    plant = Plant(scn.x0, scn.params)
    for k in range(scn.steps):
        x, out, stops = plant.x, [], []
        for agents in (fast, ref):
            msgs = {a.id: a.publish(k, x[a.i]) for a in agents}
            try:
                u = np.array([a.control({j: msgs[j] for j in a.nbr_ids}) for a in agents])
            except BarrierViolation as e:
                stops.append(str(e).split(" = ")[0])
                continue
            out.append((u, [a.last for a in agents]))
        if stops:
            assert len(stops) == 2 and stops[0] == stops[1], (k, stops)
            assert k > 20  # the comparison covered the start, where the reference moves most
            return
        (uf, df), (ur, dr) = out
        np.testing.assert_allclose(uf, ur, rtol=1e-9, atol=1e-12, err_msg=f"step {k}")
        for a, b in zip(df, dr):
            for key in ("x5d", "ab5"):
                np.testing.assert_allclose(a[key], b[key], rtol=1e-9, atol=1e-12, err_msg=f"{key} step {k}")
        plant.step(uf, scn.dt)


def test_robust_reference_starts_at_the_measured_attitude():
    """At the first control the reference is the measured attitude: a_b5 = kb5^2 exactly,
    whatever attitude eq. (41) asks for; the diagnostics keep eq. (41)'s x5d, the paper
    form's (the filter's input), and blf-check says the attitude condition holds with e5(0) = 0."""
    from blf_core.control import checker

    scn = load_scenario(
        CONFIG / "s1_distributed.yaml",
        FILTERED + ["control.formation_damping=false", "control.initial_shift=false", "control.consensus_step=euler"],
    )
    paper = load_scenario(CONFIG / "s1_distributed.yaml")
    agents, ref = _agents(Agent, scn), _agents(Agent, paper)
    for group in (agents, ref):
        msgs = {a.id: a.publish(0, scn.x0[a.i]) for a in group}
        for a in group:
            a.control({j: msgs[j] for j in a.nbr_ids})
    for a, b in zip(agents, ref):
        assert a.last["ab5"] == scn.gains.kb5**2 and b.last["ab5"] < scn.gains.kb5**2
        np.testing.assert_array_equal(a.last["x5d"], b.last["x5d"])
    att = [c for c in checker.check(scn) if c.name.startswith("||e5i||")]
    assert att and all(c.value == 0.0 and "e5(0) = 0" in c.note for c in att)


@pytest.mark.parametrize("sets", [ROBUST, FILTERED])
def test_robust_swarm_step_equals_the_per_agent_interface_bit_for_bit(sets):
    """The offline engine's one-call step and the Agent interface the ROS nodes call give the
    same numbers in the robust form too (the ROS-equals-offline promise)."""
    assert_swarm_equals_agents(load_scenario(CONFIG / "s1_distributed_tuned.yaml", sets + ["horizon=1"]))


def test_the_agent_advances_its_filter_over_the_elapsed_time_it_is_given():
    """An asynchronous agent's control comes h1 s after the last (kernels.P_H1, jittered): the
    filter state kept after the second control is the first one's, advanced over that h1 with
    the first control's x5d held (filter_advance), not over the nominal dt."""
    scn = load_scenario(CONFIG / "s1_distributed_robust.yaml", FILTERED)
    agents = _agents(Agent, scn)
    c0 = kn.s_filter(scn.n)
    f = scn.control
    for k, h1 in ((0, 0.01), (1, 0.0137)):
        before = {a.id: (a.S[c0 : c0 + 6].copy(), a.S[kn.S_X5D1 : kn.S_X5D1 + 3].copy()) for a in agents}
        for a in agents:
            a.P[kn.P_H1] = a.P[kn.P_H2] = h1
        msgs = {a.id: a.publish(k, scn.x0[a.i]) for a in agents}
        for a in agents:
            a.control({j: msgs[j] for j in a.nbr_ids})
    for a in agents:
        (xr, zr), x5d = (before[a.id][0][:3], before[a.id][0][3:]), before[a.id][1]
        want = [
            filter_advance(xr[c], zr[c], x5d[c], f.filter_wn, f.filter_zeta, f.filter_rate, 0.0137) for c in range(3)
        ]
        np.testing.assert_array_equal(a.S[c0 : c0 + 3], [w[0] for w in want])
        np.testing.assert_array_equal(a.S[c0 + 3 : c0 + 6], [w[1] for w in want])
        assert not np.allclose(
            a.S[c0 : c0 + 3],
            [
                filter_advance(xr[c], zr[c], x5d[c], f.filter_wn, f.filter_zeta, f.filter_rate, 0.01)[0]
                for c in range(3)
            ],
        )
