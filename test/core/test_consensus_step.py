"""The robust form's consensus step (control.consensus_step: symmetric_implicit): forward Euler of
eq. (1) on the weights c_ij = a_ij / (1 + dt max(d_i, d_j)), stable for any dt lambda_max(L)
(docs/DERIVATIONS.md, "A consensus step stable for any dt lambda_max(L)").

The expectations are independent of the implementation: Gershgorin's bound on the iteration
matrix, the mean of the inputs (the sum of q is kept), and the centralized margins that the
distributed estimates must reach when the errors stand still.
"""

import numpy as np
import pytest

from blf_core.control.distributed import Swarm, consensus_weights
from blf_core.errors import ConfigError, RunStopped
from blf_core.model import graph as G
from blf_core.scenario.config import ControlForm, load_scenario
from helpers import CONFIG


def random_graph(rng, n, p=0.4):
    """A connected weighted graph: a random spanning tree plus edges of probability p."""
    a = np.zeros((n, n))
    order = rng.permutation(n)
    for k in range(1, n):
        i, j = order[k], order[rng.integers(k)]
        a[i, j] = a[j, i] = rng.uniform(0.5, 2.0)
    for i in range(n):
        for j in range(i + 1, n):
            if a[i, j] == 0 and rng.random() < p:
                a[i, j] = a[j, i] = rng.uniform(0.5, 2.0)
    return G.from_adjacency(a)


def weight_matrix(g, dt, step):
    """The symmetric matrix C of the filters' weights, assembled from every agent's own row."""
    c = np.zeros((g.n, g.n))
    for i in range(g.n):
        c[i, g.neighbours(i)] = consensus_weights(g, i, dt, step)
    return c


def scaled(g, target, dt):
    """g with its weights scaled so that dt lambda_max(L) = target."""
    return G.from_adjacency(g.adjacency * (target / (dt * g.lambda_max)))


@pytest.mark.parametrize("seed", range(6))
def test_weights_are_symmetric_and_bound_every_nodes_euler_step(seed):
    rng = np.random.default_rng(seed)
    g = random_graph(rng, int(rng.integers(3, 25)))
    for dt in (1e-4, 0.01, 0.5, 50.0):
        c = weight_matrix(g, dt, "symmetric_implicit")
        np.testing.assert_array_equal(c, c.T)
        assert np.all((c > 0) == (g.adjacency > 0))  # the same edges, no new ones
        assert np.all(dt * c.sum(axis=1) < 1.0)  # so the Perron matrix I - dt L_c is nonnegative
        # never more than the own-state implicit step's weight of either end
        d = g.adjacency.sum(axis=1)
        assert np.all(c <= g.adjacency / (1 + dt * d[:, None]) + 1e-15)
        assert np.all(c <= g.adjacency / (1 + dt * d[None, :]) + 1e-15)
    np.testing.assert_array_equal(weight_matrix(g, 0.01, "euler"), g.adjacency)


def test_weights_tend_to_the_graphs_as_dt_goes_to_zero():
    g = random_graph(np.random.default_rng(7), 12)
    d = g.adjacency.sum(axis=1)
    m = np.maximum(d[:, None], d[None, :])
    on = g.adjacency > 0
    for dt in (1e-2, 1e-4, 1e-6):
        c = weight_matrix(g, dt, "symmetric_implicit")
        rel = 1 - c[on] / g.adjacency[on]
        assert np.all(rel >= 0)
        assert np.all(rel <= dt * m[on])  # 1 - 1/(1 + x) <= x: first order in dt, as eq. (1)


@pytest.mark.parametrize("target", [1.9, 5.0, 50.0])
def test_iteration_is_a_contraction_off_consensus_at_any_dt_lambda_max(target):
    dt = 0.01
    g = scaled(random_graph(np.random.default_rng(3), 10), target, dt)
    assert dt * g.lambda_max == pytest.approx(target)
    for step, stable in (("symmetric_implicit", True), ("euler", target < 2)):
        c = weight_matrix(g, dt, step)
        lap = np.diag(c.sum(axis=1)) - c
        ev = np.linalg.eigvalsh(np.eye(g.n) - dt * lap)
        off = np.delete(ev, np.argmin(np.abs(ev - 1.0)))  # drop the consensus direction's 1
        if stable:
            assert ev.min() > -1.0 and ev.max() <= 1.0 + 1e-12
            assert np.max(np.abs(off)) < 1.0
        else:
            assert ev.min() == pytest.approx(1.0 - target, rel=1e-9)  # the mode Euler undamps


def run_filters(g, dt, step, r, steps):
    """The high-pass filters of eq. (1) with constant inputs r (N,), each node with only its
    own weights and its neighbours' q, stepped by the kernel the agents use."""
    from blf_core.kernels.consensus_filters import node_rate

    q = np.zeros(g.n)
    for _ in range(steps):
        dq = np.empty(g.n)
        for i in range(g.n):
            nb = g.neighbours(i)
            rows = np.stack([q[nb], r[nb]], axis=1)  # columns: q_j, r_j
            dq[i] = node_rate(consensus_weights(g, i, dt, step), rows, 0, q[i], 1, r[i])
        q = q + dt * dq
        if not np.all(np.isfinite(q)) or np.max(np.abs(q)) > 1e12:
            return q, None
    return q, q + r


def test_high_pass_filters_reach_the_mean_at_dt_lambda_max_5_where_euler_diverges():
    dt = 0.01
    g = scaled(random_graph(np.random.default_rng(11), 8), 5.0, dt)
    r = np.random.default_rng(12).normal(size=g.n)
    q, l = run_filters(g, dt, "symmetric_implicit", r, 400)
    assert abs(q.sum()) < 1e-12  # the sum of q stays 0
    np.testing.assert_allclose(l, r.mean(), atol=1e-10)
    _, l_euler = run_filters(g, dt, "euler", r, 400)
    assert l_euler is None  # |q| > 1e12 within 400 steps


def frozen_swarm_margins(step, target=5.0, steps=300):
    """Scenario 1's agents at dt lambda_max(L) = *target* (path weights scaled) with their errors
    held (states and references fixed): the distributed estimates after *steps* controls, and
    the centralized margins they must reach."""
    scn = load_scenario(
        CONFIG / "s1_distributed.yaml",
        sets=["gains.kb5=3.0", "gains.ke1=20.0", "gains.ke3=20.0"],  # room for the scaled graph
    )
    dt = scn.dt
    g = scaled(scn.graph, target, dt)
    form = ControlForm(form="robust", formation_damping=0.1, consensus_step=step)
    sw = Swarm(g, scn.gains, scn.params, scn.trajectory, dt, control=form)
    rng = np.random.default_rng(5)
    x = np.zeros((g.n, 12))
    x[:, 0:3] = rng.uniform(-0.02, 0.02, size=(g.n, 3))
    zero = np.zeros((g.n, 3))
    for k in range(steps):
        _, D = sw(k, x, zero, zero, zero)
    e1, e3 = x[:, 2], x[:, 0:2]
    lap = g.laplacian
    want = {
        "ab1": scn.gains.kb1**2 - np.sum(e1 * e1),
        "ae1": scn.gains.ke1**2 - e1 @ lap @ e1,
        "ab3": scn.gains.kb3**2 - np.sum(e3 * e3),
        "ae3": scn.gains.ke3**2 - np.sum(e3 * (lap @ e3)),
    }
    return D, want


def test_swarm_estimates_reach_the_centralized_margins_at_dt_lambda_max_5():
    from blf_core import kernels as kn

    D, want = frozen_swarm_margins("symmetric_implicit")
    for col, name in ((kn.D_AB1, "ab1"), (kn.D_AE1, "ae1"), (kn.D_AB3, "ab3"), (kn.D_AE3, "ae3")):
        np.testing.assert_allclose(D[:, col], want[name], rtol=1e-9, err_msg=name)


def test_swarm_with_the_euler_step_at_dt_lambda_max_5_loses_its_estimates():
    with pytest.raises(RunStopped, match=r"distributed estimate"):
        frozen_swarm_margins("euler")


def test_loader_refuses_the_euler_step_beyond_its_bound_and_takes_the_stable_one():
    sets = ["dt=0.7", "horizon=7.0"]  # path3: lambda_max = 3, dt lambda_max = 2.1
    with pytest.raises(ConfigError, match=r"dt \* lambda_max\(L\) = 2\.1 >= 2.*consensus_step: symmetric_implicit"):
        load_scenario(CONFIG / "s1_distributed.yaml", sets=sets)
    with pytest.raises(ConfigError, match=r"dt \* lambda_max"):
        load_scenario(CONFIG / "s1_distributed_robust.yaml", sets=sets + ["control.consensus_step=euler"])
    scn = load_scenario(CONFIG / "s1_distributed_robust.yaml", sets=sets)
    assert scn.control.consensus_step == "symmetric_implicit"
    assert scn.resolved()["control"]["consensus_step"] == "symmetric_implicit"


def test_bad_consensus_steps_are_refused_by_name():
    with pytest.raises(
        ConfigError, match=r"control.consensus_step: must be one of \['euler', 'symmetric_implicit'\], got 'rk4'"
    ):
        load_scenario(CONFIG / "s1_distributed_robust.yaml", sets=["control.consensus_step=rk4"])
    with pytest.raises(ConfigError, match=r"control.consensus_step: only with control.form: robust"):
        load_scenario(CONFIG / "s1_distributed.yaml", sets=["control.consensus_step=symmetric_implicit"])
