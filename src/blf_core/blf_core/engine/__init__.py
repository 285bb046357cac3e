"""Offline engine: the lockstep loop of a whole swarm in one process (``blf-run``).

The plant side runs :class:`StepSequence` (the same per-step sequence as the
simulator node) and :class:`blf_core.protocol.lockstep.PlantLockstep`; the controls come
from the centralized controller, a baseline, or the N distributed agents of a
:class:`distributed.Swarm`. The record it writes is :mod:`blf_core.record.store`'s.
"""
import sys
import time

import numpy as np

from blf_core.control import checker
from blf_core import kernels as kn
from blf_core.control.centralized import CentralizedController
from blf_core.control.baselines import BASELINES
from blf_core.control.distributed import Swarm, diag_row
from blf_core.model.dynamics import Plant
from blf_core.errors import BlfError, RunStopped
from blf_core.protocol.lockstep import PlantLockstep
from blf_core.record.store import Recorder, prepare_dir
from blf_core.protocol.stepping import StepSequence, truth_terms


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
            self.swarm = Swarm(scn.graph, scn.gains, scn.params, scn.trajectory, scn.dt, rows=scn.row_inputs)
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


def preflight(scn, out_dir, force, log, blf=True):
    """Before a run: the t = 0 barrier check (refused unless *force*; only recorded when not
    *blf*), then the output directory. Returns the checker's conditions."""
    conds = checker.check(scn)
    fail = checker.first_failure(conds) if blf else None
    if fail and not force:
        raise InfeasibleStart(f"refusing to run: {fail} (blf-check shows every barrier; --force runs anyway)")
    if fail:
        log(f"warning: {fail}; running anyway (--force)")
    prepare_dir(out_dir)
    return conds


class Outcome:
    """How an offline run's loop ended, as a context manager around it: ``completed`` if it left
    normally; a RunStopped or an interrupt (Ctrl-C, SIGTERM) is caught, logged and kept as
    ``reason``. Closes the progress bar *bar*, and times the loop (``wall``, s)."""

    def __init__(self, rec, log, bar=None):
        self.rec, self.log, self.bar = rec, log, bar
        self.completed, self.reason, self.wall = False, None, 0.0

    def __enter__(self):
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, typ, exc, _tb):
        self.wall = time.perf_counter() - self.t0
        if self.bar is not None:
            self.bar.close()
        if typ is None:
            self.completed = True
        elif issubclass(typ, RunStopped):
            self.reason = str(exc)
            self.log(f"run stopped: {self.reason}")
        elif issubclass(typ, KeyboardInterrupt):
            self.reason = f"interrupted (Ctrl-C or SIGTERM) at step {self.rec.rows}"
            self.log(self.reason)
        else:
            return False
        return True

    def write(self, out_dir, extra):
        """The record's end (Recorder.write); a record error other than the stop reason is logged."""
        m = self.rec.write(out_dir, self.completed, self.reason, extra)
        if m.get("record_error") and m["record_error"] != self.reason:
            self.log(f"run stopped: {m['record_error']}")        # the last rows did not fit
        return m


def progress_bar(show, total, desc):
    """A tqdm bar on stderr when *show* (None: for runs of 5000 steps or more), else None."""
    if not (show if show is not None else total >= 5000):
        return None
    from tqdm import tqdm
    return tqdm(total=total, unit="step", desc=desc, file=sys.stderr, mininterval=0.5, dynamic_ncols=True)


def run(scn, out_dir, progress=None, force=False, log=None):
    """Run a scenario offline and write its record into *out_dir*; returns metrics.

    The scenario's ``timing.mode`` picks the protocol: the lockstep here, or ``async``
    (:func:`blf_core.protocol.asynchronous.run`).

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
    """
    if scn.timing.mode == "async":
        from blf_core.protocol import asynchronous
        return asynchronous.run(scn, out_dir, progress=progress, force=force, log=log)
    if scn.timing.mode == "realtime":
        raise BlfError("timing.mode: 'realtime' is the ROS swarm's mode (blf-launch --timing realtime); offline, "
                       "the same protocol runs as 'async' (blf-run --timing async)")
    log = log or (lambda s: print(s, file=sys.stderr))
    blf = scn.mode not in BASELINES          # the baselines have no barriers: margins are only recorded
    conds = preflight(scn, out_dir, force, log, blf)
    ctrl = Controllers(scn)
    rec = Recorder(scn, out_dir, head={"engine": "offline"})     # written as the run goes (crash-consistent)
    seq = StepSequence(scn, Plant(scn.x0, scn.params), rec, check_barriers=blf)
    lockstep = PlantLockstep(rec.ids, scn.steps)
    K = scn.steps
    bar = progress_bar(progress, K, f"{scn.name} [{scn.mode}]")
    with Outcome(rec, log, bar) as end:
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
    wall = end.wall
    return end.write(out_dir, {"wall_time_s": wall, "barrier_check_t0": checker.as_records(conds),
                               "real_time_factor": (max(rec.rows - 1, 0) * scn.dt) / wall if wall > 0 else None})


__all__ = ["run", "Controllers", "StepSequence", "truth_terms", "InfeasibleStart"]
