"""The offline lockstep engine: the whole swarm in one process, step by step (``blf-run``).

The plant side runs :class:`blf_core.protocol.stepping.StepSequence` (the same per-step
sequence as the simulator node) and :class:`blf_core.protocol.lockstep.PlantLockstep`; the
controls come from the centralized controller, a baseline, or the N distributed agents of a
:class:`blf_core.control.distributed.Swarm`. The record it writes is
:mod:`blf_core.record.store`'s.
"""

import copy
import sys

import numpy as np

from blf_core import kernels as kn
from blf_core.control import checker
from blf_core.control.baselines import BASELINES
from blf_core.control.centralized import CentralizedController
from blf_core.control.distributed import Swarm, diag_row
from blf_core.engine.common import Outcome, preflight, progress_bar
from blf_core.engine.mission import MissionRunner
from blf_core.model.dynamics import Plant
from blf_core.model.plan import Plan
from blf_core.protocol.lockstep import PlantLockstep
from blf_core.protocol.stepping import StepSequence
from blf_core.record.store import Recorder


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
            self.swarm = Swarm(
                scn.graph, scn.gains, scn.params, scn.trajectory, scn.dt, rows=scn.row_inputs, control=scn.control
            )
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


def run(scn, out_dir, progress=None, force=False, log=None, mission=None):
    """Run a scenario offline in the lockstep and write its record into *out_dir*; returns metrics.

    Parameters
    ----------
    scn : config.Scenario
    out_dir : path
    progress : bool or None
        Show a progress bar on stderr (None: only for runs of 5000 steps or more).
    force : bool
        Run even if the t = 0 barrier check fails (the run then stops at the first
        barrier crossing, with the record kept).
    log : callable, optional
        Receives the run's warnings and stop reason as lines (default: stderr).
    mission : list of scenario.mission.Command, optional
        Commands to fly (engine.mission): the scenario's trajectory becomes the plan they change.
    """
    log = log or (lambda s: print(s, file=sys.stderr))
    blf = scn.mode not in BASELINES  # the baselines have no barriers: margins are only recorded
    if mission:
        scn = copy.copy(scn)
        scn.trajectory = Plan(scn.trajectory)
    conds = preflight(scn, out_dir, force, log, blf)
    ctrl = Controllers(scn)
    rec = Recorder(scn, out_dir, head={"engine": "offline"})  # written as the run goes (crash-consistent)
    seq = StepSequence(scn, Plant(scn.x0, scn.params, scn.ground), rec, check_barriers=blf)
    flight = MissionRunner(scn, mission, ctrl, out_dir, log) if mission else None
    lockstep = PlantLockstep(rec.ids, scn.steps)
    K = scn.steps
    bar = progress_bar(progress, K, f"{scn.name} [{scn.mode}]")
    with Outcome(rec, log, bar) as end:
        lockstep.start()
        while not lockstep.finished:
            k = lockstep.step
            if flight is not None:
                flight.before(k, seq)
            x = seq.begin(k)
            seq.observe(k)
            if flight is not None and flight.in_emergency(k):
                u, D = flight.fallback(x)
            else:
                u, D = ctrl(k, x, *seq.desired)
            lockstep.offer_all(k, u)  # every agent's control of step k is in: the step ends
            lockstep.take()
            seq.record(k, u, D)
            if k < K:
                seq.advance(u)
                if bar is not None:
                    bar.update(1)
    wall = end.wall
    extra = {
        "wall_time_s": wall,
        "barrier_check_t0": checker.as_records(conds),
        "real_time_factor": (max(rec.rows - 1, 0) * scn.dt) / wall if wall > 0 else None,
    }
    if flight is not None:
        flight.close()
        extra["mission"] = flight.summary()
    if scn.ground is not None:
        extra["ground"] = seq.plant.ground_summary(rec.ids)
    return end.write(out_dir, extra)
