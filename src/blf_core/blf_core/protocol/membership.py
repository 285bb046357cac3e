"""Who is in the swarm: membership by max-consensus, the graph of the members, the departure remedy.

The paper assumes a fixed, connected graph of N agents. In the asynchronous modes
(``timing.mode`` async or realtime) agents may leave (their neighbours stop hearing them)
and join (a started agent asks in), and the graph may change at run time; this module
holds the rules, without any ROS, for the offline engine and the nodes alike.

Membership (:class:`Membership`) is an *epoch* per agent id of the topology: odd = in,
even = out. Every consensus row carries its sender's epoch vector; a receiver merges it
by the element-wise maximum (a max-consensus that floods over the remaining graph: a
change reaches every agent of a component within its diameter in ticks, and merging in
any order gives the same result):

- an agent whose newest message from a neighbour is older than ``timing.leave_after``
  raises that neighbour's epoch to the next even number (it has left);
- a started agent learns the epochs from its neighbours' rows and raises its own to the
  next odd number (it joins; a restarted agent is a new member, its old self has left);
- an agent that finds itself marked out (its neighbours took it for gone) rejoins the
  same way, with its filters reset.

Two concurrent detections of the same departure give the same epoch; members are
compared by (id, epoch), so a restart is a departure and a join.

The graph an agent controls with (:meth:`Membership.view`) is the topology restricted to
the connected component of the members that contains it: the arrays keep the topology's
size (message rows and filter states do not change length), the other agents are
isolated nodes of that graph, and the law's N (``kernels.P_NF``) is the component's size.
With isolated nodes M = (a_e I + a_b L)^-1 is block diagonal, so the rows of the
per-row filters of agents outside the component have zero inputs. When removing an
agent disconnects the graph, every component goes on as a swarm of its own (its own N,
its own consensus): docs/DERIVATIONS.md, "Leaving and joining".

The high-pass filters' sum of q is 0 over a connected graph (that is why l converges
to the mean of r); an agent d that leaves takes q_d with it, and the survivors would
converge to mean(r) - q_d / (N - 1) for ever. Worse, until d is found gone (leave_after)
its neighbours keep exchanging with its last row, and that flow into them is not returned
by anybody. ``timing.remedy`` (:func:`remap`):

- ``reset`` (default): every member sets its filter states to 0 when it moves to the new
  view. Rows are used only between agents of the same view, so every agent of the new
  view starts from q = 0 and the sum is 0 again exactly, whatever happened before; the
  price is a transient: each estimate restarts from its own r;
- ``absorb``: each neighbour j of d adds q_d a_jd / sum_k a_kd, with q_d from the last
  row it holds of d: it returns what d took, not the flow of the detection window;
- ``none``: nothing (the bias stays; for comparison).

A joining agent starts its filters at 0, which keeps the sum at 0; the rows of agents
outside the view are held at 0 for the same reason.

A change of the graph at run time (same agents, other edges or weights) is judged on the
plant side by :func:`judge_change`; an accepted one has the next topology version and takes
effect ``timing.switch_after`` after it is announced (:func:`topology_payload`); the filter
states are kept (the sum of q stays 0 on any symmetric graph): docs/DERIVATIONS.md.
"""

from dataclasses import dataclass

import numpy as np

from blf_core import kernels as kn
from blf_core.errors import ConfigError
from blf_core.model.graph import CONNECTIVITY_TOL, Graph, adjacency_components, same_agents

Q_SCALARS = (kn.S_QAB1, kn.S_QAE1, kn.S_QAB3, kn.S_QAE3)
"""The scalar filter states of an agent state vector (the a_b, a_e filters)."""
M_Q_SCALARS = (kn.M_QAB1, kn.M_QAE1, kn.M_QAB3, kn.M_QAE3)
"""The same states in a message row."""


def judge_change(new, members, dt, errors=None, gains=None, step="euler"):
    """Whether the running swarm may take topology *new* (a :class:`Graph`, maybe disconnected) now
    that *members* are in it: ``(lambda_2, '')`` if accepted, else ``(lambda_2, reason)``.

    Refused when the new graph is not connected over all its agents (lambda_2(L) = 0: the
    paper's standing assumption), when it is not connected over the current members (the
    change would split the swarm: unlike a departure, nothing forces it), when
    dt lambda_max(L) >= 2 with the paper's consensus *step* ``euler`` (the forward-Euler
    consensus filters would diverge; ``symmetric_implicit`` has no bound), or, given the
    true *errors* (e1 (N,), e3 (N, 2) in topology order, m) and *gains* (config gains), when
    the members would be outside the a_e barriers of Theorems 1-2 with the new Laplacian:
    E1^T L E1 < ke1^2 and E3^T (L kron I2) E3 < ke3^2 (the a_b barriers do not depend on the
    graph). lambda_2 is that of the whole new graph."""
    lam_all = new.algebraic_connectivity
    if lam_all <= CONNECTIVITY_TOL:
        comps = ", ".join(str([new.agent_ids[k] for k in c]) for c in adjacency_components(new.adjacency))
        return 0.0, f"the new graph is not connected (lambda_2 = {lam_all:.3g}); components: {comps}"
    lam, comps = connected(new, members)
    if len(comps) > 1:
        return lam_all, (
            f"the new graph would disconnect the members {sorted(members)} (lambda_2 of their "
            f"graph = {lam:.3g}); components: {', '.join(str(c) for c in comps)}"
        )
    if step == "euler" and dt * new.lambda_max >= 2.0:
        return lam_all, (
            f"dt * lambda_max(L) = {dt * new.lambda_max:.4g} >= 2 with the new graph: the discrete "
            "consensus filters would diverge"
        )
    if errors is not None:
        lap = component_graph(new, members).laplacian
        e1, e3 = (np.asarray(e, dtype=float) for e in errors)
        for name, v, kb in (
            ("E1^T L E1 < ke1^2", float(e1 @ lap @ e1), gains.ke1),
            ("E3^T (L kron I2) E3 < ke3^2", float(np.sum(e3 * (lap @ e3))), gains.ke3),
        ):
            if not v < kb * kb:
                return lam_all, f"{name} would not hold with the new graph: {v:.4g} >= {kb * kb:.4g}"
    return lam_all, ""


def topology_payload(graph, version, at_ns, source=""):
    """An accepted change as a JSON-able dict (the ROS topology topic carries it as JSON): the
    topology mapping, its *version* and the time *at_ns* it takes effect."""
    return {"version": int(version), "at_ns": int(at_ns), "source": str(source), "topology": graph.to_dict()}


def topology_of_payload(d, topology):
    """(Graph, version, at_ns) of a :func:`topology_payload`, checked against the run's *topology*
    (same agents and names); raises ConfigError naming what is wrong."""
    from blf_core.model.graph import from_dict

    try:
        g = from_dict(d["topology"], connected=False)
        version, at_ns = int(d["version"]), int(d["at_ns"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"topology change: malformed announcement ({type(exc).__name__}: {exc})") from None
    same_agents(g, topology, "topology change")
    return g, version, at_ns


@dataclass(frozen=True)
class View:
    """The swarm as one agent sees it: *graph* (the topology's ids, edges only inside the
    component), *members* (ids of the component, ascending), *key* (what two agents must share
    to use each other's rows: the topology version and the epochs)."""

    graph: Graph
    members: tuple
    key: tuple

    @property
    def n(self):
        """The law's N: the size of the component."""
        return len(self.members)


def sub_laplacian(topology, members):
    """The Laplacian (len(members) square) of *topology* restricted to *members*, in their order."""
    idx = [topology.index(a) for a in members]
    sub = topology.adjacency[np.ix_(idx, idx)]
    return np.diag(sub.sum(axis=1)) - sub


def component_graph(topology, members):
    """A :class:`Graph` over all ids of *topology* whose edges are those among *members*
    (the other agents isolated); not required to be connected."""
    idx = [topology.index(a) for a in members]
    a = np.zeros_like(topology.adjacency)
    a[np.ix_(idx, idx)] = topology.adjacency[np.ix_(idx, idx)]
    lap = np.diag(a.sum(axis=1)) - a
    w, v = np.linalg.eigh(lap)
    w[np.abs(w) < 1e-12] = 0.0
    return Graph(topology.agent_ids, a, lap, w, v, topology.names)


def components(topology, members):
    """The connected components (lists of ids, each ascending) of *topology* restricted to *members*."""
    ids = [a for a in topology.agent_ids if a in set(members)]
    idx = [topology.index(a) for a in ids]
    sub = topology.adjacency[np.ix_(idx, idx)]
    return [[ids[k] for k in c] for c in adjacency_components(sub)] if ids else []


def connected(topology, members):
    """(lambda_2 of *topology* restricted to *members*, the components): connected iff one component."""
    ids = [a for a in topology.agent_ids if a in set(members)]
    if len(ids) < 2:
        return float("inf"), [ids]
    lam = np.linalg.eigvalsh(sub_laplacian(topology, ids))
    comps = components(topology, ids)
    return float(lam[1]) if lam[1] > CONNECTIVITY_TOL else 0.0, comps


class Membership:
    """The epoch vector of the swarm as one agent (or the plant) knows it (module docstring).

    Parameters
    ----------
    topology : graph.Graph
        The run's topology: every agent that may ever be a member.
    initial : iterable of int, optional
        The members at t = 0 (epoch 1); the others start at 0 (out). None: nobody known yet
        (a started agent, which learns the epochs from its neighbours).
    """

    def __init__(self, topology, initial=None):
        self.topology = topology
        self.topology_version = 0
        self.ids = tuple(topology.agent_ids)
        self.index = {a: i for i, a in enumerate(self.ids)}
        self.epochs = np.zeros(len(self.ids), dtype=np.int64)
        for a in initial or ():
            self.epochs[self.index[a]] = 1

    def member(self, a):
        return bool(self.epochs[self.index[a]] % 2)

    def members(self):
        return [a for a in self.ids if self.member(a)]

    def merge(self, epochs):
        """Element-wise max with another epoch vector; returns whether anything changed."""
        e = np.asarray(epochs, dtype=np.int64)
        if e.shape != self.epochs.shape:
            return False
        if np.any(e > self.epochs):
            np.maximum(self.epochs, e, out=self.epochs)
            return True
        return False

    def leave(self, a):
        """Mark *a* out (next even epoch); returns whether it was in."""
        i = self.index[a]
        if self.epochs[i] % 2:
            self.epochs[i] += 1
            return True
        return False

    def join(self, a):
        """Mark *a* in as a new member (next odd epoch above any it had); returns the epoch."""
        i = self.index[a]
        self.epochs[i] += 1 if self.epochs[i] % 2 == 0 else 2
        return int(self.epochs[i])

    def set_topology(self, topology, version):
        """Take a new topology (same ids; judged by :func:`judge_change` before) of a higher *version*;
        returns whether it was taken."""
        if version <= self.topology_version:
            return False
        if tuple(topology.agent_ids) != self.ids:
            raise ConfigError(
                f"topology change: agent ids {list(topology.agent_ids)} differ from the run's "
                f"{list(self.ids)} (a change may add, remove or reweight edges only)"
            )
        self.topology, self.topology_version = topology, int(version)
        return True

    def key(self):
        """What two views must share for their agents to use each other's rows: (topology version,
        epochs); cheap, so that an agent can see whether anything changed without building its view."""
        return (self.topology_version, tuple(int(e) for e in self.epochs))

    def view(self, me):
        """The :class:`View` of agent *me* (module docstring); members () if *me* is not a member."""
        key = self.key()
        if not self.member(me):
            return View(component_graph(self.topology, []), (), key)
        comp = next(c for c in components(self.topology, self.members()) if me in c)
        return View(component_graph(self.topology, comp), tuple(comp), key)

    def views(self):
        """The components of the members, each as a :class:`View` (the plant side's truth)."""
        key = self.key()
        return [
            View(component_graph(self.topology, c), tuple(c), key) for c in components(self.topology, self.members())
        ]


def incarnations(view, epochs, ids):
    """{id: epoch} of the members of *view* (epochs in the order of *ids*)."""
    pos = {a: i for i, a in enumerate(ids)}
    return {a: int(epochs[pos[a]]) for a in view.members}


def remap(S, old, new, me, old_epochs, new_epochs, last_rows, remedy, ids):
    """Carry agent *me*'s state vector S (kernels.state_len, in place) from View *old* to *new*.

    *last_rows*: {id: the last message row held of that neighbour}; *old_epochs*,
    *new_epochs*: the epoch vectors of the two views, in the order of *ids*. Returns a dict
    of what was done: ``departed``, ``joined`` (ids), ``absorbed`` (the q added, per filter).
    """
    n = len(ids)
    pos = {a: i for i, a in enumerate(ids)}
    was = incarnations(old, old_epochs, ids)
    now = incarnations(new, new_epochs, ids)
    departed = sorted(a for a in was if now.get(a) != was[a])
    joined = sorted(a for a in now if was.get(a) != now[a])
    out = {"departed": departed, "joined": joined, "absorbed": {}}
    q2 = S[kn.S_QA2 : kn.S_QA2 + n]
    q4 = S[kn.S_QA2 + n : kn.S_QA2 + 3 * n].reshape(n, 2)
    if remedy == "reset" and (departed or joined):
        for c in Q_SCALARS:
            S[c] = 0.0
        S[kn.S_QA2 : kn.s_rows(n)] = 0.0  # the per-row states; their inputs of the last step stay
    elif remedy == "absorb":
        A = old.graph.adjacency
        i = pos[me]
        for d in departed:
            k = pos[d]
            row = last_rows.get(d)
            if row is None or A[i, k] <= 0 or d == me:
                continue
            share = A[i, k] / A[:, k].sum()
            for c, mc in zip(Q_SCALARS, M_Q_SCALARS):
                S[c] += share * row[mc]
            q2 += share * row[kn.M_QA2 : kn.M_QA2 + n]
            q4 += share * row[kn.M_QA2 + n : kn.M_QA2 + 3 * n].reshape(n, 2)
            out["absorbed"][d] = {"share": float(share), "q_ab1": float(share * row[kn.M_QAB1])}
    # rows of agents outside the new view (or new incarnations) start at 0 (module docstring)
    r2 = S[kn.s_rows(n) : kn.s_rows(n) + n]  # the own row inputs of the last step
    r4 = S[kn.s_rows(n) + n : kn.s_rows(n) + 3 * n].reshape(n, 2)
    for a in ids:
        if a not in now or a in joined:
            q2[pos[a]] = r2[pos[a]] = 0.0
            q4[pos[a]] = r4[pos[a]] = 0.0
    return out
