"""The swarm's mission action, ``/swarm/fly`` (blf_swarm_msgs/action/Fly): one mission command
with feedback while it flies, and cancel.

A thin layer over the simulator's ``/swarm/command`` service, in the simulator's process on a
node of its own (``blf_fly``) that rclpy's MultiThreadedExecutor spins in a thread: the
simulator's LeanExecutor runs no tasks, which rclpy.action's server needs. Everything it knows
comes over ROS, as it would in a process of its own:

- the goal is asked of ``/swarm/command``; a refused one ends *aborted*, outcome ``refused``,
  with the simulator's reason (the barrier and the time, a duration that holds);
- while an accepted one flies, every ``/swarm/progress`` message (blf_swarm_msgs/SwarmProgress)
  becomes a feedback: the share of [t_start, ends] flown, the smallest margins since t_start,
  each agent's distance from its plan position;
- it ends when ``/swarm/outcome`` (blf_swarm_msgs/CommandOutcome) tells what became of its plan
  version: *succeeded* when reached, *aborted* when a newer command replaced its part of the plan
  (outcome ``preempted``), or when the run ends or stops first (``stopped``); an emergency
  succeeds once accepted (it has no end to reach);
- a cancel (accepted for every command but formation and emergency: an offsets' blend or the
  fallback is not stopped halfway) asks ``/swarm/command`` for a hover of the goal's
  ``stop_duration`` (2 s when 0) as soon as it can start, which brings the formation's centre to
  rest; the goal ends *canceled* once that hover is accepted, naming its version, or *aborted*,
  the command flying on, when the hover is refused.

Every wait has a timeout: the answer of the service (``answer_timeout``), and news from the
swarm (a progress, status or outcome message) while a goal flies (``silence_timeout``).
"""

import threading
import time

import numpy as np
import rclpy
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor

from blf_core.engine.mission import BARRIERS
from blf_swarm_msgs.action import Fly
from blf_swarm_msgs.msg import CommandOutcome, MissionCommand, SwarmProgress, SwarmStatus
from blf_swarm_msgs.srv import Command

from blf_ros import interface as ri

STOP_DURATION = 2.0
"""s: the hover a cancel asks for when the goal gives no stop_duration."""
NOT_CANCELLED = ("formation", "emergency")
"""Commands whose goals refuse a cancel."""
POLL = 0.05
"""s of wall time between a flying goal's looks at what the swarm said."""


class FlyServer:
    """The ``/swarm/fly`` action server of the swarm with topics *tp* (blf_ros.interface.SwarmTopics),
    on its own node in namespace *namespace*, spun in a thread of its own (:meth:`close` stops it).

    Parameters
    ----------
    answer_timeout : float
        s to wait for ``/swarm/command``'s answer (its prediction included).
    silence_timeout : float
        s a flying goal waits for any message from the swarm before it ends aborted.
    """

    def __init__(self, tp, namespace="/", answer_timeout=60.0, silence_timeout=30.0):
        self.answer_timeout, self.silence_timeout = float(answer_timeout), float(silence_timeout)
        self.node = rclpy.create_node("blf_fly", namespace=namespace, start_parameter_services=False)
        self.tp = tp
        self.lock = threading.Condition()
        self.status = None  # the newest SwarmStatus
        self.outcomes = {}  # (run id, plan version) -> CommandOutcome
        self.progress = None  # the newest SwarmProgress
        self.heard = time.monotonic()  # wall time of the newest message from the swarm
        self.flying = 0  # goals being flown (progress is subscribed to while there are any)
        self.sub_progress = None
        self.client = self.node.create_client(Command, tp.command)
        self.node.create_subscription(SwarmStatus, tp.swarm_status, self._on_status, ri.STATUS_QOS)
        self.node.create_subscription(CommandOutcome, tp.swarm_outcome, self._on_outcome, ri.PLAN_QOS)
        self.server = ActionServer(
            self.node,
            Fly,
            tp.fly,
            execute_callback=self._execute,
            goal_callback=lambda goal: GoalResponse.ACCEPT,
            cancel_callback=self._on_cancel,
            callback_group=ReentrantCallbackGroup(),
        )
        self.executor = MultiThreadedExecutor(num_threads=4)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, name="blf-fly", daemon=True)
        self.thread.start()

    def _spin(self):
        try:
            self.executor.spin()
        except (ExternalShutdownException, rclpy.executors.ShutdownException):
            pass
        except Exception as exc:  # the context went away under a callback at shutdown
            if rclpy.ok():
                self.node.get_logger().error(f"blf_fly: {exc!r}")

    def close(self, timeout=2.0):
        """Stop the thread (within *timeout* s) and destroy the node."""
        self.executor.shutdown(timeout_sec=timeout)
        self.thread.join(timeout)
        self.server.destroy()
        self.node.destroy_node()

    # ------------------------------------------------------------ what the swarm says
    def _heard(self):
        self.heard = time.monotonic()
        self.lock.notify_all()

    def _on_status(self, m):
        with self.lock:
            self.status = m
            self._heard()

    def _on_outcome(self, m):
        with self.lock:
            self.outcomes[(int(m.run_id), int(m.version))] = m
            self._heard()

    def _on_progress(self, m):
        with self.lock:
            self.progress = m
            self._heard()

    def _flying(self, delta):
        """Count a goal in or out; subscribe to the progress only while one flies."""
        with self.lock:
            self.flying += delta
            if self.flying > 0 and self.sub_progress is None:
                self.sub_progress = self.node.create_subscription(
                    SwarmProgress, self.tp.swarm_progress, self._on_progress, ri.SWARM_PROGRESS_QOS
                )
            elif self.flying == 0 and self.sub_progress is not None:
                self.node.destroy_subscription(self.sub_progress)
                self.sub_progress, self.progress = None, None

    # ------------------------------------------------------------ the action
    def _on_cancel(self, goal_handle):
        name = goal_handle.request.command.command
        return CancelResponse.REJECT if name in NOT_CANCELLED else CancelResponse.ACCEPT

    def _ask(self, run_id, at, command):
        """/swarm/command's answer, or None when none came within answer_timeout."""
        if not self.client.wait_for_service(timeout_sec=min(5.0, self.answer_timeout)):
            return None
        done = threading.Event()
        future = self.client.call_async(Command.Request(run_id=run_id, at=float(at), command=command))
        future.add_done_callback(lambda f: done.set())
        if not done.wait(self.answer_timeout):
            self.client.remove_pending_request(future)
            return None
        return future.result()

    def _execute(self, goal_handle):
        g = goal_handle.request
        res = Fly.Result()
        answer = self._ask(g.run_id, g.at, g.command)
        if answer is None:
            return _end(goal_handle, res, "aborted", "refused", f"no answer from {self.tp.command} in time")
        res.accepted, res.version, res.t_start, res.ends = answer.accepted, answer.version, answer.t_start, answer.ends
        res.predicted_margins = list(answer.min_margins)
        if not answer.accepted:
            return _end(goal_handle, res, "aborted", "refused", answer.reason)
        if g.command.command == "emergency":
            return _end(goal_handle, res, "succeeded", "reached", "")
        self._flying(+1)
        try:
            return self._fly(goal_handle, res)
        finally:
            self._flying(-1)

    def _fly(self, goal_handle, res):
        """Feedback from every progress message until the goal's outcome, a cancel or the run's end."""
        g, low, seen = goal_handle.request, np.full(len(BARRIERS), np.inf), None
        while True:
            with self.lock:
                self.lock.wait(POLL)
                p, out, st, heard = self.progress, self.outcomes.get((g.run_id, res.version)), self.status, self.heard
            if p is not None and p is not seen and p.run_id == g.run_id:
                seen = p
                if p.t >= res.t_start - 1e-9 and len(p.margins) == len(BARRIERS):
                    low = np.fmin(low, np.asarray(p.margins, dtype=float))
                _take(res, p)
                goal_handle.publish_feedback(_feedback(p, res, low))
            res.min_margins = [float(v) for v in low] if np.all(np.isfinite(low)) else []
            if out is not None:
                res.t_end = float(out.t)
                if out.outcome == "reached":
                    return _end(goal_handle, res, "succeeded", "reached", "")
                return _end(
                    goal_handle, res, "aborted", "preempted", f"replaced by {out.preempted_by} at t = {out.t:g} s"
                )
            if st is not None and st.run_id == g.run_id and st.state != "running":
                res.t_end = float(st.t)
                why = f"the run {st.state}" + (f": {st.reason}" if st.reason else "") + f" at t = {st.t:g} s"
                return _end(goal_handle, res, "aborted", "stopped", why)
            if goal_handle.is_cancel_requested:
                return self._cancel(goal_handle, res)
            if time.monotonic() - heard > self.silence_timeout:
                return _end(
                    goal_handle, res, "aborted", "stopped", f"no news from the swarm for {self.silence_timeout:g} s"
                )

    def _cancel(self, goal_handle, res):
        """A cancel: a hover as soon as it can start; canceled when it is accepted."""
        g = goal_handle.request
        d = g.stop_duration if g.stop_duration > 0 else STOP_DURATION
        answer = self._ask(g.run_id, 0.0, MissionCommand(command="hover", duration=float(d)))
        if answer is None or not answer.accepted:
            why = "no answer" if answer is None else answer.reason
            return _end(goal_handle, res, "aborted", "stopped", f"cancel: the hover was refused ({why}); it flies on")
        res.t_end = float(answer.t_start)
        return _end(
            goal_handle,
            res,
            "canceled",
            "canceled",
            f"hover of {d:g} s from t = {answer.t_start:g} s (plan version {answer.version}) brings it to rest "
            f"by t = {answer.ends:g} s",
        )


def _take(res, p):
    res.agent_ids = [int(a) for a in p.agent_ids]
    res.errors = [float(e) for e in p.errors]
    res.t_end = float(p.t)


def _feedback(p, res, low):
    fb = Fly.Feedback()
    fb.t, fb.plan_version = float(p.t), int(p.plan_version)
    span = res.ends - res.t_start
    fb.progress = float(np.clip((p.t - res.t_start) / span, 0.0, 1.0)) if span > 0 else float(p.t >= res.t_start)
    fb.min_margins = [float(v) for v in low] if np.all(np.isfinite(low)) else []
    fb.agent_ids, fb.errors = list(res.agent_ids), list(res.errors)
    return fb


def _end(goal_handle, res, status, outcome, reason):
    res.outcome, res.reason = outcome, reason
    {"succeeded": goal_handle.succeed, "aborted": goal_handle.abort, "canceled": goal_handle.canceled}[status]()
    return res
