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
import time

import numpy as np

from blf_core.engine.lockstep import Controllers
from blf_core.engine.mission import MissionRunner
from blf_core.errors import ConfigError
from blf_core.scenario.mission import load_mission
from blf_swarm_msgs.msg import PlanAck, PlanUpdate

from blf_ros import interface as ri
from blf_ros import mission as rm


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
        self.sent, self.ack_walls = {}, []  # version -> wall time sent; s until every agent held it
        if not path:
            return
        if self.realtime:
            raise ConfigError("parameter mission_file: a mission flies in the lockstep (timing.mode lockstep)")
        cmds = load_mission(path, scn)
        self.twin = Controllers(scn)
        self.flight = MissionRunner(
            scn, cmds, self.twin, pathlib.Path(self.out_dir), self._mission_log, on_accept=self._publish_update
        )

    def _mission_log(self, line):
        self.get_logger().info(line)
        print(line, flush=True)

    def _publish_update(self, version, t_start, cmd):
        self.pub_plan.publish(rm.update_message(self.run.run_id, version, t_start, cmd))
        self.sent[version] = time.monotonic()

    def on_plan_ack(self, m):
        if m.run_id != self.run.run_id or m.agent_id not in self.plan_acks:
            return
        self.plan_acks[m.agent_id] = max(self.plan_acks[m.agent_id], int(m.version))
        for v in [v for v in self.sent if min(self.plan_acks.values()) >= v]:
            self.ack_walls.append(time.monotonic() - self.sent.pop(v))
        if self.awaiting is not None and not self._unacknowledged():
            k, self.awaiting = self.awaiting[0], None
            self.start_step(k)

    def _unacknowledged(self):
        v = self.flight.plan.version
        return [a for a, got in self.plan_acks.items() if got < v]

    def mission_gate(self, k):
        """Before step k's state goes out: decide the commands due (once per step); False while an
        agent has not acknowledged the plan's newest version (on_plan_ack resumes the step)."""
        if self.flight is None:
            return True
        if self.decided < k:
            self.decided = k
            self.flight.before(k, self.seq)
        if self._unacknowledged():
            if self.awaiting is None:
                self.awaiting = (k, time.monotonic())
            return False
        return True

    def mission_controls(self, k, U, D):
        """With all of step k's controls in: step the twin (and compare), and after an emergency
        replace every control by the fallback (diagnostics NaN, as offline). Returns the controls
        and diagnostics to fly and record."""
        if self.flight is None:
            return U, D
        if self.flight.emergency is not None:
            return self.flight.fallback(self.plant.x)
        mine, _ = self.twin(k, self.plant.x, *self.seq.desired)
        if self.twin_differs is None and not np.array_equal(mine, U):
            self.twin_differs = k
            self.get_logger().warning(
                f"simulator: the mission's twin computes other controls than the swarm at step {k} (largest "
                f"difference {float(np.max(np.abs(mine - U))):.3g}): its predictions are approximate from here"
            )
        return U, D

    def mission_overdue(self, now, wait):
        """The stop reason when the agents' acknowledgements are more than *wait* s late, else None."""
        if self.awaiting is None or now - self.awaiting[1] <= wait:
            return None
        return (
            f"simulator: agent(s) {self._unacknowledged()} did not acknowledge plan version "
            f"{self.flight.plan.version} within {wait:g} s (step {self.awaiting[0]})"
        )

    def mission_metrics(self, extra):
        if self.flight is None:
            return
        self.flight.close()
        extra["mission"] = self.flight.summary()
        w = sorted(self.ack_walls)
        extra["mission"]["acknowledged_s"] = {
            "n": len(w),
            "median": w[len(w) // 2] if w else None,
            "max": w[-1] if w else None,
        }
        if self.twin_differs is not None:
            extra["mission"]["twin_differs_from_step"] = self.twin_differs
