"""A Python mission API for a running blf-swarm, in the manner of Crazyswarm2's ``crazyflie_py``
and Aerostack2's ``DroneInterface``::

    from blf_ros.swarm import Swarm

    with Swarm() as swarm:                      # finds the running swarm's run id and clock
        swarm.takeoff(1.5, duration=4.0)        # blocks until the command's end (wait=False: not)
        swarm.go_to([1.0, 0.0, 1.5], speed=0.5)
        swarm.land(duration=5.0)

Each call checks its command here first (blf_core.scenario.mission: a NaN goal, a negative
duration or the wrong number of offset rows raise ConfigError before anything is sent), then
asks the simulator's ``/swarm/command`` service (blf_swarm_msgs/srv/Command), which flies it
first on a twin of the swarm; a command it refuses raises :class:`CommandRefused` with the
simulator's reason (the barrier, the time, a duration that holds). An accepted one returns its
:class:`Accepted` (plan version, start, end, predicted smallest margins); with ``wait`` the call
returns once the run's clock (``/clock``) has reached the command's end. Every wait has a
timeout (:class:`SwarmTimeout`).

:meth:`Swarm.fly` flies a command as the ``/swarm/fly`` action (blf_swarm_msgs/action/Fly)
instead: a :class:`Flight` with the feedbacks as they come (progress, the smallest margins so
far, each agent's error), ``cancel()`` (the swarm comes to rest) and ``result()``::

    flight = swarm.fly({"command": "go_to", "centre": [2, 0, 1.5], "duration": 8}, wait=False)
    swarm.wait(3.0)
    flight.cancel()                             # a hover brings the centre to rest
    print(flight.result().outcome)              # canceled

The node is this API's own (``blf_mission_api``), spun only inside its calls; the process needs
the swarm's ROS_DOMAIN_ID (and discovery range) in its environment.
"""

import time
from dataclasses import dataclass

import rclpy
from action_msgs.msg import GoalStatus
from rclpy.action import ActionClient
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from blf_core.errors import BlfError
from blf_core.scenario import mission as mission_mod
from blf_swarm_msgs.action import Fly
from blf_swarm_msgs.srv import Command

from blf_ros import interface as ri
from blf_ros import mission as rm

BARRIERS = ("ab1", "ae1", "ab3", "ae3", "ab5")


class CommandRefused(BlfError):
    """The swarm refused a command; the message is its reason."""


class SwarmTimeout(BlfError):
    """The swarm did not answer, or its clock did not reach a time, within the timeout."""


@dataclass
class Accepted:
    """An accepted command: the plan *version* it made, from *t_start* to *ends* (s of the run's
    time), and the prediction's smallest margins (a_b1, a_e1, a_b3, a_e3, a_b5; empty when not
    predicted, as for an emergency)."""

    command: str
    version: int
    t_start: float
    ends: float
    min_margins: dict


class Swarm:
    """The running swarm in namespace *namespace*, as one object with a method per command.

    Parameters
    ----------
    namespace : str
        The swarm's namespace (blf_ros.interface.SwarmTopics; "/" by default).
    run_id : int, optional
        The run to command; by default the one the simulator's status announces.
    timeout : float
        s to wait for the swarm to be found, and for each answer.
    """

    def __init__(self, namespace="/", run_id=None, timeout=30.0):
        self._own_context = not rclpy.ok()
        if self._own_context:
            rclpy.init()
        self.node = rclpy.create_node("blf_mission_api")
        self.timeout = float(timeout)
        self.t = None  # the run's time, s (from /clock)
        self.state = None  # the simulator's status text: running, completed, stopped: ...
        self.run_id = run_id
        topics = _Topics(namespace)
        self.node.create_subscription(Clock, "/clock", self._on_clock, 10)
        self.node.create_subscription(String, topics.status, self._on_status, ri.STATUS_QOS)
        self.client = self.node.create_client(Command, topics.command)
        self.actions = ActionClient(self.node, Fly, topics.fly)
        self._topics, self._robots = topics, {}
        self._spin_until(
            lambda: self.run_id is not None and self.state is not None and self.t is not None,
            "running swarm (its status with its run id, and its /clock)",
        )
        self._spin_until(self.client.service_is_ready, f"the service {topics.command}")

    # ------------------------------------------------------------ the commands
    def takeoff(self, height, duration, wait=True, at=0.0):
        """The formation's centre up to *height* (m) over *duration* (s)."""
        return self.command({"command": "takeoff", "height": height, "duration": duration}, wait, at)

    def hover(self, duration=2.0, wait=True, at=0.0):
        """Come to rest over *duration* (s)."""
        return self.command({"command": "hover", "duration": duration}, wait, at)

    def go_to(self, centre, duration=None, speed=None, wait=True, at=0.0):
        """The centre to *centre* [x, y, z] (m), over *duration* (s) or at most *speed* (m/s)."""
        item = {"command": "go_to", "centre": list(centre)}
        item.update({"duration": duration} if speed is None else {"speed": speed})
        return self.command(item, wait, at)

    def follow(self, path=None, waypoints=None, polynomial=None, blend=None, relative=False, wait=True, at=0.0):
        """Follow a path (a preset name or the axis form), waypoints [[t, x, y, z], ...] or Crazyswarm
        polynomial rows (or a CSV file name, read here); *blend* s to join it."""
        item = {"command": "follow", "relative": relative}
        for key, v in (("path", path), ("waypoints", waypoints), ("polynomial", polynomial), ("blend", blend)):
            if v is not None:
                item[key] = v
        return self.command(item, wait, at)

    def formation(self, offsets, duration, wait=True, at=0.0):
        """New formation offsets (one [dx, dy, dz] row per agent, m) over *duration* (s)."""
        return self.command(
            {"command": "formation", "offsets": [list(r) for r in offsets], "duration": duration}, wait, at
        )

    def land(self, duration, height=0.0, wait=True, at=0.0):
        """Every agent down to *height* (m) over *duration* (s)."""
        return self.command({"command": "land", "duration": duration, "height": height}, wait, at)

    def emergency(self):
        """Every agent to the plant's fallback at once (hover thrust, level attitude)."""
        return self.command({"command": "emergency"}, wait=False)

    def robot(self, name):
        """The robot *name* (its namespace under the swarm's, e.g. ``agent_2`` or ``cf2``): a
        :class:`Robot` with its own go_to and offset (``/<name>/command``)."""
        if name not in self._robots:
            self._robots[name] = Robot(self, name)
        return self._robots[name]

    def command(self, item, wait=True, at=0.0, client=None, rows=None):
        """Check, send and (with *wait*) wait out one command given as a mission file's mapping
        (to *client*, the swarm's service by default; *rows*: the offset rows it must have)."""
        cmd = mission_mod.parse_command(item, rows or self._agents(item), timed=False)
        req = Command.Request(run_id=self.run_id, at=float(at), command=rm.to_message(cmd))
        client = self.client if client is None else client
        self._spin_until(client.service_is_ready, f"the service {client.srv_name}")
        future = client.call_async(req)
        self._spin_until(future.done, f"the answer to {cmd.describe()}")
        r = future.result()
        if not r.accepted:
            raise CommandRefused(f"{cmd.name} refused: {r.reason}")
        out = Accepted(cmd.name, r.version, r.t_start, r.ends, dict(zip(BARRIERS, r.min_margins)))
        if wait:
            self.wait_until(out.ends)
        return out

    def fly(self, item, feedback=None, wait=True, at=0.0, stop_duration=0.0):
        """Fly one command (a mission file's mapping) as the ``/swarm/fly`` action: checked here
        first (ConfigError), then sent as a goal. *feedback(f)*, if given, is called with every
        Fly.Feedback while this API spins. With *wait* it returns once the goal has ended; a
        refused command raises :class:`CommandRefused`. Returns the :class:`Flight`."""
        cmd = mission_mod.parse_command(item, self._agents(item), timed=False)
        self._spin_until(lambda: self.actions.server_is_ready(), "the action server /swarm/fly")
        goal = Fly.Goal(
            run_id=self.run_id, at=float(at), command=rm.to_message(cmd), stop_duration=float(stop_duration)
        )
        flight = Flight(self, cmd.describe(), feedback)
        sent = self.actions.send_goal_async(goal, feedback_callback=flight._on_feedback)
        self._spin_until(sent.done, f"the swarm to take the goal {cmd.describe()}")
        flight._started(sent.result())
        if wait:
            flight.result()
        return flight

    # ------------------------------------------------------------ time
    def wait_until(self, t, timeout=None):
        """Spin until the run's clock reaches *t* s (SwarmTimeout after *timeout* s of wall time,
        default: the time left at the clock's slowest real rate, 1/100, plus the API's timeout)."""
        left = max(0.0, t - (self.t or 0.0))
        limit = self.timeout + 100.0 * left if timeout is None else timeout
        self._spin_until(lambda: self.t is not None and self.t >= t - 1e-9, f"the run's time {t:g} s", limit)

    def wait(self, seconds):
        """Spin until the run's clock has moved on by *seconds*."""
        self.wait_until((self.t or 0.0) + seconds)

    def _spin_until(self, ready, what, timeout=None):
        end = time.monotonic() + (self.timeout if timeout is None else timeout)
        while not ready():
            if self.state is not None and self.state != "running" and what.startswith("the run's time"):
                raise SwarmTimeout(f"the run ended ({self.state}) before {what}")
            if time.monotonic() > end:
                raise SwarmTimeout(f"no {what} within {self.timeout if timeout is None else timeout:g} s")
            rclpy.spin_once(self.node, timeout_sec=0.05)

    def _on_clock(self, m):
        self.t = m.clock.sec + m.clock.nanosec * 1e-9

    def _on_status(self, m):
        run, text = ri.untag(m.data)
        if self.run_id is None and text == "running":
            self.run_id = run
        if run == self.run_id:
            self.state = text

    def _agents(self, item):
        """How many agents a formation command must have rows for: its own rows (the swarm checks
        the number); 1 for the others (their checks do not depend on it)."""
        offsets = item.get("offsets")
        return len(offsets) if isinstance(offsets, list) and offsets else 1

    # ------------------------------------------------------------ end
    def close(self):
        self.actions.destroy()
        self.node.destroy_node()
        if self._own_context:
            rclpy.try_shutdown()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class Robot:
    """One robot of the swarm (:meth:`Swarm.robot`): commands that move only its place in the
    formation, asked of the simulator's ``/<name>/command`` and admitted as the swarm's are."""

    def __init__(self, swarm, name):
        self.swarm, self.name = swarm, name
        self.client = swarm.node.create_client(Command, ri.join(swarm._topics.ns, name, "command"))

    def go_to(self, goal, duration, wait=True, at=0.0):
        """This robot to *goal* [x, y, z] (m) over *duration* (s): its offset becomes the goal less
        the formation centre there and then (it keeps that place if the centre moves on)."""
        item = {"command": "go_to", "centre": list(goal), "duration": duration}
        return self.swarm.command(item, wait, at, client=self.client)

    def offset(self, offset, duration, wait=True, at=0.0):
        """This robot's offset from the formation centre to *offset* [dx, dy, dz] (m) over *duration* (s)."""
        item = {"command": "formation", "offsets": [list(offset)], "duration": duration}
        return self.swarm.command(item, wait, at, client=self.client, rows=1)


class Flight:
    """A command flown as the ``/swarm/fly`` action (:meth:`Swarm.fly`): *feedbacks* (every
    Fly.Feedback received so far), :meth:`cancel`, :meth:`result`."""

    def __init__(self, swarm, what, callback):
        self.swarm, self.what, self.callback = swarm, what, callback
        self.feedbacks, self.handle, self._result = [], None, None

    def _on_feedback(self, msg):
        self.feedbacks.append(msg.feedback)
        if self.callback is not None:
            self.callback(msg.feedback)

    def _started(self, handle):
        if handle is None or not handle.accepted:
            raise CommandRefused(f"{self.what}: the action server did not take the goal")
        self.handle = handle
        self._result = handle.get_result_async()

    def done(self):
        return self._result.done()

    def cancel(self):
        """Ask for a cancel; True when the swarm accepted it (then the goal ends canceled once the
        hover that brings the swarm to rest is accepted, or aborted when that hover is refused)."""
        f = self.handle.cancel_goal_async()
        self.swarm._spin_until(f.done, f"the answer to the cancel of {self.what}")
        return bool(f.result().goals_canceling)

    def result(self, timeout=None):
        """The Fly.Result once the goal has ended; SwarmTimeout when neither a feedback nor the end
        came within *timeout* s (default: the API's timeout). A refused command raises
        :class:`CommandRefused`."""
        s = self.swarm
        limit = s.timeout if timeout is None else float(timeout)
        seen, last = -1, time.monotonic()
        while not self._result.done():
            if len(self.feedbacks) != seen:
                seen, last = len(self.feedbacks), time.monotonic()
            elif time.monotonic() - last > limit:
                raise SwarmTimeout(f"no feedback and no end of {self.what} within {limit:g} s")
            rclpy.spin_once(s.node, timeout_sec=0.05)
        r = self._result.result()
        if r.result.outcome == "refused":
            raise CommandRefused(f"{self.what} refused: {r.result.reason}")
        return FlightResult(r.result, r.status)


@dataclass
class FlightResult:
    """How a :class:`Flight` ended: the Fly.Result *result* (outcome, reason, margins, errors) and
    the goal's *status* (action_msgs/GoalStatus: succeeded, aborted or canceled)."""

    result: object
    status: int

    @property
    def outcome(self):
        return self.result.outcome

    @property
    def succeeded(self):
        return self.status == GoalStatus.STATUS_SUCCEEDED


class _Topics:
    """The swarm-wide names of blf_ros.interface.SwarmTopics, without the graph."""

    def __init__(self, ns):
        self.ns = ri.join(ns)
        self.status = ri.join(self.ns, ri.STATUS_TOPIC)
        self.command = ri.join(self.ns, ri.COMMAND_SERVICE)
        self.fly = ri.join(self.ns, ri.FLY_ACTION)
