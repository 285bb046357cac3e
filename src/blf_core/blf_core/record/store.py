"""The run record: its column schema, its writer (:class:`Recorder`) and its reader (:class:`Record`).

A run record is a directory (docs/RUN_RECORD.md), written by the offline engine
and by the ROS simulator node alike:

- ``config.yaml``      the resolved scenario (every default filled in)
- ``timeseries.csv``   one row per step k = 0..K (t = k dt): states, desired values,
                       controls, barrier margins, distributed estimates next to their
                       true centralized values; ``columns.json`` gives units and meaning
- ``metrics.json``     ``completed``, ``steps``, ``stop_reason``, RMSE, steady-state
                       error, settling time, minimum barrier margins, ...

The record is written as the run goes, crash-consistent:

- at the start, ``config.yaml`` and ``columns.json`` (renamed into place whole),
  the CSV header, and a ``metrics.json`` that says ``completed: false``,
  ``in_progress: true`` and the writer's pid (what a reader finds if the writer
  is killed);
- rows are appended to ``timeseries.csv`` and flushed to the operating system at
  least every :data:`FLUSH_INTERVAL` s of wall time, whole lines in one write: a
  killed writer leaves every row up to its last flush (and at most one partial
  last line, which :class:`Record` ignores);
- at the end, the last rows and the final ``metrics.json`` (renamed into place).
  A run stopped early (barrier, numerical fault, Ctrl-C) ends the same way with
  ``completed: false`` and its reason.

``rebuild_metrics`` completes the metrics of a record whose writer was killed
(the launcher does so, and ``blf-report``). A full disk ends the run with
:class:`RecordWriteError` naming the path: the rows written so far stay (the CSV
is cut back to its last whole row) and the final metrics go into the space the
first ``metrics.json`` reserved.
"""

import io
import json
import os
import shutil
import pathlib
import time

import numpy as np
import yaml

from blf_core import kernels as kn
from blf_core.errors import BlfError, RunStopped
from blf_core.record.metrics import count_crossing, json_clean, summarize_table

FLUSH_INTERVAL = 1.0
"""s of wall time between two flushes of the recorded rows to disk (at most)."""
METRICS_RESERVE = 16384
"""Bytes the first metrics.json occupies at least (padded with spaces), so that the final
metrics can still be written in place when the disk is full (metrics_reserve adds room for
the agents and the fault schedule)."""
RESERVE_PER_AGENT = 1024
RESERVE_PER_FAULT = 2048


def metrics_reserve(scn):
    """Bytes the first metrics.json of *scn* reserves: METRICS_RESERVE, plus RESERVE_PER_AGENT per
    agent (the per-agent timing and membership entries) and RESERVE_PER_FAULT per scheduled fault
    (its entry, the membership change and the events it causes), so that on a full disk the
    final metrics keep what happened to the swarm (write_metrics)."""
    timing = getattr(scn, "timing", None)
    faults = len(timing.faults) if timing is not None else 0
    return METRICS_RESERVE + RESERVE_PER_AGENT * len(scn.graph.agent_ids) + RESERVE_PER_FAULT * faults


IN_PROGRESS = (
    "the run is in progress, or its writer (pid {pid}) stopped before the run ended (killed, or the "
    "machine went down); rows up to its last flush are kept: blf-report DIR completes these metrics"
)


class RecordWriteError(RunStopped):
    """The run record cannot be written (disk full, I/O error): the run stops, the rows so far are kept."""


STATE_COLS = [
    ("x", "m"),
    ("y", "m"),
    ("z", "m"),
    ("vx", "m/s"),
    ("vy", "m/s"),
    ("vz", "m/s"),
    ("phi", "rad"),
    ("theta", "rad"),
    ("psi", "rad"),
    ("p", "rad/s"),
    ("q", "rad/s"),
    ("r", "rad/s"),
]
AGENT_COLS = STATE_COLS + [
    ("xd", "m"),
    ("yd", "m"),
    ("zd", "m"),
    ("vxd", "m/s"),
    ("vyd", "m/s"),
    ("vzd", "m/s"),
    ("phid", "rad"),
    ("thetad", "rad"),
    ("psid", "rad"),
    ("u1", "N"),
    ("tau_phi", "N m"),
    ("tau_theta", "N m"),
    ("tau_psi", "N m"),
    ("ab5", "rad^2"),
    ("saturated", "0/1"),
    ("ab1_est", "m^2"),
    ("ae1_est", "m^2"),
    ("ab3_est", "m^2"),
    ("ae3_est", "m^2"),
    ("alpha2", "m/s"),
    ("alpha2_true", "m/s"),
    ("alpha4x", "m/s"),
    ("alpha4x_true", "m/s"),
    ("alpha4y", "m/s"),
    ("alpha4y_true", "m/s"),
    ("rotors_clipped", "0..4"),
    ("rotor_max", "N"),
    ("rotor_min", "N"),
]
GLOBAL_COLS = [("t", "s"), ("step", "-"), ("ab1", "m^2"), ("ae1", "m^2"), ("ab3", "m^2"), ("ae3", "m^2")]
DESCRIPTIONS = {
    "t": "simulated time t = step * dt",
    "step": "lockstep index k",
    "x": "position x (world frame)",
    "y": "position y (world frame)",
    "z": "altitude z (world frame, up)",
    "vx": "velocity x (world frame)",
    "vy": "velocity y (world frame)",
    "vz": "velocity z (world frame)",
    "phi": "roll (Z-Y-X Euler)",
    "theta": "pitch (Z-Y-X Euler)",
    "psi": "yaw (Z-Y-X Euler)",
    "p": "body rate about the body x axis",
    "q": "body rate about the body y axis",
    "r": "body rate about the body z axis",
    "yd": "desired position y",
    "zd": "desired altitude z",
    "vyd": "desired velocity y",
    "vzd": "desired velocity z",
    "ab1": "true a_b1 = kb1^2 - E1^T E1 (23)",
    "ae1": "true a_e1 = ke1^2 - E1^T L E1 (23)",
    "ab3": "true a_b3 = kb3^2 - E3^T E3 (34)",
    "ae3": "true a_e3 = ke3^2 - E3^T (L x I2) E3 (34)",
    "xd": "desired position x",
    "vxd": "desired velocity x",
    "phid": "desired roll from (41)",
    "thetad": "desired pitch from (41)",
    "psid": "desired yaw",
    "u1": "thrust",
    "tau_phi": "body torque (paper u2)",
    "tau_theta": "body torque (paper u3)",
    "tau_psi": "body torque (paper u4)",
    "ab5": "attitude margin kb5^2 - |e5|^2 (43)",
    "saturated": "1 where (41) was clipped to max_tilt",
    "ab1_est": "agent's estimate kb1^2 - N l_ab1 (distributed mode; the true value in centralized mode)",
    "ae1_est": "agent's estimate ke1^2 - (N/2) l_ae1",
    "ab3_est": "agent's estimate of a_b3",
    "ae3_est": "agent's estimate of a_e3",
    "alpha2": "alpha_2i used by the controller (19)/(37)",
    "alpha2_true": "alpha_2i of the centralized formula (19) with the true margins",
    "alpha4x": "alpha_4i x component used by the controller (31)/(40)",
    "alpha4x_true": "centralized alpha_4i x",
    "alpha4y": "alpha_4i y component used by the controller",
    "alpha4y_true": "centralized alpha_4i y",
    "rotors_clipped": "rotors whose commanded thrust the plant clipped to [0, max_rotor_thrust]",
    "rotor_max": "largest commanded rotor thrust (the control through the mixer)",
    "rotor_min": "smallest commanded rotor thrust (negative: a pull no rotor makes)",
}


DIAG_COLS = [
    "phid",
    "thetad",
    "psid",
    "ab5",
    "saturated",
    "ab1_est",
    "ae1_est",
    "ab3_est",
    "ae3_est",
    "alpha2",
    "alpha4x",
    "alpha4y",
]
DIAG_SRC = np.array(
    [
        kn.D_X5D,
        kn.D_X5D + 1,
        kn.D_X5D + 2,
        kn.D_AB5,
        kn.D_SAT,
        kn.D_AB1,
        kn.D_AE1,
        kn.D_AB3,
        kn.D_AE3,
        kn.D_ALPHA2,
        kn.D_ALPHA4,
        kn.D_ALPHA4 + 1,
    ]
)
"""Where each of DIAG_COLS comes from in a diagnostics row (kernels.D_*)."""


def atomic_write(path, text):
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)
        raise


def _why(exc):
    return exc.strerror or str(exc)


def prepare_dir(out_dir, what="--out"):
    """Create the run directory and prove it writable, before a run is computed.

    Raises
    ------
    BlfError
        Naming the path and the system's reason (not a directory, read-only, no space, ...).
    """
    if str(out_dir).strip() == "":
        raise BlfError(f"{what}: an empty path (give a directory)")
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


RECORD_NAMES = (
    "config.yaml",
    "columns.json",
    "timeseries.csv",
    "metrics.json",
    "ticks.csv",
    "mission.yaml",
    "commands.jsonl",
    "report.md",
    "figures",
)
"""What a run record of blf-run holds (what ``blf-run --force`` replaces in a non-empty --out)."""


def claim_dir(text, *, force, outputs, resume=False, hint="--force replaces what is there", what="--out", create=True):
    """The rule of an output directory: new or empty, or non-empty only with *resume* (go on with
    what it holds) or *force* (the names in *outputs* there are removed first; other files stay).

    Checked before anything is computed or written; on a refusal nothing is touched. With
    *create* False the directory is not made here (the engine makes it after its own checks).

    Returns
    -------
    (pathlib.Path, bool)
        The directory, created and proven writable (:func:`prepare_dir`) unless not *create*,
        and whether it held something to resume.

    Raises
    ------
    BlfError
        An empty path, a file, both *resume* and *force*, a non-empty directory without either
        (the message ends with *hint*), a directory that cannot be written.
    """
    if not str(text).strip():
        raise BlfError(f"{what}: an empty path (give a directory)")
    if resume and force:
        raise BlfError("--resume and --force: give one (--resume goes on with what DIR holds, --force starts afresh)")
    out = pathlib.Path(text)
    if out.exists() and not out.is_dir():
        raise BlfError(f"{what} {out}: exists and is not a directory")
    busy = out.is_dir() and any(out.iterdir())
    if busy and not (resume or force):
        raise BlfError(f"{what} {out}: exists and is not empty (give a new or empty directory; {hint})")
    if create:
        out = prepare_dir(out, what)
    if busy and force:
        for name in outputs:
            p = out / name
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            elif p.exists() or p.is_symlink():
                p.unlink()
    return out, busy and resume


class Recorder:
    """The rows of a run, one per step, in memory and (once :meth:`open`) on disk as the run goes.

    Parameters
    ----------
    scn : config.Scenario
    out_dir : path, optional
        Open the record there at once (else at :meth:`write`).
    flush_interval : float
        s of wall time between flushes of the rows to disk (:data:`FLUSH_INTERVAL`).
    clock : callable
        Wall clock in s (``time.monotonic``).
    head : dict, optional
        Keys of metrics.json known at the start (e.g. ``engine``, ``run_id``): in the
        in-progress metrics too, so a killed writer's record keeps them.
    """

    def __init__(self, scn, out_dir=None, flush_interval=FLUSH_INTERVAL, clock=time.monotonic, head=None):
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
        self.rotor_cols = np.array([self.col[c] for c in ("rotors_clipped", "rotor_max", "rotor_min")])
        self.flush_interval, self.clock = float(flush_interval), clock
        self.out = self.csv = self.error = None
        self.flushed = 0  # rows on disk
        self.head = dict(head or {})
        self.last_flush = clock()
        if out_dir is not None:
            self.open(out_dir)

    # ------------------------------------------------------------------ writing as the run goes
    def open(self, out_dir):
        """Start the record in *out_dir*: config.yaml, columns.json, a metrics.json saying the run
        is in progress, the CSV header. Raises RecordWriteError naming the path."""
        out = pathlib.Path(out_dir)
        scn = self.scn
        path = out
        try:
            out.mkdir(parents=True, exist_ok=True)
            path = out / "config.yaml"
            atomic_write(path, yaml.safe_dump(scn.resolved(), sort_keys=False))
            cols = {
                c: {
                    "unit": self.units[c],
                    "description": DESCRIPTIONS.get(c.rsplit("_", 1)[0] if c not in DESCRIPTIONS else c, ""),
                }
                for c in self.cols
            }
            path = out / "columns.json"
            atomic_write(path, json.dumps(cols, indent=1))
            path = out / "metrics.json"
            first = json.dumps(
                self._head(False, IN_PROGRESS.format(pid=os.getpid()))
                | json_clean(self.head)
                | {"in_progress": True, "writer_pid": os.getpid()},
                indent=2,
            )
            atomic_write(path, first + " " * max(metrics_reserve(scn) - len(first) - 1, 0) + "\n")
            path = out / "timeseries.csv"
            self.csv = open(path, "wb", buffering=0)
            self._write_all((",".join(self.cols) + "\n").encode())
        except OSError as exc:
            raise RecordWriteError(f"cannot write the run record: {path}: {_why(exc)}") from None
        self.out = out
        self.last_flush = self.clock()

    def _write_all(self, data):
        view = memoryview(data)
        while view:
            view = view[self.csv.write(view) :]

    def flush(self):
        """Append the rows not yet on disk to timeseries.csv, in one write of whole lines.

        Raises RecordWriteError naming the file (disk full, I/O error); the file is then cut
        back to its last whole row, and nothing more is written to it.
        """
        self.last_flush = self.clock()
        if self.csv is None or self.error is not None or self.flushed == self.rows:
            return
        text = io.StringIO()
        np.savetxt(text, self.buf[self.flushed : self.rows], delimiter=",", fmt="%.17g")
        pos = self.csv.tell()
        try:
            self._write_all(text.getvalue().encode())
        except OSError as exc:
            # keep as many whole rows as still fit, one by one, and not a byte of a partial one
            lines = text.getvalue().splitlines(keepends=True)
            try:
                self.csv.truncate(pos)
                self.csv.seek(pos)
                for line in lines:
                    self._write_all(line.encode())
                    pos = self.csv.tell()
                    self.flushed += 1
            except OSError:
                pass
            try:
                self.csv.truncate(pos)
            except OSError:
                pass
            self.error = (
                f"cannot write the run record: {self.out / 'timeseries.csv'}: {_why(exc)} "
                f"(the rows of steps 0..{self.flushed - 1} are kept)"
            )
            raise RecordWriteError(self.error) from None
        self.flushed = self.rows

    def close(self):
        if self.csv is not None:
            try:
                self.csv.close()
            except OSError:
                pass
            self.csv = None

    # ------------------------------------------------------------------ rows
    def add(self, step, x, u, D, truth, pd=None, vd=None, rotors=None):
        """Record step k: state x (N, 12), control u (N, 4), diagnostics D (N, kernels.D_LEN),
        truth dict (truth_terms), the desired pd, vd (N, 3) if known (else evaluated), and the
        rotor statistics of u (N, 3; dynamics.Plant.rotor_stats) if known (else NaN).
        Flushes to disk when FLUSH_INTERVAL has passed (RecordWriteError on a write failure)."""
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
        if rotors is not None:
            blk[:, self.rotor_cols] = rotors
        if "alpha2" in truth:
            c = self.col
            blk[:, c["alpha2_true"]] = truth["alpha2"]
            blk[:, c["alpha4x_true"]] = truth["alpha4"][:, 0]
            blk[:, c["alpha4y_true"]] = truth["alpha4"][:, 1]
        self.rows += 1
        if self.csv is not None and self.clock() - self.last_flush >= self.flush_interval:
            self.flush()

    def data(self):
        return self.buf[: self.rows]

    def column(self, name):
        return self.data()[:, self.cols.index(name)]

    def metrics(self, completed=True, stop_reason=None):
        """The metrics of the rows so far; *completed*: whether the run reached its horizon (then
        the last row's control was not flown); a barrier crossing in *stop_reason* is counted in
        (record.metrics.count_crossing: the table stops before it)."""
        scn = self.scn
        m = summarize_table(
            self.cols,
            self.data(),
            self.ids,
            scn.mode,
            scn.metrics["settling_tolerance"],
            scn.metrics["steady_window"],
            completed,
        )
        if "rotors" in m:
            m["rotors"]["limit_N"] = {str(a): json_clean(p.rotor_limit) for a, p in zip(self.ids, scn.params)}
        return count_crossing(m, stop_reason)

    def _head(self, completed, stop_reason):
        scn = self.scn
        head = {
            "completed": bool(completed),
            "stop_reason": stop_reason,
            "mode": scn.mode,
            "scenario": scn.name,
            "agents": self.n,
            "dt": scn.dt,
            "steps": max(self.rows - 1, 0),
            "rows": self.rows,
            "t_final": float(self.column("t")[-1]) if self.rows else 0.0,
            "horizon": scn.horizon,
        }
        if scn.control.form != "paper":  # absent: the paper's form (its records as they always were)
            head["control_form"] = scn.control.form
        return head

    def write(self, out_dir, completed, stop_reason=None, extra=None):
        """End the record in *out_dir*: the last rows, then the final metrics.json; returns the metrics.

        Only the rows on disk count: if they cannot all be written, the run is recorded as
        not completed, with the write error as its stop reason (``record_error``).
        """
        if self.out is None:
            self.open(out_dir)
        try:
            self.flush()
        except RecordWriteError:
            pass
        self.close()
        if self.error is not None:
            self.rows = self.flushed  # what a reader of the record gets
            completed = False
            stop_reason = (
                self.error if stop_reason is None or self.error in stop_reason else f"{stop_reason}; {self.error}"
            )
        m = self._head(completed, stop_reason)
        m.update(self.metrics(completed, stop_reason))
        m.update(json_clean(self.head))
        m.update(json_clean(extra or {}))  # plain JSON: no numpy scalars, NaN or inf
        if self.error is not None:
            m["record_error"] = self.error
        write_metrics(self.out, m)
        return m


ESSENTIALS = (
    "completed",
    "stop_reason",
    "record_error",
    "mode",
    "scenario",
    "agents",
    "dt",
    "steps",
    "rows",
    "t_final",
    "horizon",
    "engine",
    "run_id",
)
"""The keys of metrics.json that a full disk never cuts (write_metrics)."""

KEPT_ON_A_FULL_DISK = ("membership", "launcher", "timing")
"""What write_metrics keeps beside ESSENTIALS, in this order, when the whole metrics do not fit:
what happened to the swarm cannot be rebuilt from the rows (blf-report DIR rebuilds the rest)."""


def write_metrics(out_dir, m):
    """Write metrics.json (renamed into place); on a full disk, in place over the space the
    first metrics.json reserved (metrics_reserve): the whole metrics if they fit (indented, or
    compact), else ESSENTIALS with as many of KEPT_ON_A_FULL_DISK as fit, compact, the rest
    named in ``metrics_cut``."""
    path = pathlib.Path(out_dir) / "metrics.json"
    text = json.dumps(m, indent=2)
    try:
        atomic_write(path, text)
        return
    except OSError as exc:
        first_error = exc
    try:
        size = path.stat().st_size
        candidates = [text, json.dumps(m, separators=(",", ":"))]
        base = {k: m[k] for k in ESSENTIALS if k in m}
        extra = [k for k in KEPT_ON_A_FULL_DISK if k in m]
        for n in range(len(extra), -1, -1):
            kept = extra[:n]
            cut = [k for k in m if k not in base and k not in kept]
            note = f"the disk was full: left out {', '.join(cut)}; blf-report DIR rebuilds the metrics of the rows"
            candidates.append(json.dumps(base | {k: m[k] for k in kept} | {"metrics_cut": note}, separators=(",", ":")))
        text = next((c for c in candidates if len(c.encode()) + 1 <= size), candidates[-1])
        with open(path, "r+b") as f:
            data = text.encode()
            f.write(data + b" " * max(size - len(data) - 1, 0) + b"\n")
    except OSError:
        raise RecordWriteError(f"cannot write the run record: {path}: {_why(first_error)}") from None


def _read_rows(path, ncols):
    """The whole rows of a timeseries.csv (a partial last line, from a killed writer, is left out)."""
    raw = pathlib.Path(path).read_bytes()
    body = raw[raw.index(b"\n") + 1 :] if b"\n" in raw else b""
    body = body[: body.rfind(b"\n") + 1]
    if not body:
        return np.zeros((0, ncols))
    data = np.loadtxt(io.StringIO(body.decode()), delimiter=",", ndmin=2)
    return data.reshape(-1, ncols)


def writer_alive(m):
    """Whether the process that writes an in-progress record still runs (this machine)."""
    pid = m.get("writer_pid")
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a killed writer not yet reaped by its parent is a zombie
        return pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


class Record:
    """A run record read back from its directory.

    A record whose writer stopped before the run ended reads as what it holds:
    every whole row, with the in-progress metrics.json (``in_progress: true``);
    :func:`rebuild_metrics` recomputes and writes its metrics (``blf-report`` and
    the launcher call it).
    """

    def __init__(self, run_dir):
        from blf_core.scenario.config import read_yaml

        d = pathlib.Path(run_dir)
        if not d.is_dir():
            raise BlfError(f"{d}: no such directory")
        for f in ("config.yaml", "timeseries.csv", "metrics.json"):
            if not (d / f).is_file():
                raise BlfError(f"{d}: not a run record (missing {f})")
        self.dir = d
        self.config = read_yaml(d / "config.yaml", "run record config")
        ids = self.config.get("topology", {}).get("agent_ids") if isinstance(self.config, dict) else None
        if not isinstance(ids, list):
            raise BlfError(f"{d / 'config.yaml'}: not a run record's config (no topology.agent_ids)")
        try:
            self.metrics = json.loads((d / "metrics.json").read_bytes().decode("utf-8"))
        except (ValueError, RecursionError) as exc:  # JSONDecodeError, UnicodeDecodeError
            raise BlfError(f"{d / 'metrics.json'}: not valid JSON ({type(exc).__name__}: {str(exc)[:100]})") from None
        if not isinstance(self.metrics, dict):
            raise BlfError(f"{d / 'metrics.json'}: expected a JSON object, got {type(self.metrics).__name__}")
        try:
            with open(d / "timeseries.csv", encoding="utf-8") as f:
                self.cols = f.readline().strip().split(",")
            if "t" not in self.cols or "step" not in self.cols:
                raise ValueError("no header row with t and step")
            self.data = _read_rows(d / "timeseries.csv", len(self.cols))
        except (ValueError, UnicodeDecodeError) as exc:
            raise BlfError(f"{d / 'timeseries.csv'}: not a run record's time series ({str(exc)[:120]})") from None
        rows = self.metrics.get("rows")
        self.inconsistent = None
        if not self.metrics.get("in_progress") and rows != len(self.data):
            self.inconsistent = (
                f"metrics.json says {rows!r} rows, timeseries.csv holds {len(self.data)}: "
                "the files do not belong together (changed or cut after the run)"
            )
        self.idx = {c: k for k, c in enumerate(self.cols)}
        self.ids = ids
        self.t = self.col("t")

    def col(self, name):
        return self.data[:, self.idx[name]]

    def agent(self, name):
        """(T, N) of a per-agent column."""
        return np.stack([self.col(f"{name}_{a}") for a in self.ids], axis=1)


def rebuild_metrics(run_dir, reason=None):
    """Complete the metrics.json of a record whose writer stopped before the run ended.

    Recomputes every metric from the whole rows on disk, ``completed: false``, the stop
    reason *reason* (default: that the writer stopped), and the t = 0 barrier check;
    writes metrics.json. Returns (metrics, rebuilt now?): a record that is finished, or
    whose writer still runs, is left as it is.
    """
    from blf_core.control import checker
    from blf_core.scenario.config import scenario_of_record

    r = Record(run_dir)
    m = r.metrics
    if not m.get("in_progress") or writer_alive(m):
        return m, False
    scn = scenario_of_record(r.dir)
    rec = Recorder(scn)
    rec.rows = len(r.data)
    rec.buf[: rec.rows] = r.data
    reason = (
        reason
        or f"the writer of this record (pid {m.get('writer_pid')}) stopped at "
        f"step {max(rec.rows - 1, 0)} before the run ended (killed, or the machine went down)"
    )
    rebuilt = rec._head(False, reason)
    rebuilt.update(rec.metrics(completed=False, stop_reason=reason))
    rebuilt["barrier_check_t0"] = json_clean(checker.as_records(checker.check(scn)))
    rebuilt["rebuilt"] = "metrics recomputed from the whole rows on disk after the writer stopped"
    rebuilt.update({k: v for k, v in m.items() if k not in rebuilt and k not in ("in_progress", "writer_pid")})
    write_metrics(r.dir, rebuilt)
    return rebuilt, True
