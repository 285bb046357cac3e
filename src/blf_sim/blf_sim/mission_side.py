"""The simulator's side of a mission in the ROS lockstep (``blf-launch --mission FILE``): the same
decisions as ``blf-run --mission`` (blf_core.engine.mission), carried to the agents as plan
versions.

The simulator keeps a twin of the swarm's controllers (blf_core.engine.lockstep.Controllers),
stepped with the plant's state at every step: the lockstep is deterministic and the agents run
the same arithmetic, so the twin is the swarm bit for bit (the simulator checks that at every
step: a control that differs is logged once). At the first step at or after a command's time
the MissionRunner predicts it on a copy of that twin and accepts or refuses it; an accepted one
is published as a PlanUpdate (blf_swarm_msgs, ``/swarm/plan``), and the step's state is held
back until every agent has answered with a PlanAck of that version, so that each agent's
control of the step evaluates the new plan. An agent that does not answer within the step
timeout stops the run, naming it. After an emergency every agent's input is the plant's
fallback.
"""

import pathlib
import threading
import time

import numpy as np

from blf_core import kernels
from blf_core.engine.lockstep import Controllers
from blf_core.engine.mission import BARRIERS, MissionRunner, stats
from blf_core.errors import BlfError, ConfigError
from blf_core.scenario import mission as mission_mod
from blf_core.scenario.mission import load_mission
from blf_swarm_msgs.msg import CommandOutcome, PlanAck, PlanUpdate, SwarmProgress
from blf_swarm_msgs.srv import Command

from blf_ros import interface as ri
from blf_ros import mission as rm
from blf_ros.executor import DEFERRED, deferred

from blf_sim.actions import FlyServer


LEAD_S = 1.5
"""s: how far ahead of the plant's time a real-time command starts at least, so that its
prediction is done and every agent holds it first: a prediction that takes 0.1 s in the lockstep
took 0.64 s in the real-time simulator's thread on 2 cores beside the physics and three agents.
It grows to twice the longest prediction seen (:meth:`MissionSim._lead`)."""


def _fill(response, line):
    """A Command.Response from a decision's line of commands.jsonl."""
    response.accepted = line.get("verdict") == "accepted"
    response.reason = "" if response.accepted else line.get("reason", "")
    response.version = int(line.get("version", 0))
    response.t_start = float(line.get("t_start", 0.0))
    response.ends = float(line.get("ends", line.get("t_start", 0.0)))
    pred = line.get("prediction")
    if pred:
        response.min_margins = [float(pred["min_margins"][b] or 0.0) for b in BARRIERS]
    return response


class MissionSim:
    """Mixin of the simulator node: a mission's decisions, plan versions and acknowledgements."""

    flight = None

    def _declare_mission_parameter(self):
        self.declare_parameter(
            "mission_file",
            "",
            ri.describe(
                "lockstep: a mission YAML (blf_core/scenario/mission.py) the simulator flies, each command "
                "admitted by a prediction and sent to the agents as a plan version; empty: none"
            ),
        )
        self.declare_parameter(
            "commands",
            True,
            ri.describe(
                "offer /swarm/command (blf_swarm_msgs/srv/Command) and /swarm/fly (blf_swarm_msgs/action/Fly): "
                "mission commands for the running swarm, "
                "each admitted by a prediction on a twin of the controllers that the simulator steps with the "
                "plant's state (its cost: one swarm control a step in this process)"
            ),
        )
        self.declare_parameter(
            "progress_period",
            0.1,
            ri.describe(
                "s of the run's time between /swarm/progress messages (blf_swarm_msgs/SwarmProgress: the "
                "smallest margins and each agent's error), published while anyone subscribes; 0: none",
                fmin=0.0,
                fmax=1e6,
            ),
        )

    def _init_mission(self, scn, tp):
        """Load the mission of parameter mission_file (ConfigError naming it) and prepare its twin,
        its plan topic and the agents' acknowledgements."""
        path = self.get_parameter("mission_file").value
        self.plan_acks = dict.fromkeys(self.ids, 0)
        self.create_subscription(PlanAck, tp.plan_ack, self.on_plan_ack, ri.PLAN_QOS)
        self.pub_plan = self.create_publisher(PlanUpdate, tp.plan, ri.PLAN_QOS)
        self.awaiting = None  # (step, since): the step's state waits for the agents' acknowledgements
        self.decided = -1  # the last step whose commands were decided
        self.twin_differs = None
        self.twin_pending = None  # lockstep: (k, x_k, desired_k, the swarm's U_k), the twin's next step
        self.twin_stopped = None  # why the twin stopped, once it has
        self.sent, self.ack_walls, self.starts = {}, [], {}  # version -> wall time sent; s until every agent held it
        self.row_pending = None  # real time: (k, x_k, desired_k) of the last row, the twin's next step
        self.late_acks = []  # real time: (version, agents) not holding a version at its start
        period = float(self.get_parameter("progress_period").value)
        self.progress_every = max(1, round(period / self.dt)) if period > 0 else 0
        self.pub_progress = self.create_publisher(SwarmProgress, tp.swarm_progress, ri.SWARM_PROGRESS_QOS)
        self.fly = None
        live = bool(self.get_parameter("commands").value)
        if not path and not live:
            return
        if path and self.realtime:
            raise ConfigError("parameter mission_file: a mission flies in the lockstep (timing.mode lockstep)")
        cmds = load_mission(path, scn) if path else []
        self.twin = Controllers(scn)
        self.pub_outcome = self.create_publisher(CommandOutcome, tp.swarm_outcome, ri.PLAN_QOS)
        self.flight = MissionRunner(
            scn,
            cmds,
            self.twin,
            pathlib.Path(self.out_dir),
            self._mission_log,
            on_accept=self._publish_update,
            on_outcome=self._publish_outcome,
        )
        self.job = None  # real time: (Decision, its thread, the request's header) being predicted
        self.thread_walls = []  # real time: the wall time of each prediction in the thread
        if live:
            self.command_srv = self.create_service(Command, tp.command, deferred(self.on_command))
            self.robot_srv = {
                a: self.create_service(Command, tp.agent(a, "command"), self.on_robot_command(a)) for a in self.ids
            }
            self.fly = FlyServer(tp, self.get_namespace(), answer_timeout=max(60.0, 4 * self.timeout))

    def close_mission(self):
        """Stop the action server's thread (before the node and the context go)."""
        if self.fly is not None:
            self.fly.close()
            self.fly = None

    def publish_progress(self, k, D):
        """Row k's /swarm/progress (every progress_period s, while anyone subscribes): the smallest
        true margins, the smallest a_b5 of the agents' diagnostics *D* and each agent's distance
        from its plan position."""
        if not self.progress_every or k % self.progress_every or not self.pub_progress.get_subscription_count():
            return
        truth, x, pd = self.seq.truth or {}, self.plant.x, self.seq.desired[0]
        margins = [float(np.min(truth[b])) if b in truth else float("nan") for b in BARRIERS[:4]]
        ab5 = D[:, kernels.D_AB5]
        margins.append(float(np.nanmin(ab5)) if np.any(np.isfinite(ab5)) else float("nan"))
        self.pub_progress.publish(
            SwarmProgress(
                run_id=self.run.run_id,
                step=int(k),
                t=float(k * self.dt),
                plan_version=int(self.scn.trajectory.version),
                margins=margins,
                agent_ids=[int(a) for a in self.ids],
                errors=[float(e) for e in np.linalg.norm(x[:, 0:3] - pd, axis=1)],
            )
        )

    def _publish_outcome(self, line):
        self.pub_outcome.publish(
            CommandOutcome(
                run_id=self.run.run_id,
                version=int(line["version"]),
                command=line["command"],
                outcome="preempted" if "preempted_by" in line else "reached",
                preempted_by=line.get("preempted_by", ""),
                step=int(line["step"]),
                t=float(line["t"]),
                max_error=float(line.get("max_error_m", 0.0)),
            )
        )

    def _mission_log(self, line):
        self.get_logger().info(line)
        print(line, flush=True)

    # -------------------------------------------------------------- commands of a running swarm
    def on_robot_command(self, a):
        """The callback of agent *a*'s ``/<name>/command`` (:meth:`_robot_command`)."""
        return deferred(lambda request, response, header=None: self.on_command(request, response, header, robot=a))

    def on_command(self, request, response, header=None, robot=None):
        """/swarm/command: decide a command (module docstring) and answer with the verdict; in real
        time the prediction flies in a thread while the plant goes on, and the answer follows
        (deferred: the LeanExecutor; with rclpy's executors, header None, it is answered at once)."""
        try:
            job = self._live(request, robot)
        except ConfigError as exc:
            job = {"verdict": "refused", "reason": str(exc)}
        if isinstance(job, dict):
            return _fill(response, job)
        if not self.realtime or header is None:
            return _fill(response, self.flight.conclude(job.run()))
        thread = threading.Thread(target=job.run, name="blf-predict", daemon=True)
        self.job = (job, thread, header, self.command_srv if robot is None else self.robot_srv[robot])
        thread.start()
        return DEFERRED

    def _answer_job(self):
        """Real time: once the predicting thread is done, conclude its decision and answer."""
        job, thread, header, srv = self.job
        if thread.is_alive():
            return
        self.job = None
        self.thread_walls.append(job.prediction.wall)
        now = self.t_ns / 1e9
        if job.prediction.ok and now >= job.ts - self.dt / 2:  # a refusal may come late: it changes nothing
            line = self.flight.refuse(
                job, f"its prediction ended at t = {now:.3f} s, past its start {job.ts:g} s: ask again"
            )
        else:
            line = self.flight.conclude(job)
        srv.send_response(_fill(Command.Response(), line), header)

    def _robot_command(self, m, a, ts):
        """A robot's own command (``/<name>/command``) as the swarm's formation command that moves
        only its offset: ``formation`` with one row (its new offset from the centre) or ``go_to``
        with its goal and a duration (its offset becomes the goal less the plan's centre at the
        command's end: where the centre moves on, the robot keeps its place in the formation
        relative to it). The other agents' offsets stay the plan's newest."""
        where = f"{self.topics.agent(a, 'command')}: command"
        if m.command not in ("formation", "go_to"):
            raise ConfigError(
                f"{where}: a robot's own command is formation (its offset, one row) or go_to (its goal, with a "
                f"duration); got {m.command!r} (swarm commands: {self.topics.command})"
            )
        own = rm.from_message(m, 1, where=where)
        if m.command == "go_to" and "duration" not in own.args:
            raise ConfigError(f"{where} (go_to): a robot's go_to needs a duration (speed is for the whole swarm)")
        d = float(own.args["duration"])
        offsets = np.array(self.flight.plan.offsets, dtype=float)
        i = self.index[a]
        if m.command == "formation":
            offsets[i] = own.args["offsets"][0]
        else:
            offsets[i] = np.asarray(own.args["centre"], dtype=float) - self.flight.plan.centre_derivs(ts + d, 0)[0]
        item = {"command": "formation", "offsets": offsets.tolist(), "duration": d}
        return mission_mod.parse_command(item, len(self.ids), where=where, timed=False)

    def _live(self, req, robot=None):
        """The Decision (or, decided at once, the line of commands.jsonl) of a /swarm/command
        request; ConfigError for one that cannot be decided (another run, not running, malformed,
        another command still being predicted)."""
        if req.run_id != self.run.run_id:
            raise ConfigError(f"the command is for run {req.run_id}; this swarm flies run {self.run.run_id}")
        if not self.lockstep.started or self.done:
            raise ConfigError("the run " + ("has ended" if self.done else "has not started yet"))
        if self.job is not None:
            raise ConfigError(f"another command ({self.job[0].cmd.name}) is being predicted: ask again after it")
        self.twin_catch_up()
        if self.twin_stopped is not None:
            raise ConfigError(self.twin_stopped)
        if self.realtime:
            k, x, _ = self.row_pending  # the twin is at k - 1: it predicts from row k's state
            first = k + 1 + (0 if req.command.command == "emergency" else int(np.ceil(self._lead() / self.dt)))
        else:
            k, x = self.lockstep.step, self.plant.x  # state k is out, its controls are awaited
            first = k + 1
        ts = max(float(req.at), first * self.dt)
        if ts > self.scn.horizon:
            raise ConfigError(f"t_start {ts:g} s is after the run's horizon {self.scn.horizon:g} s")
        if robot is None:
            cmd = rm.from_message(req.command, len(self.ids))
        else:
            cmd = self._robot_command(req.command, robot, ts)
        cmd.at = ts
        if self.realtime and len(self.swarm.mem.members()) < len(self.ids):
            raise ConfigError("the twin models the whole swarm: commands wait until every agent is a member again")
        source = self.topics.command if robot is None else self.topics.agent(robot, "command")
        job = self.flight.prepare(cmd, k, x, self.seq, ts=ts, source=source)
        if cmd.name == "emergency" and self.realtime and self.flight.emergency is not None:
            self.ap.emergency_ns = round(ts * 1e9)
        return job

    def _lead(self):
        return max([LEAD_S] + [2.0 * w for w in self.thread_walls])

    def mission_row(self, k):
        """Real time, at row k (its state begun): step the twin with the last row, keep this one;
        answer a command whose prediction is done."""
        if self.flight is None:
            return
        if self.job is not None:
            self._answer_job()
        self.flight.before(k, self.seq)  # real time: no file commands, the outcomes of those that ended
        if self.row_pending is not None:
            j, xj, dj = self.row_pending
            if not self.flight.in_emergency(j):
                self._twin_step(j, xj, dj)
        self.row_pending = self._snapshot(k)
        for v, t0 in list(self.starts.items()):
            if k * self.dt >= t0:
                late = self._unacknowledged(v)
                if late:
                    self.late_acks.append({"version": v, "agents": late, "t_start": t0})
                    self.get_logger().warning(f"simulator: agent(s) {late} did not hold plan version {v} at {t0:g} s")
                del self.starts[v]

    def _publish_update(self, version, t_start, cmd):
        self.pub_plan.publish(rm.update_message(self.run.run_id, version, t_start, cmd))
        self.sent[version] = time.monotonic()
        self.starts[version] = t_start
        self.publish_swarm_status()

    def on_plan_ack(self, m):
        if m.run_id != self.run.run_id or m.agent_id not in self.plan_acks:
            return
        self.plan_acks[m.agent_id] = max(self.plan_acks[m.agent_id], int(m.version))
        for v in [v for v in self.sent if min(self.plan_acks.values()) >= v]:
            self.ack_walls.append(time.monotonic() - self.sent.pop(v))
        if self.awaiting is not None and not self._unacknowledged():
            k, self.awaiting = self.awaiting[0], None
            self.start_step(k)

    def _unacknowledged(self, version=None):
        v = self.flight.plan.version if version is None else version
        return [a for a, got in self.plan_acks.items() if got < v]

    def mission_gate(self, k):
        """Before step k's state goes out: decide the commands due (once per step); False while an
        agent has not acknowledged the plan's newest version (on_plan_ack resumes the step)."""
        if self.flight is None or self.realtime:
            return True
        if self.decided < k:
            self.decided = k
            f = self.flight
            if f.next < len(f.cmds) and f.cmds[f.next].at <= k * self.dt + 1e-9:
                self.twin_catch_up()  # a decision starts from the twin at step k - 1
            f.before(k, self.seq)
        if self._unacknowledged():
            if self.awaiting is None:
                self.awaiting = (k, time.monotonic())
            return False
        return True

    def mission_controls(self, k, U, D):
        """With all of step k's controls in: keep what the twin needs to take the step (it is
        stepped off the critical path: :meth:`twin_catch_up`), and after an emergency replace
        every control by the fallback (diagnostics NaN, as offline). Returns the controls and
        diagnostics to fly and record."""
        if self.flight is None:
            return U, D
        if self.flight.in_emergency(k):
            return self.flight.fallback(self.plant.x)
        self.twin_pending = (*self._snapshot(k), U.copy())
        return U, D

    def _snapshot(self, k):
        """(k, x_k, desired_k): what the twin needs to take step k later (copies)."""
        return k, self.plant.x.copy(), tuple(np.copy(v) for v in self.seq.desired)

    def _twin_step(self, k, x, desired):
        """The twin's controls of step k, or None once it has stopped: a twin agent that meets a stop
        (an agent killed in real time flies the fallback, and the twin's estimates for it cross)
        never stops the run; commands are refused from then on, with its reason."""
        if self.twin_stopped is not None:
            return None
        try:
            u, _ = self.twin(k, x, *desired)
            return u
        except BlfError as exc:
            self.twin_stopped = f"the mission's twin of the swarm stopped at step {k} ({exc}): commands are refused"
            self.get_logger().warning(f"simulator: {self.twin_stopped}")
            return None

    def twin_catch_up(self):
        """Step the twin with the step it has not taken yet (lockstep: after the next state is out,
        or before a decision), and compare its controls with the swarm's."""
        if self.twin_pending is None:
            return
        k, x, desired, U = self.twin_pending
        self.twin_pending = None
        mine = self._twin_step(k, x, desired)
        if mine is None:
            return
        if self.twin_differs is None and not np.array_equal(mine, U):
            self.twin_differs = k
            self.get_logger().warning(
                f"simulator: the mission's twin computes other controls than the swarm at step {k} (largest "
                f"difference {float(np.max(np.abs(mine - U))):.3g}): its predictions are approximate from here"
            )

    def mission_overdue(self, now, wait):
        """The stop reason when the agents' acknowledgements are more than *wait* s late, else None."""
        if self.awaiting is None or now - self.awaiting[1] <= wait:
            return None
        return (
            f"simulator: agent(s) {self._unacknowledged()} did not acknowledge plan version "
            f"{self.flight.plan.version} within {wait:g} s (step {self.awaiting[0]})"
        )

    def mission_metrics(self, extra):
        if self.flight is None or not (self.flight.cmds or self.flight.decisions):
            return
        self.flight.close()
        extra["mission"] = self.flight.summary()
        extra["mission"]["acknowledged_s"] = stats(self.ack_walls)
        if self.twin_differs is not None:
            extra["mission"]["twin_differs_from_step"] = self.twin_differs
        if self.twin_stopped is not None:
            extra["mission"]["twin_stopped"] = self.twin_stopped
        if self.realtime:
            extra["mission"]["late_acknowledgements"] = self.late_acks
