"""High-pass consensus filter, paper eqs. (1)-(2), in the discrete form every agent runs.

Node i, forward Euler over the control step dt (q_i(0) = 0)::

    qdot_i = sum_j a_ij (q_j - q_i) + sum_j a_ij (r_j - r_i)        (1)
    q_i(k+1) = q_i(k) + dt qdot_i(k),     l_i(k) = q_i(k) + r_i(k)

For a connected undirected graph, sum_i q_i stays 0, so at a fixed point
l_i = mean_j r_j; for slowly varying inputs l_i tracks the mean with an error of
order |rdot| / lambda_2(L). The Euler step is stable for dt lambda_max(L) < 2.
"""
import numpy as np


def node_rate(w, q_i, q_j, r_i, r_j):
    """qdot_i of eq. (1) at one node.

    Parameters
    ----------
    w : sequence (deg,)
        Weights a_ij of the neighbours.
    q_i, r_i : float or ndarray (m,)
        Own state and input.
    q_j, r_j : sequence (deg,) or ndarray (deg, m)
        Neighbours' states and inputs, rows in the order of *w*.
    """
    if isinstance(q_i, float) and isinstance(r_i, float):   # scalar filters (np.float64 too): no arrays
        return (sum(a * (q - q_i) for a, q in zip(w, q_j))
                + sum(a * (r - r_i) for a, r in zip(w, r_j)))
    w = np.asarray(w)
    return w @ (np.asarray(q_j) - q_i) + w @ (np.asarray(r_j) - r_i)


class NetworkFilter:
    """The whole network's filter (eq. 2) at once: a reference for tests and studies.

    ``q(k+1) = q(k) - dt (L q(k) + L r(k))``, ``l = q + r``; q, r of shape (N,) or (N, m).
    """

    def __init__(self, graph, dt, shape):
        self.L = graph.laplacian
        self.dt = float(dt)
        self.q = np.zeros(shape)

    def step(self, r):
        """Output l(k) for inputs r(k), then advance q to k+1."""
        r = np.asarray(r, dtype=float)
        out = self.q + r
        self.q = self.q - self.dt * (self.L @ self.q + self.L @ r)
        return out
