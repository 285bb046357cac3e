"""Mission commands on the wire (blf_ros.mission): every command survives MissionCommand to the bit,
and an agent's PlanFollower makes the same plan as the simulator's, in any arrival order."""

import numpy as np
import pytest

from blf_core.model.plan import Plan
from blf_core.model.trajectory import Trajectory
from blf_core.scenario import mission as M
from blf_ros import mission as rm


OFFSETS = [[1.0, 0.0, 0.0], [-0.5, 0.87, 0.0], [-0.5, -0.87, 0.0]]


def _poly_rows():
    T = 2.0
    cx = [0, 0, 0, 10 / T**3, -15 / T**4, 6 / T**5, 0, 0]
    return [[T] + cx + [0.0] * 24]


COMMANDS = [
    {"command": "takeoff", "height": 1.5, "duration": 3.0},
    {"command": "takeoff", "height": 0.0, "duration": 3.0},
    {"command": "hover"},
    {"command": "go_to", "centre": [1.0, -2.0, 1.5], "speed": 0.7},
    {"command": "go_to", "centre": [1.0, -2.0, 1.5], "duration": 4.0},
    {"command": "formation", "offsets": [[1.5, 0, 0], [0, 1.5, 0], [-1.5, 0, 0.25]], "duration": 2.0},
    {"command": "follow", "path": "helix", "blend": 2.0, "relative": True},
    {"command": "follow", "path": {"x": {"sines": [[2.0, 0.5, 0.0]]}, "z": {"offset": 1.0, "rate": 0.05}}},
    {"command": "follow", "waypoints": [[1.0, 1.0, 0.0, 1.0], [2.5, 0.0, 1.0, 2.0]], "relative": True},
    {"command": "follow", "polynomial": _poly_rows(), "blend": 1.0},
    {"command": "land", "duration": 4.0},
    {"command": "emergency"},
]


@pytest.mark.parametrize("item", COMMANDS, ids=[f"{c['command']}{k}" for k, c in enumerate(COMMANDS)])
def test_a_command_survives_the_wire(item):
    cmd = M.parse_command(item, 3, timed=False)
    back = rm.from_message(rm.to_message(cmd), 3)
    assert back.name == cmd.name
    a, b = Plan(Trajectory({"path": {}, "offsets": OFFSETS}, 3)), Plan(Trajectory({"path": {}, "offsets": OFFSETS}, 3))
    ca, cb = M.change(cmd, a, 1.0), M.change(back, b, 1.0)
    if ca is None:
        assert cb is None
        return
    M.apply(a, ca)
    M.apply(b, cb)
    assert ca.ends == cb.ends
    for t in np.linspace(0.0, ca.ends + 1.0, 97):
        for x, y in zip(a(t), b(t)):
            assert np.array_equal(x, y), (item, t)


def test_a_follower_applies_versions_in_order_whatever_their_arrival():
    base = Trajectory({"path": {}, "offsets": OFFSETS}, 3)
    sim, agent = Plan(base), Plan(base)
    items = [COMMANDS[0], COMMANDS[5], COMMANDS[3]]
    updates = []
    for k, (item, ts) in enumerate(zip(items, (0.5, 4.0, 7.0))):
        cmd = M.parse_command(item, 3, timed=False)
        M.apply(sim, M.change(cmd, sim, ts))
        updates.append(rm.update_message(7, k + 1, ts, cmd))
    f = rm.PlanFollower(agent, 3, [1, 2, 3])
    assert f.offer(updates[2]) == [] and f.version == 0  # early: waits for 1 and 2
    assert f.offer(updates[0]) == [1]
    assert f.offer(updates[1]) == [2, 3]
    assert f.offer(updates[0]) == [] and f.version == 3  # a repeat changes nothing
    for t in np.linspace(0.0, 20.0, 201):
        for x, y in zip(sim(t), agent(t)):
            assert np.array_equal(x, y)


def test_a_malformed_message_is_refused_naming_the_field():
    from blf_swarm_msgs.msg import MissionCommand

    with pytest.raises(M.ConfigError, match="offsets: 7 values are not rows of 3"):
        rm.from_message(MissionCommand(command="formation", duration=1.0, offsets=[0.0] * 7), 3)
    with pytest.raises(M.ConfigError, match=r"duration: must be in \[0.1, 3600\], got -1"):
        rm.from_message(MissionCommand(command="go_to", centre=[0.0, 0.0, 1.0], duration=-1.0), 3)
