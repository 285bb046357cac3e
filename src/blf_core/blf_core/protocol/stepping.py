"""The plant side's per-step sequence, shared by the offline engine and the simulator node.

:class:`StepSequence` is what happens to the plant at every step k, wherever the
swarm runs: check x_k, evaluate the desired values, compute the true (centralized)
margins and alphas and require them positive, record row k, integrate to x_{k+1}.
``blf-run`` (:func:`blf_core.engine.run`) and the simulator node
(``blf_sim.sim_node``) both drive it, so a run stops at the same step for the same
reason in both.
"""

import numpy as np

from blf_core import kernels as kn
from blf_core.model.dynamics import LIFTOFF_HEIGHT, check_state
from blf_core.control.laws import require_positive


def truth_terms(scn, step, x, pd=None, vd=None, gains=None):
    """True (centralized) margins and alpha values from the full state (an observer, not a controller).

    The margins of eqs. (23)/(34) and, where they are all positive, alpha_2 (19) and alpha_4 (31)
    with the true margins (kernels.truth; centralized.position_terms is the numpy form).
    pd, vd (N, 3): the desired positions and velocities of the step, evaluated if not given;
    gains: ``kernels.pack_gains(scn.gains)``, packed here if not given (StepSequence packs once).
    """
    G = scn.graph
    if pd is None:
        pd, vd, _ = scn.trajectory(step * scn.dt)
    a2, a4 = np.empty(G.n), np.empty((G.n, 2))
    ab1, ae1, ab3, ae3, ok = kn.truth(
        x, pd, vd, G.laplacian, G.eigvals, G.eigvecs, kn.pack_gains(scn.gains) if gains is None else gains, a2, a4
    )
    out = {"ab1": ab1, "ae1": ae1, "ab3": ab3, "ae3": ae3}
    if ok:
        out["alpha2"], out["alpha4"] = a2, a4
    return out


def component_arrays(scn, views):
    """What truth_of_views needs of each component of the swarm (blf_core.protocol.membership.View),
    computed once per change of the members: the agents' indices, the component's Laplacian
    and its eigen-decomposition."""
    G = scn.graph
    out = []
    for v in views:
        idx = np.array([G.index(a) for a in v.members])
        sub = np.ascontiguousarray(v.graph.laplacian[np.ix_(idx, idx)])
        lam, V = np.linalg.eigh(sub)
        out.append((idx, sub, lam, np.ascontiguousarray(V)))
    return out


def truth_of_views(scn, x, pd, vd, gains, comps):
    """truth_terms over the members only, per component of the swarm (*comps*: component_arrays):
    the margins are the smallest over the components (each component is a swarm of its own), the
    alphas those of each component's agents (NaN for agents in no component)."""
    G = scn.graph
    a2, a4 = np.full(G.n, np.nan), np.full((G.n, 2), np.nan)
    out = {"ab1": np.inf, "ae1": np.inf, "ab3": np.inf, "ae3": np.inf}
    all_ok = True
    for idx, sub, lam, V in comps:
        b2, b4 = np.empty(len(idx)), np.empty((len(idx), 2))
        r = kn.truth(
            np.ascontiguousarray(x[idx]),
            np.ascontiguousarray(pd[idx]),
            np.ascontiguousarray(vd[idx]),
            sub,
            lam,
            V,
            gains,
            b2,
            b4,
        )
        for name, val in zip(("ab1", "ae1", "ab3", "ae3"), r[:4]):
            out[name] = min(out[name], val)
        if r[4]:
            a2[idx], a4[idx] = b2, b4
        all_ok = all_ok and r[4]
    if comps and all_ok:
        out["alpha2"], out["alpha4"] = a2, a4
    return out


def check_truth(truth, step, t):
    for name in ("ab1", "ae1", "ab3", "ae3"):
        require_positive(name.replace("a", "a_", 1) + " (true)", truth[name], step, t, "swarm")


class StepSequence:
    """The plant side's per-step sequence, shared by the offline engine and the simulator node.

    For step k of a run:

    1. ``begin(k)``: the state x_k must be finite and non-singular (``check_state``);
       the desired values of t = k dt are evaluated once (with a ground plane, they say which
       agents' references rest on it: Plant.contact);
    2. ``observe(k)``: the true (centralized) margins and alphas of x_k
       (``truth_terms``); for the BLF modes every true margin must be positive;
    3. the controls of step k are computed (agents or controller);
    4. ``record(k, u, D)``: row k of the run record, with what the rotors make of u;
    5. ``advance(u)``: one RK4 step of the plant to x_{k+1} (rotors clipped to their limits).

    A check that fails raises :class:`RunStopped` before row k is recorded, so a
    run stopped at step k keeps rows 0..k-1 wherever it runs. The simulator node
    publishes the states of k + 1 between ``begin`` and ``observe`` (off the
    critical path of the lockstep); the checks and the record are the same.
    """

    def __init__(self, scn, plant, recorder, check_barriers=True):
        self.scn, self.plant, self.rec = scn, plant, recorder
        self.check_barriers = check_barriers
        self.gains = kn.pack_gains(scn.gains)
        self.desired = self.truth = None
        self._comps = None

    @property
    def views(self):
        """The swarm's components (blf_core.protocol.membership.View) when agents leave or join, else None
        (the whole graph); setting them prepares their arrays once (component_arrays)."""
        return self._views if self._comps is not None else None

    @views.setter
    def views(self, views):
        self._views = views
        self._comps = None if views is None else component_arrays(self.scn, views)

    def begin(self, k):
        x = self.plant.x
        check_state(x, k, k * self.scn.dt, self.rec.ids)
        self.truth = None
        self.desired = self.scn.trajectory(k * self.scn.dt)
        if self.plant.ground is not None:  # whose reference rests on the ground idles there (Plant.contact)
            pd, vd, _ = self.desired
            self.plant.rest = (pd[:, 2] <= self.plant.ground + LIFTOFF_HEIGHT) & (vd[:, 2] <= 0.0)
        return x

    def observe(self, k):
        pd, vd, _ = self.desired
        if self._comps is None:
            self.truth = truth_terms(self.scn, k, self.plant.x, pd, vd, self.gains)
        else:
            self.truth = truth_of_views(self.scn, self.plant.x, pd, vd, self.gains, self._comps)
        if self.check_barriers:
            check_truth(self.truth, k, k * self.scn.dt)
        return self.truth

    def record(self, k, u, D):
        pd, vd, _ = self.desired
        self.rec.add(k, self.plant.x, u, D, self.truth, pd, vd, self.plant.rotor_stats(u))

    def advance(self, u):
        self.plant.step(u, self.scn.dt)
