"""Communication topology: a connected, undirected, weighted graph (paper Section II-A).

A topology is given either as an edge list (``edges``: flat list of id pairs,
optional ``weights``) or as a row-major adjacency matrix (``adjacency``: N*N
numbers), together with ``agent_ids``. Both forms fit the ROS 2 parameter YAML
format (flat lists only), e.g.::

    /**:
      ros__parameters:
        topology:
          agent_ids: [1, 2, 3]
          edges: [1, 2, 2, 3]
          weights: [1.0, 1.0]
          names: [cf1, cf2, cf3]     # optional; default agent_<id>

``names`` are the agents' ROS names: agent ``a`` publishes under ``/<name>/``
(``blf_ros.interface``). They do not enter the mathematics.
"""

import math
import re
from dataclasses import dataclass, field

import numpy as np

from blf_core.errors import ConfigError, GraphError, short_repr
from blf_core.limits import MAX_AGENT_ID, MAX_AGENTS, magnitude_problem

CONNECTIVITY_TOL = 1e-9


def _as_float_list(value, key):
    if not isinstance(value, (list, tuple)):
        raise GraphError(f"topology.{key}: expected a list of numbers, got {value!r}")
    out = []
    for k, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise GraphError(f"topology.{key}[{k}]: expected a number, got {short_repr(v)}")
        try:
            f = float(v)
        except OverflowError:  # an integer with hundreds of digits
            raise GraphError(f"topology.{key}[{k}]: must be a finite float64, got {short_repr(v)}") from None
        bad = magnitude_problem(f) if math.isfinite(f) else None
        if bad:
            raise GraphError(f"topology.{key}[{k}]: {bad}")
        out.append(f)
    return out


def _as_id_list(value, key):
    if not isinstance(value, (list, tuple)):
        raise GraphError(f"topology.{key}: expected a list of agent ids, got {short_repr(value)}")
    for k, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, int):
            raise GraphError(f"topology.{key}[{k}]: expected an integer agent id, got {short_repr(v)}")
        if not 0 <= v <= MAX_AGENT_ID:
            raise GraphError(f"topology.{key}[{k}]: agent id {v} outside 0..{MAX_AGENT_ID}")
    return list(value)


@dataclass(frozen=True)
class Graph:
    """A validated topology.

    Attributes
    ----------
    agent_ids : tuple of int
        Ids in array order (index i <-> agent_ids[i]).
    adjacency : ndarray, shape (N, N)
        Symmetric, non-negative, zero diagonal.
    laplacian : ndarray, shape (N, N)
        L = D - A (positive semi-definite, L 1 = 0).
    eigvals, eigvecs : ndarray
        L = V diag(lambda) V^T, used for the resolvent (a_e I + a_b L)^-1.
    names : tuple of str
        The agents' ROS names in array order (default ``agent_<id>``).
    """

    agent_ids: tuple
    adjacency: np.ndarray
    laplacian: np.ndarray = field(repr=False)
    eigvals: np.ndarray = field(repr=False)
    eigvecs: np.ndarray = field(repr=False)
    names: tuple = None

    def __post_init__(self):
        if self.names is None:
            object.__setattr__(self, "names", tuple(default_name(a) for a in self.agent_ids))

    def name(self, agent_id):
        """The ROS name of *agent_id* (its namespace: ``/<name>/state`` ...)."""
        return self.names[self.index(agent_id)]

    @property
    def n(self):
        return len(self.agent_ids)

    @property
    def algebraic_connectivity(self):
        """lambda_2(L): > 0 iff the graph is connected."""
        # kept although only the tests read it: the consensus filters' convergence rate (reference.py)
        return float(self.eigvals[1]) if self.n > 1 else 0.0

    @property
    def lambda_max(self):
        return float(self.eigvals[-1])

    def index(self, agent_id):
        try:
            return self.agent_ids.index(agent_id)
        except ValueError:
            raise GraphError(f"agent id {agent_id!r} is not in topology.agent_ids {list(self.agent_ids)}") from None

    def neighbours(self, i):
        """Array indices j with a_ij > 0, ascending."""
        return np.flatnonzero(self.adjacency[i] > 0)

    def neighbour_ids(self, agent_id):
        """Ids of the neighbours of *agent_id*, ascending by index (whose messages it reads)."""
        i = self.index(agent_id)
        return [self.agent_ids[j] for j in self.neighbours(i)]

    def edges(self):
        """Undirected edges (i < j) as index pairs with their weights."""
        iu, ju = np.nonzero(np.triu(self.adjacency, 1))
        return [(int(i), int(j), float(self.adjacency[i, j])) for i, j in zip(iu, ju)]

    def apply_resolvent(self, a_e, a_b, X):
        """(a_e I + a_b L)^-1 X without forming the matrix: V ((V^T X) / (a_e + a_b lambda)).

        X has shape (N,) or (N, m) (m columns, e.g. the x and y of eq. 31's kron I2 form); O(N^2 m).
        """
        d = a_e + a_b * self.eigvals
        Y = self.eigvecs.T @ X
        return self.eigvecs @ (Y / (d if np.ndim(X) == 1 else d[:, None]))

    def to_dict(self):
        """The topology mapping (``from_dict`` of it gives this graph); ``names`` only where not the default."""
        e = self.edges()
        d = {
            "agent_ids": list(self.agent_ids),
            "edges": [self.agent_ids[k] for i, j, _ in e for k in (i, j)],
            "weights": [w for _, _, w in e],
        }
        if self.names != tuple(default_name(a) for a in self.agent_ids):
            d["names"] = list(self.names)
        return d


def default_name(agent_id):
    """The ROS name of an agent whose topology gives none: ``agent_<id>``."""
    return f"agent_{agent_id}"


NAME_RE = re.compile(r"[A-Za-z][A-Za-z0-9_]*")


def _as_names(value, ids):
    """Validate ``topology.names``: one ROS name token per agent id, unique."""
    if not isinstance(value, (list, tuple)):
        raise GraphError(f"topology.names: expected a list of names, got {short_repr(value)}")
    if len(value) != len(ids):
        raise GraphError(f"topology.names: {len(value)} names for {len(ids)} agent ids {list(ids)}")
    for k, v in enumerate(value):
        if not isinstance(v, str) or not NAME_RE.fullmatch(v) or "__" in v or len(v) > 100:
            raise GraphError(
                f"topology.names[{k}]: {short_repr(v)} is not a ROS name (a letter, then letters, "
                "digits and single underscores; at most 100 characters)"
            )
    dup = sorted({v for v in value if list(value).count(v) > 1})
    if dup:
        raise GraphError(f"topology.names: duplicate names {dup}")
    return tuple(value)


def from_adjacency(adjacency, agent_ids=None, names=None, connected=True):
    """Validate an adjacency matrix and build a :class:`Graph` (*names*: see ``topology.names``;
    *connected* False: a disconnected graph is accepted, for a change that is judged later,
    blf_core.protocol.membership.judge_change).

    Raises
    ------
    GraphError
        Not square, not symmetric, non-zero diagonal, negative or non-finite
        weights, fewer than 2 agents, duplicate ids, or not connected.
    """
    a = np.array(adjacency, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise GraphError(f"topology.adjacency: must be a square matrix, got shape {a.shape}")
    n = a.shape[0]
    if n < 2:
        raise GraphError(f"topology: at least 2 agents are needed, got {n}")
    if agent_ids is None:
        agent_ids = list(range(1, n + 1))
    agent_ids = tuple(agent_ids)
    if len(agent_ids) != n:
        raise GraphError(f"topology.agent_ids: {len(agent_ids)} ids for a {n}x{n} adjacency matrix")
    if len(set(agent_ids)) != n:
        dup = sorted({x for x in agent_ids if agent_ids.count(x) > 1})
        raise GraphError(f"topology.agent_ids: duplicate ids {dup}")
    if any(i < 0 for i in agent_ids):
        raise GraphError(f"topology.agent_ids: ids must be >= 0, got {list(agent_ids)}")
    if not np.all(np.isfinite(a)):
        i, j = np.argwhere(~np.isfinite(a))[0]
        raise GraphError(f"topology: weight a[{agent_ids[i]},{agent_ids[j]}] is not finite ({a[i, j]})")
    if np.any(a < 0):
        i, j = np.argwhere(a < 0)[0]
        raise GraphError(f"topology: weight a[{agent_ids[i]},{agent_ids[j]}] = {a[i, j]} is negative")
    diag = np.flatnonzero(np.diag(a))
    if diag.size:
        i = diag[0]
        raise GraphError(f"topology: self-loop at agent {agent_ids[i]} (a[{agent_ids[i]},{agent_ids[i]}] = {a[i, i]})")
    asym = np.argwhere(np.abs(a - a.T) > 1e-12 * max(1.0, np.abs(a).max()))
    if asym.size:
        i, j = asym[0]
        raise GraphError(
            f"topology: not symmetric: a[{agent_ids[i]},{agent_ids[j]}] = {a[i, j]} but "
            f"a[{agent_ids[j]},{agent_ids[i]}] = {a[j, i]} (the graph must be undirected)"
        )
    lap = np.diag(a.sum(axis=1)) - a
    w, v = np.linalg.eigh(lap)
    w[0] = 0.0 if abs(w[0]) < 1e-12 else w[0]
    if connected and w[1] <= CONNECTIVITY_TOL:
        comps = adjacency_components(a)
        raise GraphError(
            f"topology: not connected (algebraic connectivity {w[1]:.3g}); components: "
            + ", ".join(str([agent_ids[k] for k in c]) for c in comps)
        )
    return Graph(agent_ids, a, lap, w, v, None if names is None else _as_names(names, agent_ids))


def adjacency_components(a):
    n = a.shape[0]
    seen, comps = set(), []
    for s in range(n):
        if s in seen:
            continue
        stack, comp = [s], []
        seen.add(s)
        while stack:
            u = stack.pop()
            comp.append(u)
            for v in np.flatnonzero(a[u] > 0):
                if v not in seen:
                    seen.add(int(v))
                    stack.append(int(v))
        comps.append(sorted(comp))
    return comps


TOPOLOGY_KEYS = {"agent_ids", "edges", "weights", "adjacency", "names"}


def from_dict(d, connected=True):
    """Build a :class:`Graph` from the ``topology`` mapping (see module docstring; *connected*:
    :func:`from_adjacency`)."""
    if not isinstance(d, dict):
        raise GraphError(f"topology: expected a mapping, got {type(d).__name__}")
    unknown = set(d) - TOPOLOGY_KEYS
    if unknown:
        raise GraphError(f"topology: unknown key(s) {sorted(unknown)}; allowed: {sorted(TOPOLOGY_KEYS)}")
    if "agent_ids" not in d:
        raise GraphError("topology: missing key 'agent_ids'")
    ids = _as_id_list(d["agent_ids"], "agent_ids")
    n = len(ids)
    if n > MAX_AGENTS:
        raise GraphError(f"topology.agent_ids: {n} agents, more than the {MAX_AGENTS} supported")
    if ("edges" in d) == ("adjacency" in d):
        raise GraphError("topology: give exactly one of 'edges' or 'adjacency'")
    if "adjacency" in d:
        if "weights" in d:
            raise GraphError("topology: 'weights' goes with 'edges', not with 'adjacency'")
        flat = _as_float_list(d["adjacency"], "adjacency")
        if len(flat) != n * n:
            raise GraphError(
                f"topology.adjacency: expected {n}*{n} = {n * n} numbers (row-major) for {n} agents, got {len(flat)}"
            )
        return from_adjacency(np.reshape(flat, (n, n)), ids, d.get("names"), connected)
    flat = _as_id_list(d["edges"], "edges")
    if len(flat) % 2:
        raise GraphError(f"topology.edges: expected pairs of agent ids (even length), got {len(flat)} ids")
    pairs = [(flat[k], flat[k + 1]) for k in range(0, len(flat), 2)]
    weights = _as_float_list(d.get("weights", [1.0] * len(pairs)), "weights")
    if len(weights) != len(pairs):
        raise GraphError(f"topology.weights: {len(weights)} weights for {len(pairs)} edges")
    if len(set(ids)) != n:
        dup = sorted({x for x in ids if ids.count(x) > 1})
        raise GraphError(f"topology.agent_ids: duplicate ids {dup}")
    pos = {a: k for k, a in enumerate(ids)}
    a = np.zeros((n, n))
    seen = set()
    for (u, v), w in zip(pairs, weights):
        for x in (u, v):
            if x not in pos:
                raise GraphError(f"topology.edges: agent id {x} is not in agent_ids {ids}")
        if u == v:
            raise GraphError(f"topology.edges: self-loop {u}-{v}")
        key = (min(u, v), max(u, v))
        if key in seen:
            raise GraphError(f"topology.edges: duplicate edge {key[0]}-{key[1]}")
        seen.add(key)
        if not np.isfinite(w) or w <= 0:
            raise GraphError(f"topology.weights: edge {u}-{v} has weight {w}; weights must be finite and > 0")
        a[pos[u], pos[v]] = a[pos[v], pos[u]] = w
    return from_adjacency(a, ids, d.get("names"), connected)


def path(n):
    """Path graph 1-2-...-n with unit weights (the paper's Fig. 4 for n = 3)."""
    a = np.zeros((n, n))
    for i in range(n - 1):
        a[i, i + 1] = a[i + 1, i] = 1.0
    return from_adjacency(a)


def same_agents(g, topology, where):
    """Refuse graph *g* unless it has the agents and names of *topology* (a change may add,
    remove or reweight edges only); ConfigError starting with *where*."""
    if g.agent_ids != topology.agent_ids or g.names != topology.names:
        raise ConfigError(
            f"{where}: agents {list(g.agent_ids)} (names {list(g.names)}) are not the run's "
            f"{list(topology.agent_ids)} ({list(topology.names)}): a topology change may add, "
            "remove or reweight edges only"
        )
