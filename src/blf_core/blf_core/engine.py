"""Offline engine: the lockstep loop of a whole swarm in one process (``blf-run``).

The plant side runs :class:`StepSequence` (the same per-step sequence as the
simulator node) and :class:`blf_core.protocol.PlantLockstep`; the controls come
from the centralized controller, a baseline, or the N distributed agents of a
:class:`distributed.Swarm`. The record it writes is :mod:`blf_core.record`'s.
"""
import sys
import time

import numpy as np

from . import checker
from . import kernels as kn
from .centralized import CentralizedController
from .baselines import BASELINES
from .distributed import Swarm, diag_row
from .dynamics import Plant, check_state
from .errors import BarrierViolation, BlfError, RunStopped
from .laws import require_positive
from .metrics import _clean
from .protocol import PlantLockstep
from .record import Recorder


def _packed_gains(scn):
    """kernels.pack_gains of the scenario's gains, packed once per scenario, not once per step."""
    K = scn.__dict__.get("_packed_gains")
    if K is None:
        K = scn.__dict__["_packed_gains"] = kn.pack_gains(scn.gains)
    return K


def truth_terms(scn, step, x, pd=None, vd=None):
    """True (centralized) margins and alpha values from the full state (an observer, not a controller).

    The margins of eqs. (23)/(34) and, where they are all positive, alpha_2 (19) and alpha_4 (31)
    with the true margins (kernels.truth; centralized.position_terms is the numpy form).
    pd, vd (N, 3): the desired positions and velocities of the step, evaluated if not given.
    """
    G = scn.graph
    if pd is None:
        pd, vd, _ = scn.trajectory(step * scn.dt)
    a2, a4 = np.empty(G.n), np.empty((G.n, 2))
    ab1, ae1, ab3, ae3, ok = kn.truth(x, pd, vd, G.laplacian, G.eigvals, G.eigvecs, _packed_gains(scn), a2, a4)
    out = {"ab1": ab1, "ae1": ae1, "ab3": ab3, "ae3": ae3}
    if ok:
        out["alpha2"], out["alpha4"] = a2, a4
    return out


def check_truth(truth, step, t):
    for name in ("ab1", "ae1", "ab3", "ae3"):
        require_positive(name.replace("a", "a_", 1) + " (true)", truth[name], step, t, "swarm")


class Controllers:
    """Step-k control of the whole swarm in *mode*: the centralized controller (or a
    baseline), or the N distributed agents of a :class:`distributed.Swarm`, which exchange
    message rows exactly as the ROS nodes exchange ConsensusState messages."""

    def __init__(self, scn):
        self.scn = scn
        self.D = np.zeros((scn.n, kn.D_LEN))
        self.swarm = self.central = None
        if scn.mode in BASELINES:
            self.central = BASELINES[scn.mode](scn.graph, scn.gains, scn.params, scn.trajectory, scn.dt)
        elif scn.mode == "centralized":
            self.central = CentralizedController(scn.graph, scn.gains, scn.params, scn.trajectory, scn.dt)
        else:
            self.swarm = Swarm(scn.graph, scn.gains, scn.params, scn.trajectory, scn.dt)
        self.agents = self.swarm.agents if self.swarm is not None else None

    def __call__(self, step, x, pd=None, vd=None, ad=None):
        """Controls (N, 4) and diagnostics (N, kernels.D_LEN) of step k; pd, vd, ad (N, 3) are the
        desired values of the step (evaluated if not given)."""
        if self.central is not None:
            u, d = self.central(step, x)
            return u, diag_row(d, self.D)
        if pd is None:
            pd, vd, ad = self.scn.trajectory(step * self.scn.dt)
        return self.swarm(step, x, pd, vd, ad)


class InfeasibleStart(BlfError):
    """The scenario starts outside a barrier (checker verdict) and was not forced."""


class StepSequence:
    """The plant side's per-step sequence, shared by the offline engine and the simulator node.

    For step k of a run:

    1. ``begin(k)``: the state x_k must be finite and non-singular (``check_state``);
       the desired values of t = k dt are evaluated once;
    2. ``observe(k)``: the true (centralized) margins and alphas of x_k
       (``truth_terms``); for the BLF modes every true margin must be positive;
    3. the controls of step k are computed (agents or controller);
    4. ``record(k, u, D)``: row k of the run record;
    5. ``advance(u)``: one RK4 step of the plant to x_{k+1}.

    A check that fails raises :class:`RunStopped` before row k is recorded, so a
    run stopped at step k keeps rows 0..k-1 wherever it runs. The simulator node
    publishes the states of k + 1 between ``begin`` and ``observe`` (off the
    critical path of the lockstep); the checks and the record are the same.
    """

    def __init__(self, scn, plant, recorder, check_barriers=True):
        self.scn, self.plant, self.rec = scn, plant, recorder
        self.check_barriers = check_barriers
        self.step = None
        self.desired = self.truth = None

    def begin(self, k):
        x = self.plant.x
        check_state(x, k, k * self.scn.dt, self.rec.ids)
        self.step, self.truth = k, None
        self.desired = self.scn.trajectory(k * self.scn.dt)
        return x

    def observe(self, k):
        pd, vd, _ = self.desired
        self.truth = truth_terms(self.scn, k, self.plant.x, pd, vd)
        if self.check_barriers:
            check_truth(self.truth, k, k * self.scn.dt)
        return self.truth

    def record(self, k, u, D):
        pd, vd, _ = self.desired
        self.rec.add(k, self.plant.x, u, D, self.truth, pd, vd)

    def advance(self, u):
        self.plant.step(u, self.scn.dt)


def run(scn, out_dir, progress=None, force=False, log=None):
    """Run a scenario offline and write its record into *out_dir*; returns metrics.

    Parameters
    ----------
    scn : config.Scenario
    out_dir : path
    progress : bool or None
        Show a progress bar on stderr (None: only for runs of 5000 steps or more).
    force : bool
        Run even if the t = 0 barrier check fails (the run then stops at the first
        barrier crossing, with the record kept).
    """
    log = log or (lambda s: print(s, file=sys.stderr))
    blf = scn.mode not in BASELINES          # the baselines have no barriers: margins are only recorded
    conds = checker.check(scn)
    fail = checker.first_failure(conds) if blf else None
    if fail and not force:
        raise InfeasibleStart(f"refusing to run: {fail} (blf-check shows every barrier; --force runs anyway)")
    if fail:
        log(f"warning: {fail}; running anyway (--force)")
    ctrl = Controllers(scn)
    rec = Recorder(scn)
    seq = StepSequence(scn, Plant(scn.x0, scn.params), rec, check_barriers=blf)
    lockstep = PlantLockstep(rec.ids, scn.steps)
    K = scn.steps
    show = progress if progress is not None else K >= 5000
    bar = None
    if show:
        from tqdm import tqdm
        bar = tqdm(total=K, unit="step", desc=f"{scn.name} [{scn.mode}]", file=sys.stderr, mininterval=0.5,
                   dynamic_ncols=True)
    completed, reason, t0 = False, None, time.perf_counter()
    try:
        lockstep.start()
        while not lockstep.finished:
            k = lockstep.step
            x = seq.begin(k)
            seq.observe(k)
            u, D = ctrl(k, x, *seq.desired)
            lockstep.offer_all(k, u)             # every agent's control of step k is in: the step ends
            lockstep.take()
            seq.record(k, u, D)
            if k < K:
                seq.advance(u)
                if bar is not None:
                    bar.update(1)
        completed = True
    except RunStopped as exc:
        reason = str(exc)
        log(f"run stopped: {reason}")
    except KeyboardInterrupt:
        reason = f"interrupted (Ctrl-C or SIGTERM) at step {rec.rows}"
        log(reason)
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    extra = {"wall_time_s": wall, "real_time_factor": (max(rec.rows - 1, 0) * scn.dt) / wall if wall > 0 else None,
             "engine": "offline", "barrier_check_t0": [c.__dict__ | {"ok": c.ok, "margin": c.margin}
                                                       for c in conds]}
    return rec.write(out_dir, completed, reason, _clean(extra))


__all__ = ["run", "Recorder", "Controllers", "StepSequence", "truth_terms", "InfeasibleStart", "BarrierViolation"]
