"""Mission commands on the wire: blf_core's checked commands (scenario.mission.Command) to and
from blf_swarm_msgs/MissionCommand, and each side of the shared plan's versions.

The simulator decides every command (admission by prediction, engine.mission) and publishes
each accepted one as a PlanUpdate (its version and start time); every agent applies the
versions in order to its own copy of the plan (:class:`PlanFollower`) and answers with a
PlanAck. Both sides apply the same checked command with the same code
(scenario.mission.change), so every copy of the plan is the same to the bit.
"""

import numpy as np

from blf_core.errors import ConfigError
from blf_core.scenario import mission as mission_mod
from blf_swarm_msgs.msg import MissionCommand, PlanAck, PlanUpdate

AXES = ("x", "y", "z")


def to_message(cmd):
    """The MissionCommand of a checked command (scenario.mission.Command)."""
    a, m = cmd.args, MissionCommand(command=cmd.name)
    for key in ("height", "duration", "speed", "blend"):
        if key in a:
            setattr(m, key, float(a[key]))
    if "centre" in a:
        m.centre = [float(v) for v in a["centre"]]
    if "offsets" in a:
        m.offsets = [float(v) for v in np.asarray(a["offsets"]).reshape(-1)]
    if "waypoints" in a:
        m.waypoints = [float(v) for v in np.asarray(a["waypoints"]).reshape(-1)]
    if "relative" in a:
        m.relative = bool(a["relative"])
    if "_path" in a:
        if isinstance(a["path"], str):
            m.path = a["path"]
        else:
            p = a["_path"]
            m.path_offset = [float(v) for v in p["c"]]
            m.path_rate = [float(v) for v in p["v"]]
            m.path_sines = [float(v) for k, sines in enumerate(p["sines"]) for s in sines for v in (k, *s)]
    if "_pieces" in a:
        m.polynomial = [v for row in mission_mod.polynomial_rows(a["_pieces"]) for v in row]
    return m


def _rows(values, width, what):
    v = list(values)
    if len(v) % width:
        raise ConfigError(f"{what}: {len(v)} values are not rows of {width}")
    return [v[k : k + width] for k in range(0, len(v), width)]


def from_message(m, n, where="command"):
    """The checked command (scenario.mission.Command, at 0) of a MissionCommand for *n* agents;
    ConfigError naming the field and value as scenario.mission.parse_command does."""
    item = {"command": m.command}
    for key in ("height", "duration", "speed", "blend"):
        v = float(getattr(m, key))
        if v != 0.0 or (key == "height" and m.command in ("takeoff", "land")):
            item[key] = v
    if len(m.centre):
        item["centre"] = list(m.centre)
    if len(m.offsets):
        item["offsets"] = _rows(m.offsets, 3, f"{where}.offsets")
    if len(m.waypoints):
        item["waypoints"] = _rows(m.waypoints, 4, f"{where}.waypoints")
    if len(m.polynomial):
        item["polynomial"] = _rows(m.polynomial, mission_mod.POLY_COLS, f"{where}.polynomial")
    if m.path:
        item["path"] = m.path
    elif len(m.path_offset) or len(m.path_rate) or len(m.path_sines):
        item["path"] = _axis_form(m, where)
    if m.command == "follow":
        item["relative"] = bool(m.relative)
    return mission_mod.parse_command(item, n, where=where, timed=False)


def _axis_form(m, where):
    off = list(m.path_offset) or [0.0] * 3
    rate = list(m.path_rate) or [0.0] * 3
    if len(off) != 3 or len(rate) != 3:
        raise ConfigError(f"{where}.path_offset, path_rate: expected 3 values each (x, y, z)")
    path = {ax: {"offset": off[k], "rate": rate[k], "sines": []} for k, ax in enumerate(AXES)}
    for row in _rows(m.path_sines, 4, f"{where}.path_sines"):
        k = row[0]
        if k not in (0.0, 1.0, 2.0):
            raise ConfigError(f"{where}.path_sines: axis {k!r} is not 0, 1 or 2")
        path[AXES[int(k)]]["sines"].append(row[1:])
    return path


def update_message(run_id, version, t_start, cmd):
    """The PlanUpdate of an accepted command."""
    return PlanUpdate(run_id=run_id, version=version, t_start=float(t_start), command=to_message(cmd))


class PlanFollower:
    """An agent's side of the shared plan: applies the PlanUpdates of its run to *plan* in version
    order (an update that comes early waits for the ones before it; one already held is only
    acknowledged again), and says which version it holds (:attr:`version`)."""

    def __init__(self, plan, n, ids):
        self.plan, self.n, self.ids = plan, n, list(ids)
        self.waiting = {}
        self.emergency = None  # the start time of an emergency stop, once received

    @property
    def version(self):
        return self.plan.version

    def offer(self, m):
        """Take PlanUpdate *m* (of this run); returns the versions applied now (possibly none)."""
        if m.version <= self.plan.version:
            return []
        self.waiting[m.version] = m
        done = []
        while self.plan.version + 1 in self.waiting:
            u = self.waiting.pop(self.plan.version + 1)
            cmd = from_message(u.command, self.n, where=f"plan version {u.version}")
            ch = mission_mod.change(cmd, self.plan, u.t_start, ids=self.ids)
            if ch is None:  # emergency: the plan stays; the plant flies the fallback
                self.emergency = u.t_start
                self.plan.replace(u.t_start)
            else:
                mission_mod.apply(self.plan, ch)
            done.append(u.version)
        return done


def ack_message(run_id, agent_id, version):
    return PlanAck(run_id=run_id, agent_id=agent_id, version=version)
