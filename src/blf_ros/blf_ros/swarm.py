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

The node is this API's own (``blf_mission_api``), spun only inside its calls; the process needs
the swarm's ROS_DOMAIN_ID (and discovery range) in its environment.
"""

import time
from dataclasses import dataclass

import rclpy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from blf_core.errors import BlfError
from blf_core.scenario import mission as mission_mod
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

    def command(self, item, wait=True, at=0.0):
        """Check, send and (with *wait*) wait out one command given as a mission file's mapping."""
        cmd = mission_mod.parse_command(item, self._agents(item), timed=False)
        req = Command.Request(run_id=self.run_id, at=float(at), command=rm.to_message(cmd))
        future = self.client.call_async(req)
        self._spin_until(future.done, f"the answer to {cmd.describe()}")
        r = future.result()
        if not r.accepted:
            raise CommandRefused(f"{cmd.name} refused: {r.reason}")
        out = Accepted(cmd.name, r.version, r.t_start, r.ends, dict(zip(BARRIERS, r.min_margins)))
        if wait:
            self.wait_until(out.ends)
        return out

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
        self.node.destroy_node()
        if self._own_context:
            rclpy.try_shutdown()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class _Topics:
    """The swarm-wide names of blf_ros.interface.SwarmTopics, without the graph."""

    def __init__(self, ns):
        self.ns = ri.join(ns)
        self.status = ri.join(self.ns, ri.STATUS_TOPIC)
        self.command = ri.join(self.ns, ri.COMMAND_SERVICE)
