"""Offline engine: the lockstep loop in one process, and the run record.

The run record (a directory; docs/RUN_RECORD.md) is written by this engine and
by the ROS simulator node alike:

- ``config.yaml``      the resolved scenario (every default filled in)
- ``timeseries.csv``   one row per step k = 0..K (t = k dt): states, desired values,
                       controls, barrier margins, distributed estimates next to their
                       true centralized values; ``columns.json`` gives units and meaning
- ``metrics.json``     ``completed``, ``steps``, ``stop_reason``, RMSE, steady-state
                       error, settling time, minimum barrier margins, ...

Files are written under temporary names and renamed, so a directory never holds
a half-written file. A run stopped early (barrier, numerical fault, Ctrl-C)
still writes the rows recorded so far, with ``completed: false``.
"""
import json
import os
import pathlib
import sys
import time

import numpy as np
import yaml

from . import checker
from . import kernels as kn
from .centralized import CentralizedController
from .baselines import BASELINES
from .distributed import Swarm, diag_row
from .dynamics import Plant, check_state
from .errors import BarrierViolation, BlfError, RunStopped
from .laws import require_positive
from .metrics import _clean, summarize_table

STATE_COLS = [("x", "m"), ("y", "m"), ("z", "m"), ("vx", "m/s"), ("vy", "m/s"), ("vz", "m/s"),
              ("phi", "rad"), ("theta", "rad"), ("psi", "rad"), ("p", "rad/s"), ("q", "rad/s"), ("r", "rad/s")]
AGENT_COLS = STATE_COLS + [
    ("xd", "m"), ("yd", "m"), ("zd", "m"), ("vxd", "m/s"), ("vyd", "m/s"), ("vzd", "m/s"),
    ("phid", "rad"), ("thetad", "rad"), ("psid", "rad"),
    ("u1", "N"), ("tau_phi", "N m"), ("tau_theta", "N m"), ("tau_psi", "N m"),
    ("ab5", "rad^2"), ("saturated", "0/1"),
    ("ab1_est", "m^2"), ("ae1_est", "m^2"), ("ab3_est", "m^2"), ("ae3_est", "m^2"),
    ("alpha2", "m/s"), ("alpha2_true", "m/s"),
    ("alpha4x", "m/s"), ("alpha4x_true", "m/s"), ("alpha4y", "m/s"), ("alpha4y_true", "m/s"),
]
GLOBAL_COLS = [("t", "s"), ("step", "-"), ("ab1", "m^2"), ("ae1", "m^2"), ("ab3", "m^2"), ("ae3", "m^2")]
DESCRIPTIONS = {
    "t": "simulated time t = step * dt", "step": "lockstep index k",
    "ab1": "true a_b1 = kb1^2 - E1^T E1 (23)", "ae1": "true a_e1 = ke1^2 - E1^T L E1 (23)",
    "ab3": "true a_b3 = kb3^2 - E3^T E3 (34)", "ae3": "true a_e3 = ke3^2 - E3^T (L x I2) E3 (34)",
    "xd": "desired position", "vxd": "desired velocity", "phid": "desired roll from (41)",
    "thetad": "desired pitch from (41)", "psid": "desired yaw", "u1": "thrust",
    "tau_phi": "body torque (paper u2)", "tau_theta": "body torque (paper u3)", "tau_psi": "body torque (paper u4)",
    "ab5": "attitude margin kb5^2 - |e5|^2 (43)", "saturated": "1 where (41) was clipped to max_tilt",
    "ab1_est": "agent's estimate kb1^2 - N l_ab1 (distributed mode; the true value in centralized mode)",
    "ae1_est": "agent's estimate ke1^2 - (N/2) l_ae1", "ab3_est": "agent's estimate of a_b3",
    "ae3_est": "agent's estimate of a_e3", "alpha2": "alpha_2i used by the controller (19)/(37)",
    "alpha2_true": "alpha_2i of the centralized formula (19) with the true margins",
    "alpha4x": "alpha_4i x component used by the controller (31)/(40)", "alpha4x_true": "centralized alpha_4i x",
    "alpha4y": "alpha_4i y component used by the controller", "alpha4y_true": "centralized alpha_4i y",
}


DIAG_COLS = ["phid", "thetad", "psid", "ab5", "saturated", "ab1_est", "ae1_est", "ab3_est", "ae3_est",
             "alpha2", "alpha4x", "alpha4y"]
DIAG_SRC = np.array([kn.D_X5D, kn.D_X5D + 1, kn.D_X5D + 2, kn.D_AB5, kn.D_SAT, kn.D_AB1, kn.D_AE1, kn.D_AB3,
                     kn.D_AE3, kn.D_ALPHA2, kn.D_ALPHA4, kn.D_ALPHA4 + 1])
"""Where each of DIAG_COLS comes from in a diagnostics row (kernels.D_*)."""


def _atomic_write(path, text):
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


class Recorder:
    """Row buffer of a run, one row per step; knows how to write the record."""

    def __init__(self, scn):
        self.scn = scn
        self.ids = list(scn.graph.agent_ids)
        self.n = len(self.ids)
        self.cols = [c for c, _ in GLOBAL_COLS] + [f"{c}_{a}" for a in self.ids for c, _ in AGENT_COLS]
        self.units = dict(GLOBAL_COLS) | {f"{c}_{a}": u for a in self.ids for c, u in AGENT_COLS}
        self.na = len(AGENT_COLS)
        self.buf = np.full((scn.steps + 1, len(self.cols)), np.nan)
        self.rows = 0
        self.col = {c: k for k, c in enumerate([c for c, _ in AGENT_COLS])}
        self.diag_cols = np.array([self.col[c] for c in DIAG_COLS])

    def add(self, step, x, u, D, truth, pd=None, vd=None):
        """Record step k: state x (N, 12), control u (N, 4), diagnostics D (N, kernels.D_LEN),
        truth dict (truth_terms), and the desired pd, vd (N, 3) if known (else evaluated)."""
        scn = self.scn
        t = step * scn.dt
        row = self.buf[self.rows]
        row[0:6] = [t, step, truth["ab1"], truth["ae1"], truth["ab3"], truth["ae3"]]
        if pd is None:
            pd, vd, _ = scn.trajectory(t)
        blk = row[6:].reshape(self.n, self.na)
        blk[:, 0:12] = x
        blk[:, 12:15] = pd
        blk[:, 15:18] = vd
        blk[:, 21:25] = u
        blk[:, self.diag_cols] = D[:, DIAG_SRC]
        if "alpha2" in truth:
            c = self.col
            blk[:, c["alpha2_true"]] = truth["alpha2"]
            blk[:, c["alpha4x_true"]] = truth["alpha4"][:, 0]
            blk[:, c["alpha4y_true"]] = truth["alpha4"][:, 1]
        self.rows += 1

    def data(self):
        return self.buf[: self.rows]

    def column(self, name):
        return self.data()[:, self.cols.index(name)]

    def metrics(self):
        scn = self.scn
        return summarize_table(self.cols, self.data(), self.ids, scn.mode, scn.metrics["settling_tolerance"],
                               scn.metrics["steady_window"])

    def write(self, out_dir, completed, stop_reason=None, extra=None):
        """Write config.yaml, timeseries.csv, columns.json and metrics.json into out_dir."""
        out = pathlib.Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        scn = self.scn
        _atomic_write(out / "config.yaml", yaml.safe_dump(scn.resolved(), sort_keys=False))
        header = ",".join(self.cols)
        tmp = out / ".timeseries.csv.tmp"
        with open(tmp, "w") as f:
            f.write(header + "\n")
            np.savetxt(f, self.data(), delimiter=",", fmt="%.17g")
        os.replace(tmp, out / "timeseries.csv")
        cols = {c: {"unit": self.units[c], "description": DESCRIPTIONS.get(c.rsplit("_", 1)[0] if c not in
                                                                            DESCRIPTIONS else c, "")}
                for c in self.cols}
        _atomic_write(out / "columns.json", json.dumps(cols, indent=1))
        m = {"completed": bool(completed), "stop_reason": stop_reason, "mode": scn.mode, "scenario": scn.name,
             "agents": self.n, "dt": scn.dt, "steps": max(self.rows - 1, 0), "rows": self.rows,
             "t_final": float(self.column("t")[-1]) if self.rows else 0.0, "horizon": scn.horizon}
        m.update(self.metrics())
        m.update(extra or {})
        _atomic_write(out / "metrics.json", json.dumps(m, indent=2))
        return m


def truth_terms(scn, step, x, pd=None, vd=None):
    """True (centralized) margins and alpha values from the full state (an observer, not a controller).

    The margins of eqs. (23)/(34) and, where they are all positive, alpha_2 (19) and alpha_4 (31)
    with the true margins (kernels.truth; centralized.position_terms is the numpy form).
    pd, vd (N, 3): the desired positions and velocities of the step, evaluated if not given.
    """
    g, G = scn.gains, scn.graph
    if pd is None:
        pd, vd, _ = scn.trajectory(step * scn.dt)
    a2, a4 = np.empty(G.n), np.empty((G.n, 2))
    ab1, ae1, ab3, ae3, ok = kn.truth(x, pd, vd, G.laplacian, G.eigvals, G.eigvecs, kn.pack_gains(g), a2, a4)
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
    plant = Plant(scn.x0, scn.params)
    ctrl = Controllers(scn)
    rec = Recorder(scn)
    K, dt = scn.steps, scn.dt
    show = progress if progress is not None else K >= 5000
    bar = None
    if show:
        from tqdm import tqdm
        bar = tqdm(total=K, unit="step", desc=f"{scn.name} [{scn.mode}]", file=sys.stderr, mininterval=0.5,
                   dynamic_ncols=True)
    completed, reason, t0 = False, None, time.perf_counter()
    try:
        traj = scn.trajectory
        for k in range(K + 1):
            x = plant.x
            check_state(x, k, k * dt, rec.ids)
            pd, vd, ad = traj(k * dt)
            truth = truth_terms(scn, k, x, pd, vd)
            if blf:
                check_truth(truth, k, k * dt)
            u, D = ctrl(k, x, pd, vd, ad)
            rec.add(k, x, u, D, truth, pd, vd)
            if k < K:
                plant.step(u, dt)
                if bar is not None:
                    bar.update(1)
        completed = True
    except RunStopped as exc:
        reason = str(exc)
        log(f"run stopped: {reason}")
    except KeyboardInterrupt:
        reason = f"interrupted by the user at step {rec.rows}"
        log(reason)
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    extra = {"wall_time_s": wall, "real_time_factor": (max(rec.rows - 1, 0) * dt) / wall if wall > 0 else None,
             "engine": "offline", "barrier_check_t0": [c.__dict__ | {"ok": c.ok, "margin": c.margin}
                                                       for c in conds]}
    return rec.write(out_dir, completed, reason, _clean(extra))


__all__ = ["run", "Recorder", "Controllers", "truth_terms", "InfeasibleStart", "BarrierViolation"]
