"""The step protocol (blf_core.protocol.lockstep) without ROS: buffering by step, late and
duplicate messages, a restarted agent, when a step may advance, what is missing."""

import random

import numpy as np
import pytest

from blf_core.protocol.lockstep import AgentLockstep, JoinedRunningSwarm, Offer, PlantLockstep, Work


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def drain(p):
    out = []
    while (w := p.next_work()) is not None:
        out.append(w)
    return out


def test_agent_publishes_on_its_state_then_controls_once_every_neighbour_is_in():
    p = AgentLockstep(2, [1, 3], last_step=1)
    assert p.next_work() is None and p.missing() == "state of step 0 from the simulator"
    assert p.offer_state(0, "x0") is Offer.ACCEPTED
    assert drain(p) == [Work("publish", 0, "x0")]
    assert p.missing() == "consensus of step 0 from neighbour(s) [1, 3]"
    assert p.offer_neighbour(0, 3, "m3") is Offer.ACCEPTED
    assert drain(p) == [] and p.missing() == "consensus of step 0 from neighbour(s) [1]"
    assert p.offer_neighbour(0, 1, "m1") is Offer.ACCEPTED
    # the neighbours' messages come in the order of neighbour_ids, whatever the arrival order
    assert drain(p) == [Work("control", 0, ["m1", "m3"])]
    assert p.step == 1 and not p.finished


def test_agent_drops_late_duplicate_and_foreign_messages_and_buffers_early_ones():
    p = AgentLockstep(2, [1, 3], last_step=5)
    assert p.offer_neighbour(1, 1, "early") is Offer.ACCEPTED  # step 1 before step 0 is done
    assert p.offer_neighbour(0, 7, "m7") is Offer.FOREIGN  # not a neighbour
    assert p.offer_neighbour(0, 2, "me") is Offer.FOREIGN  # its own id is not a neighbour either
    p.offer_state(0, "x0")
    assert p.offer_state(0, "x0 again") is Offer.DUPLICATE  # already published
    p.offer_neighbour(0, 1, "m1")
    assert p.offer_neighbour(0, 1, "m1 again") is Offer.DUPLICATE
    p.offer_neighbour(0, 3, "m3")
    assert [w.kind for w in drain(p)] == ["publish", "control"]
    assert p.offer_neighbour(0, 3, "m3 late") is Offer.LATE
    assert p.offer_state(0, "x0 late") is Offer.LATE
    assert p.offer_state(2, "x2") is Offer.ACCEPTED  # early state: held
    assert p.offer_state(2, "x2 again") is Offer.DUPLICATE
    p.offer_state(1, "x1")
    p.offer_neighbour(1, 3, "m3/1")
    assert drain(p) == [Work("publish", 1, "x1"), Work("control", 1, ["early", "m3/1"]), Work("publish", 2, "x2")]


def test_agent_that_sees_a_later_step_first_was_restarted_into_a_running_swarm():
    p = AgentLockstep(3, [2], last_step=100)
    with pytest.raises(JoinedRunningSwarm, match=r"agent 3: joined a running swarm at step 41 \(expected step 0\)"):
        p.offer_state(41, "x41")
    q = AgentLockstep(3, [2], last_step=100)
    q.offer_state(0, "x0")
    assert q.offer_state(1, "x1") is Offer.ACCEPTED  # once started, a later step is just early


def test_agent_finishes_after_the_control_of_the_last_step():
    p = AgentLockstep(1, [], last_step=2)  # a lone agent needs no neighbour
    for k in range(3):
        p.offer_state(k, k)
        assert [w.kind for w in drain(p)] == ["publish", "control"]
    assert p.finished and p.next_work() is None
    assert p.offer_state(3, 3) is Offer.ACCEPTED and p.next_work() is None


def test_overdue_names_what_is_missing_only_after_the_timeout_since_the_last_advance():
    clock = FakeClock()
    p = AgentLockstep(2, [1, 3], last_step=10, clock=clock)
    p.offer_state(0, "x0")
    drain(p)
    p.offer_neighbour(0, 1, "m1")
    clock.t = 5.0
    assert p.overdue(5.0) is None
    clock.t = 5.01
    assert p.overdue(5.0) == "consensus of step 0 from neighbour(s) [3]"
    p.offer_neighbour(0, 3, "m3")
    drain(p)  # advancing resets the clock
    clock.t = 10.0
    assert p.overdue(5.0) is None
    clock.t = 10.02
    assert p.overdue(5.0) == "state of step 1 from the simulator"


def test_plant_side_takes_a_step_only_when_every_control_is_in():
    clock = FakeClock()
    p = PlantLockstep([1, 2, 3], last_step=1, clock=clock)
    assert p.offer_control(0, 1, "u1") is Offer.NOT_STARTED and not p.complete()
    p.start()
    assert p.missing() == "the control of agent(s) [1, 2, 3]"
    assert p.offer_control(0, 9, "u9") is Offer.FOREIGN
    assert p.offer_control(0, 3, "u3") is Offer.ACCEPTED
    assert p.offer_control(0, 3, "u3 again") is Offer.DUPLICATE
    assert p.offer_control(1, 1, "u1 next") is Offer.ACCEPTED  # early: held for step 1
    p.offer_control(0, 1, "u1")
    assert not p.complete() and p.missing() == "the control of agent(s) [2]"
    with pytest.raises(RuntimeError, match="step 0 is not complete"):
        p.take()
    clock.t = 3.0
    assert p.overdue(2.0) == "the control of agent(s) [2]"
    p.offer_control(0, 2, "u2")
    assert p.complete() and p.take() == (0, ["u1", "u2", "u3"])
    assert p.overdue(2.0) is None and p.offer_control(0, 2, "late") is Offer.LATE
    for a in (2, 3):
        p.offer_control(1, a, f"u{a} next")
    assert p.take() == (1, ["u1 next", "u2 next", "u3 next"]) and p.finished and not p.complete()


def test_plant_side_takes_a_whole_step_offered_at_once():
    p = PlantLockstep([4, 7], last_step=2)
    assert p.offer_all(0, ["u4", "u7"]) is Offer.NOT_STARTED
    p.start()
    with pytest.raises(ValueError, match="1 controls for 2 agents"):
        p.offer_all(0, ["u4"])
    assert p.offer_all(0, ["u4", "u7"]) is Offer.ACCEPTED
    assert p.offer_all(0, ["again", "again"]) is Offer.DUPLICATE
    assert p.offer_control(0, 7, "again") is Offer.DUPLICATE
    assert p.complete() and p.missing() == "nothing (every control is in)"
    assert p.take() == (0, ["u4", "u7"])
    assert p.offer_all(0, ["late", "late"]) is Offer.LATE
    p.offer_control(1, 4, "u4/1")
    assert p.offer_all(1, ["x", "y"]) is Offer.DUPLICATE  # a step partly held is refused whole
    p.offer_control(1, 7, "u7/1")
    assert p.take() == (1, ["u4/1", "u7/1"])


def _lockstep_trace(nbrs, steps, rng):
    """Run a whole swarm through the protocol objects alone, delivering every message
    in a random order with random duplicates; returns the controls each agent computed."""
    ids = sorted(nbrs)
    agents = {a: AgentLockstep(a, nbrs[a], steps) for a in ids}
    plant = PlantLockstep(ids, steps)
    plant.start()
    seen = {a: [] for a in ids}
    pending = [("state", a, 0, None) for a in ids]
    taken = []
    while pending:
        rng.shuffle(pending)
        kind, to, step, payload = pending.pop()
        if rng.random() < 0.2:
            pending.append((kind, to, step, payload))  # delivered twice
        if kind == "control":
            if plant.offer_control(step, to, payload) is Offer.ACCEPTED and plant.complete():
                k, us = plant.take()
                taken.append((k, us))
                if k < steps:
                    pending += [("state", a, k + 1, None) for a in ids]
            continue
        p = agents[to]
        p.offer_state(step, f"x{to}/{step}") if kind == "state" else p.offer_neighbour(step, payload[0], payload[1])
        for w in drain(p):
            if w.kind == "publish":
                pending += [("consensus", j, w.step, (to, f"m{to}/{w.step}")) for j in ids if to in nbrs[j]]
            else:
                assert w.payload == [f"m{j}/{w.step}" for j in nbrs[to]]  # exactly the neighbours' step-k messages
                seen[to].append(w.step)
                pending.append(("control", to, w.step, f"u{to}/{w.step}"))
    return seen, taken


@pytest.mark.parametrize("seed", range(5))
def test_any_delivery_order_gives_the_lockstep_sequence(seed):
    nbrs = {1: [2], 2: [1, 3, 4], 3: [2, 4], 4: [2, 3]}
    seen, taken = _lockstep_trace(nbrs, 6, random.Random(seed))
    assert all(seen[a] == list(range(7)) for a in nbrs)
    assert [k for k, _ in taken] == list(range(7))
    assert all(us == [f"u{a}/{k}" for a in sorted(nbrs)] for k, us in taken)


def test_offline_engine_stops_where_its_checks_say_and_keeps_the_rows_before(tmp_path):
    """The engine's per-step sequence: a state fault of step k keeps rows 0..k-1."""
    from blf_core.scenario.config import load_scenario
    from blf_core.protocol.stepping import StepSequence
    from blf_core.record.store import Recorder
    from blf_core.model.dynamics import Plant
    from blf_core.errors import NumericalFault

    scn = load_scenario("config/s1_distributed.yaml", ["horizon=0.05"])
    plant = Plant(scn.x0, scn.params)
    rec = Recorder(scn)
    seq = StepSequence(scn, plant, rec)
    seq.begin(0)
    seq.observe(0)
    seq.record(0, np.zeros((3, 4)), np.zeros((3, 12)))
    plant.x[1, 4] = np.nan
    with pytest.raises(NumericalFault, match="step 1"):
        seq.begin(1)
    assert rec.rows == 1
