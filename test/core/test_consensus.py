"""High-pass consensus filter (eqs. 1-2): the output tracks the average of time-varying inputs."""

import numpy as np
import pytest

from blf_core.model import graph as G
from blf_core.control.reference import NetworkFilter, node_rate


@pytest.mark.parametrize(
    "g", [G.path(3), G.from_dict({"agent_ids": [1, 2, 3, 4, 5], "edges": [1, 2, 2, 3, 3, 4, 4, 5, 5, 1, 1, 3]})]
)
def test_output_converges_to_average_of_time_varying_inputs(g):
    dt, n = 0.01, g.n
    f = NetworkFilter(g, dt, (n,))
    c = np.arange(n, dtype=float)
    omega = 0.05
    errs, sums = [], []
    for k in range(4000):
        t = k * dt
        r = c + np.sin(omega * t + c)
        l = f.step(r)
        errs.append(np.max(np.abs(l - r.mean())))
        sums.append(f.q.sum())
    # q starts at 0 and its sum is preserved (the mean is never biased)
    np.testing.assert_allclose(sums, 0, atol=1e-10)
    # tracking error bound |rdot - mean rdot| / lambda_2 for the first-order filter
    bound = 2 * omega / g.algebraic_connectivity
    assert errs[0] > 1.0  # it starts far from the mean (l(0) = r(0))
    assert max(errs[-1000:]) < bound, (max(errs[-1000:]), bound)


def test_constant_inputs_give_the_exact_average():
    g = G.path(3)
    f = NetworkFilter(g, 0.05, (3, 2))
    r = np.array([[1.0, -2.0], [4.0, 0.0], [-1.0, 5.0]])
    for _ in range(2000):
        l = f.step(r)
    np.testing.assert_allclose(l, np.broadcast_to(r.mean(axis=0), (3, 2)), atol=1e-12)


def test_node_rate_matches_network_form():
    g = G.path(3)
    rng = np.random.default_rng(1)
    q, r = rng.normal(size=3), rng.normal(size=3)
    net = -(g.laplacian @ q + g.laplacian @ r)
    for i in range(3):
        nb = g.neighbours(i)
        w = g.adjacency[i, nb]
        np.testing.assert_allclose(node_rate(w, q[i], q[nb], r[i], r[nb]), net[i], rtol=1e-12)
