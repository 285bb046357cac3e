"""``--agents-per-process auto`` (blf_sim.plan.auto_grouping): one process per agent where a
deployment's shape costs nothing or is needed, grouped in real time beyond the cores; the
groups of swarm_plan cover every agent once."""

import pytest

from blf_core.scenario.config import load_scenario
from blf_core.scenario.generated import helix_line
from blf_core.scenario.config import Scenario
from blf_sim.plan import auto_grouping, swarm_plan

from helpers import ROOT


def _scn(n, mode="realtime", rate=None):
    raw = helix_line(n, 0.01, 100)
    raw["timing"] = {"mode": mode, **({"control_rate": rate} if rate else {})}
    return Scenario(raw)


@pytest.mark.parametrize("n", [3, 10, 30])
def test_the_lockstep_keeps_one_process_per_agent(n):
    assert auto_grouping(_scn(n, "lockstep"), 2)[0] == 1


def test_kills_and_starts_keep_one_process_per_agent():
    scn = load_scenario(ROOT / "config" / "s1_distributed.yaml")
    scn.timing.mode, scn.timing.faults = "realtime", [("kill", 2, 1.0)]
    scn.graph  # noqa: B018 (the scenario is whole)
    k, why = auto_grouping(scn, 2)
    assert k == 1 and "kills and starts" in why


@pytest.mark.parametrize(
    ("n", "cores", "rate", "k"),
    [
        (3, 2, None, 3),  # one process beside the simulator's
        (3, 4, None, 1),  # room for a process each
        (10, 2, None, 10),
        (20, 2, None, 20),  # 2000 ticks a second: one process still
        (30, 2, None, 15),  # 3000: two
        (10, 2, 400.0, 5),  # the ticks a second count, not the agents
        (10, 4, None, 4),  # three processes beside the simulator's
        (30, 8, None, 5),
        (3, 1, None, 3),
    ],
)
def test_real_time_groups_the_agents_beyond_the_cores(tmp_path, n, cores, rate, k):
    got, why = auto_grouping(_scn(n, rate=rate), cores)
    assert got == k, why
    procs = -(-n // got)
    assert f"{procs} agent processes" in why or why.startswith("one per agent")
    specs = swarm_plan(_scn(n, rate=rate), tmp_path, mcap=False, agents_per_process=got)
    hosted = [s for s in specs if s.module == "blf_agent.agent_node"]
    assert len(hosted) == procs
