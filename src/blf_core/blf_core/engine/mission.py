"""A mission flown by the lockstep engine: each command admitted by prediction, then applied.

When the run reaches a command's time t_s (the first step k with k dt >= t_s) the command's
change of the plan (:func:`blf_core.scenario.mission.change`) is flown first on a twin of the
swarm, from the swarm's state at step k: a deep copy of the controllers (the agents' filter
states, their shifts, the plan they evaluate) and of the plant, stepped by the same
StepSequence checks as the run (true margins, the agents' estimates and a_b5, a non-finite
state) until the command's end plus :data:`SETTLE` s. The command is refused, naming the
barrier and the time, when the twin stops or a rotor is clipped (the thrust the law asks for
is not there); a refused command with a duration or a blend is flown again at longer durations
(:data:`SUGGEST`) and the refusal says the shortest that held. An accepted command becomes the
plan's next version from t_s, and the run flies on. ``emergency`` is not predicted: from its
step on, every agent's input is the plant's fallback (hover thrust, level attitude; the
asynchronous protocol's) and the barriers are recorded, not enforced.

The run record holds the mission as checked (``mission.yaml``, which ``--mission`` takes again)
and every decision as a line of ``commands.jsonl`` (written as it is made): the
command, the verdict and its reason, the prediction's smallest margins and its wall time; and
when the run reaches an accepted command's end, a line with what happened (the agents' largest
distance from the plan there), or when a newer command replaced it, which one.
"""

import copy
import json
import time

import numpy as np
import yaml

from blf_core import kernels as kn
from blf_core.errors import RunStopped
from blf_core.model.dynamics import ParamArrays, Plant
from blf_core.protocol.asynchronous import fallback_controls
from blf_core.protocol.stepping import StepSequence
from blf_core.scenario import mission as mission_mod

SETTLE = 3.0
"""s: how long a prediction flies past the command's end (the errors it leaves settle)."""
SUGGEST = (1.5, 2.0, 3.0, 4.0, 6.0)
"""Factors of a refused command's duration flown to find one that holds."""
BARRIERS = ("ab1", "ae1", "ab3", "ae3", "ab5")


def stats(values):
    """``{"n", "median", "max"}`` of *values* (wall times, s; None for none): metrics.json's form."""
    w = np.asarray(values, dtype=float)
    return {
        "n": int(w.size),
        "median": float(np.median(w)) if w.size else None,
        "max": float(w.max()) if w.size else None,
    }


def _parts(ch):
    """The parts of the plan a Change replaces: "centre", "offsets" or both."""
    return ({"centre"} if ch.centre else set()) | ({"offsets"} if ch.blend is not None else set())


class _NoRecord:
    """What a twin's StepSequence needs of a recorder: the agents' ids (for the state check)."""

    def __init__(self, ids):
        self.ids = ids


class Prediction:
    """What a twin flight found: *ok*, its *reason* when not, the smallest margins, wall time (s)."""

    def __init__(self, ok, reason, margins, wall, until):
        self.ok, self.reason, self.margins, self.wall, self.until = ok, reason, margins, wall, until

    def record(self):
        return {
            "holds": self.ok,
            "reason": self.reason,
            "until_s": self.until,
            "min_margins": {k: (None if not np.isfinite(v) else float(v)) for k, v in self.margins.items()},
            "wall_s": round(self.wall, 4),
        }


def predict(scn, ctrl, x, k, change, until):
    """Fly *change* on a twin of the swarm (controllers *ctrl*, state *x* of step *k*) until *until*
    (s): a :class:`Prediction`."""
    t0 = time.perf_counter()
    twin = copy.deepcopy(ctrl)  # the agents, their shifts and the plan they evaluate, one copy
    tscn = copy.copy(scn)
    tscn.trajectory = twin.scn.trajectory
    mission_mod.apply(tscn.trajectory, change)
    plant = Plant(np.array(x, dtype=float), scn.params, scn.ground)
    seq = StepSequence(tscn, plant, _NoRecord(list(scn.graph.agent_ids)))
    low = {b: np.inf for b in BARRIERS}
    end = min(scn.steps, int(np.ceil(until / scn.dt - 1e-9)))
    try:
        for j in range(k, end + 1):
            xj = seq.begin(j)
            truth = seq.observe(j)
            u, D = twin(j, xj, *seq.desired)
            for b in BARRIERS[:4]:
                low[b] = min(low[b], float(truth[b]))
            low["ab5"] = min(low["ab5"], float(np.min(D[:, kn.D_AB5])))
            clipped = plant.rotor_stats(u)[:, 0]
            if np.any(clipped > 0):
                i = int(np.argmax(clipped))
                return Prediction(
                    False,
                    f"agent {scn.graph.agent_ids[i]}'s rotors would be clipped at t = {j * scn.dt:.3f} s "
                    f"({int(clipped[i])} of 4 at their limits)",
                    low,
                    time.perf_counter() - t0,
                    until,
                )
            if j < end:
                seq.advance(u)
    except RunStopped as exc:
        return Prediction(False, str(exc), low, time.perf_counter() - t0, until)
    return Prediction(True, None, low, time.perf_counter() - t0, until)


class Decision:
    """A command being decided: its own copies of the controllers (*twin*, in their state after
    step k - 1) and of the plan, the state *x* of step k, the change it would make. :meth:`run`
    touches nothing else, so it may fly in another thread (the ROS simulator in real time)."""

    def __init__(self, scn, twin, cmd, line, change, k, x, ts, ids):
        self.scn, self.twin, self.cmd, self.line, self.change = scn, twin, cmd, line, change
        self.k, self.x, self.ts, self.ids = k, x, ts, ids
        self.plan = twin.scn.trajectory.copy()  # the plan as it was (the suggestions change a copy)
        self.version = self.plan.version
        self.prediction, self.hint, self.walls = None, "", []

    def run(self):
        """The prediction, and when it does not hold, the shortest longer duration that does."""
        ch = self.change
        self.prediction = predict(self.scn, self.twin, self.x, self.k, ch, ch.ends + SETTLE)
        self.walls.append(self.prediction.wall)
        if not self.prediction.ok:
            self.hint = self._suggest()
        return self

    def _suggest(self):
        """The shortest of the longer durations (SUGGEST) whose prediction holds, as a phrase."""
        cmd, ts = self.cmd, self.ts
        base = self.change.ends - ts if cmd.name != "follow" else cmd.args.get("blend")
        if not base or "waypoints" in cmd.args:
            return ""
        key = "blend" if cmd.name == "follow" else "duration"
        for f in SUGGEST:
            try:
                c2 = mission_mod.change(cmd, self.plan.copy(), ts, duration=base * f, ids=self.ids)
            except mission_mod.CommandRefused:
                continue
            p2 = predict(self.scn, self.twin, self.x, self.k, c2, c2.ends + SETTLE)
            self.walls.append(p2.wall)
            if p2.ok:
                return f"; {key} {base * f:.3g} s holds in the prediction"
        return f"; no {key} up to {base * SUGGEST[-1]:.3g} s holds in the prediction"


class MissionRunner:
    """Applies a mission's commands (scenario.mission.parse) to the run's plan as the lockstep
    reaches them, each admitted by :func:`predict`; writes ``commands.jsonl`` into *out_dir*.
    *on_accept(version, t_start, command)* is called for every command that makes a new plan
    version (the ROS simulator publishes it to the agents); *on_outcome(line)* for every outcome
    line (reached or preempted) as it is written."""

    def __init__(self, scn, commands, ctrl, out_dir, log, on_accept=None, on_outcome=None):
        self.scn, self.cmds, self.ctrl, self.log = scn, list(commands), ctrl, log
        self.on_accept, self.on_outcome = on_accept, on_outcome
        self.plan = scn.trajectory
        self.next = 0
        self.emergency = None  # the time of an emergency stop, once commanded
        self.pending = []  # accepted commands whose end the run has not reached: (ends, line)
        self.counts = {"accepted": 0, "refused": 0}
        self.walls = []
        self.pa = ParamArrays(scn.params)
        self.out_dir, self.file = out_dir, None
        if self.cmds:
            text = yaml.safe_dump({"commands": [c.record() for c in self.cmds]}, sort_keys=False)
            (out_dir / "mission.yaml").write_text(
                "# the mission this run flew, as checked (blf-run --mission)\n" + text
            )

    @property
    def decisions(self):
        return self.counts["accepted"] + self.counts["refused"]

    def close(self):
        if self.file is not None:
            self.file.close()

    def _write(self, line):
        if self.file is None:  # commands.jsonl only in a run that decided a command
            self.file = open(self.out_dir / "commands.jsonl", "w")
        self.file.write(json.dumps(line) + "\n")
        self.file.flush()

    def in_emergency(self, k):
        """Whether step k flies the fallback (an emergency stop in force at k dt)."""
        return self.emergency is not None and k * self.scn.dt >= self.emergency - 1e-9

    def before(self, k, seq):
        """Apply the commands due at step k (before the step's desired values are evaluated) and
        write the outcome of those whose end step k reaches."""
        t = k * self.scn.dt
        while self.next < len(self.cmds) and self.cmds[self.next].at <= t + 1e-9:
            self.decide(self.cmds[self.next], k, seq.plant.x, seq)
            self.next += 1
        self._outcomes(k, seq)

    def decide(self, cmd, k, x, seq, ts=None, source="mission file"):
        """Decide *cmd* at step k from the swarm's state *x* of that step (the controllers
        :attr:`ctrl` in their state after step k - 1), changing the plan from *ts* (default the
        command's time) if it is accepted. Returns the decision's line of commands.jsonl.
        (:meth:`prepare`, :meth:`Decision.run` and :meth:`conclude` in one.)"""
        job = self.prepare(cmd, k, x, seq, ts, source)
        if isinstance(job, dict):
            return job
        job.run()
        return self.conclude(job)

    def prepare(self, cmd, k, x, seq, ts=None, source="mission file"):
        """The first part of :meth:`decide`: the decision's line when it needs no prediction (a
        refusal, an emergency), else a :class:`Decision` that holds its own copies of the
        controllers, the plan and the state: its ``run`` may fly in another thread while the run
        goes on, and :meth:`conclude` applies it."""
        ts = cmd.at if ts is None else float(ts)
        line = {"kind": "command", "step": k, "t": k * self.scn.dt, **cmd.record(), "t_start": ts, "source": source}
        if self.emergency is not None:
            return self._refuse(cmd, line, f"after the emergency stop at t = {self.emergency:g} s")
        if cmd.name == "emergency":
            return self._emergency(cmd, line, k, ts, seq)
        ids = list(self.scn.graph.agent_ids)
        try:
            ch = mission_mod.change(cmd, self.plan, ts, ids=ids)
        except mission_mod.CommandRefused as exc:
            return self._refuse(cmd, line, str(exc))
        return Decision(self.scn, copy.deepcopy(self.ctrl), cmd, line, ch, k, np.array(x, dtype=float), ts, ids)

    def conclude(self, job):
        """Apply a flown :class:`Decision`: accept (the plan's next version) or refuse. Returns its line."""
        cmd, line, ch, pred = job.cmd, job.line, job.change, job.prediction
        self.walls.extend(job.walls)
        line["prediction"] = pred.record()
        if not pred.ok:
            return self._refuse(cmd, line, f"the prediction crossed: {pred.reason}" + job.hint)
        if self.plan.version != job.version:
            return self._refuse(cmd, line, "the plan changed while it was predicted: ask again")
        self._preempt(ch, cmd, job.k)
        line.update(verdict="accepted", version=mission_mod.apply(self.plan, ch), ends=ch.ends)
        if self.on_accept is not None:
            self.on_accept(self.plan.version, job.ts, cmd)
        self.counts["accepted"] += 1
        self.log(f"mission: {cmd.describe()} accepted (plan version {self.plan.version}, ends t = {ch.ends:g} s)")
        self._write(line)
        outcome = {"kind": "outcome", "command": cmd.name, "at": job.ts, "version": self.plan.version}
        self.pending.append((ch.ends, _parts(ch), outcome))
        return line

    def refuse(self, job, reason):
        """Refuse a prepared :class:`Decision` for *reason* (it came too late to be applied)."""
        job.line["prediction"] = job.prediction.record() if job.prediction is not None else None
        self.walls.extend(job.walls)
        return self._refuse(job.cmd, job.line, reason)

    def _emergency(self, cmd, line, k, ts, seq):
        self.emergency = ts
        seq.check_barriers = False
        for _, _, pend in self.pending:
            pend.update(step=k, t=k * self.scn.dt, preempted_by="emergency")
            self._outcome(pend)
        self.pending = []
        line.update(verdict="accepted", version=self.plan.replace(ts))  # a version, the plan unchanged
        if self.on_accept is not None:
            self.on_accept(self.plan.version, ts, cmd)
        self.counts["accepted"] += 1
        self.log(f"mission: {cmd.describe()}: every agent to its fallback from t = {ts:g} s")
        self._write(line)
        return line

    def _preempt(self, ch, cmd, k):
        """Close the accepted commands in flight whose part of the plan (centre, offsets) *ch*
        replaces: their outcome is "preempted" by *cmd* at step k."""
        parts, keep = _parts(ch), []
        for ends, own, line in self.pending:
            if own & parts:
                line.update(step=k, t=k * self.scn.dt, preempted_by=cmd.name)
                self._outcome(line)
            else:
                keep.append((ends, own, line))
        self.pending = keep

    def _refuse(self, cmd, line, reason):
        line.update(verdict="refused", reason=reason)
        self.counts["refused"] += 1
        self.log(f"mission: {cmd.describe()} refused: {reason}")
        self._write(line)
        return line

    def _outcomes(self, k, seq):
        t = k * self.scn.dt
        due = [p for p in self.pending if p[0] <= t + 1e-9]
        self.pending = [p for p in self.pending if p[0] > t + 1e-9]
        for _, _, line in due:
            pd, _, _ = self.plan(t)
            err = np.linalg.norm(seq.plant.x[:, 0:3] - pd, axis=1)
            line.update(step=k, t=t, max_error_m=float(err.max()))
            self._outcome(line)

    def _outcome(self, line):
        self._write(line)
        if self.on_outcome is not None:
            self.on_outcome(line)

    def fallback(self, x):
        """Every agent's fallback input (N, 4) after an emergency stop, and empty diagnostics."""
        return fallback_controls(x, self.pa), np.full((len(x), kn.D_LEN), np.nan)

    def summary(self):
        """The mission's part of metrics.json."""
        return {
            "commands": len(self.cmds),
            **self.counts,
            "not_reached": len(self.cmds) - self.next,
            "emergency_at": self.emergency,
            "plan_version": self.plan.version,
            "prediction_wall_s": stats(self.walls),
        }
