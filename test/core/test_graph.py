"""Graph: Laplacian properties, resolvent, validation (python-control style)."""

import numpy as np
import pytest

from blf_core.model import graph as G
from blf_core.errors import GraphError
from blf_core.control.reference import resolvent


def ring(n):
    return G.from_dict(
        {"agent_ids": list(range(1, n + 1)), "edges": [v for i in range(1, n + 1) for v in (i, i % n + 1)]}
    )


@pytest.mark.parametrize(
    "make",
    [
        lambda: G.path(3),
        lambda: ring(4),
        lambda: ring(7),
        lambda: G.from_dict({"agent_ids": [4, 9, 2], "adjacency": [0, 2.5, 0.5, 2.5, 0, 1, 0.5, 1, 0]}),
    ],
)
def test_laplacian_properties(make):
    g = make()
    L = g.laplacian
    n = g.n
    np.testing.assert_allclose(L, L.T, atol=0)
    np.testing.assert_allclose(L @ np.ones(n), 0, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(L) > -1e-12)  # positive semi-definite
    assert g.algebraic_connectivity > 0
    x = np.random.default_rng(0).normal(size=n)
    # eq. (36): sum_ij a_ij (x_i - x_j)^2 = 2 x^T L x
    lhs = sum(g.adjacency[i, j] * (x[i] - x[j]) ** 2 for i in range(n) for j in range(n))
    np.testing.assert_allclose(lhs, 2 * x @ L @ x, rtol=1e-12)


def test_path3_is_the_papers_fig4():
    g = G.path(3)
    np.testing.assert_array_equal(g.laplacian, [[1, -1, 0], [-1, 2, -1], [0, -1, 1]])
    np.testing.assert_allclose(g.eigvals, [0, 1, 3], atol=1e-12)
    assert g.neighbour_ids(2) == [1, 3] and g.neighbour_ids(1) == [2]


@pytest.mark.parametrize("ae,ab", [(0.2, 100.0), (1.0, 1.0), (1e-3, 5.0)])
def test_resolvent_equals_inverse(ae, ab):
    for g in (G.path(3), ring(6)):
        direct = np.linalg.inv(ae * np.eye(g.n) + ab * g.laplacian)
        np.testing.assert_allclose(resolvent(g, ae, ab), direct, rtol=1e-10, atol=1e-12)
        # the 2N x 2N matrix of eq. (31) is the N x N one kron I2
        big = np.linalg.inv(ae * np.eye(2 * g.n) + ab * np.kron(g.laplacian, np.eye(2)))
        np.testing.assert_allclose(np.kron(resolvent(g, ae, ab), np.eye(2)), big, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize(
    "topo,match",
    [
        ({"agent_ids": [1, 2, 3], "edges": [1, 2]}, r"not connected.*\[3\]"),
        ({"agent_ids": [1, 2, 3], "adjacency": [0, 1, 0, 2, 0, 1, 0, 1, 0]}, "not symmetric"),
        ({"agent_ids": [1, 2, 3], "adjacency": [1, 1, 0, 1, 0, 1, 0, 1, 0]}, "self-loop at agent 1"),
        ({"agent_ids": [1, 2, 3], "edges": [1, 1, 1, 2, 2, 3]}, "self-loop 1-1"),
        ({"agent_ids": [1, 2, 3], "edges": [1, 2, 2, 1, 2, 3]}, "duplicate edge 1-2"),
        ({"agent_ids": [1, 2, 3], "edges": [1, 2, 2, 3], "weights": [1.0, -1.0]}, "weight -1.0"),
        ({"agent_ids": [1, 2, 3], "adjacency": [0, -1, 0, -1, 0, 1, 0, 1, 0]}, "negative"),
        ({"agent_ids": [1, 2, 3], "edges": [1, 2, 2, 4]}, "agent id 4 is not in agent_ids"),
        ({"agent_ids": [1, 2, 2], "edges": [1, 2]}, "duplicate ids"),
        ({"agent_ids": [1, 2, 3], "adjacency": [0, 1, 1, 0]}, "expected 3\\*3 = 9 numbers"),
        ({"agent_ids": [1], "adjacency": [0]}, "at least 2 agents"),
        ({"agent_ids": [1, 2], "edges": [1, 2], "wieghts": [1.0]}, "unknown key"),
        ({"agent_ids": [1, 2], "edges": [1, 2, 3]}, "pairs"),
        ({"agent_ids": [1, 2], "adjacency": [0, float("nan"), float("nan"), 0]}, "not finite"),
        ({"agent_ids": [1, 2], "edges": [1, 2], "adjacency": [0, 1, 1, 0]}, "exactly one"),
        ({"agent_ids": [1, 2], "edges": ["a", 2]}, "integer agent id"),
    ],
)
def test_bad_graphs_are_rejected(topo, match):
    with pytest.raises(GraphError, match=match):
        G.from_dict(topo)
