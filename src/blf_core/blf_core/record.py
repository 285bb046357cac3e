"""The run record: its column schema, its writer (:class:`Recorder`) and its reader (:class:`Record`).

A run record is a directory (docs/RUN_RECORD.md), written by the offline engine
and by the ROS simulator node alike:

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

import numpy as np
import yaml

from . import kernels as kn
from .errors import BlfError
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
    "x": "position x (world frame)", "y": "position y (world frame)", "z": "altitude z (world frame, up)",
    "vx": "velocity x (world frame)", "vy": "velocity y (world frame)", "vz": "velocity z (world frame)",
    "phi": "roll (Z-Y-X Euler)", "theta": "pitch (Z-Y-X Euler)", "psi": "yaw (Z-Y-X Euler)",
    "p": "body rate about the body x axis", "q": "body rate about the body y axis",
    "r": "body rate about the body z axis",
    "yd": "desired position y", "zd": "desired altitude z", "vyd": "desired velocity y", "vzd": "desired velocity z",
    "ab1": "true a_b1 = kb1^2 - E1^T E1 (23)", "ae1": "true a_e1 = ke1^2 - E1^T L E1 (23)",
    "ab3": "true a_b3 = kb3^2 - E3^T E3 (34)", "ae3": "true a_e3 = ke3^2 - E3^T (L x I2) E3 (34)",
    "xd": "desired position x", "vxd": "desired velocity x", "phid": "desired roll from (41)",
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


def prepare_dir(out_dir, what="--out"):
    """Create the run directory and prove it writable, before a run is computed.

    Raises
    ------
    BlfError
        Naming the path and the system's reason (not a directory, read-only, no space, ...).
    """
    out = pathlib.Path(out_dir)
    try:
        if out.exists() and not out.is_dir():
            raise BlfError(f"{what} {out}: exists and is not a directory")
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".blf-write-probe"
        probe.write_bytes(b"0" * 4096)
        probe.unlink()
    except OSError as exc:
        raise BlfError(f"{what} {out}: cannot write the run record there: {exc.strerror or exc}") from None
    return out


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
        m.update(_clean(extra or {}))            # plain JSON: no numpy scalars, NaN or inf
        _atomic_write(out / "metrics.json", json.dumps(m, indent=2))
        return m


class Record:
    """A run record read back from its directory."""

    def __init__(self, run_dir):
        d = pathlib.Path(run_dir)
        for f in ("config.yaml", "timeseries.csv", "metrics.json"):
            if not (d / f).is_file():
                raise BlfError(f"{d}: not a run record (missing {f})")
        self.dir = d
        self.config = yaml.safe_load((d / "config.yaml").read_text())
        self.metrics = json.loads((d / "metrics.json").read_text())
        with open(d / "timeseries.csv") as f:
            self.cols = f.readline().strip().split(",")
        data = np.loadtxt(d / "timeseries.csv", delimiter=",", skiprows=1, ndmin=2)
        self.data = data.reshape(-1, len(self.cols))
        self.idx = {c: k for k, c in enumerate(self.cols)}
        self.ids = self.config["topology"]["agent_ids"]
        self.t = self.col("t")

    def col(self, name):
        return self.data[:, self.idx[name]]

    def agent(self, name):
        """(T, N) of a per-agent column."""
        return np.stack([self.col(f"{name}_{a}") for a in self.ids], axis=1)
