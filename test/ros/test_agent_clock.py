"""A real-time agent's own clock (blf_agent.realtime.RealtimeAgent), without ROS: the simulated
time from the announced epoch, when its next tick is due (the wait for its period's state, the
hold past the newest state), the ticks it misses. The running swarm's behaviour is in
test_realtime.py."""

import types

import pytest

from blf_agent import realtime as ar
from blf_core.scenario.timing import NS

DT = 10_000_000  # ns: the state period (dt = 0.01 s)
NOW = 5_000 * NS  # the steady clock, frozen (no test depends on how fast this host runs)
OFFSET = 1_700_000_000 * NS  # system time less steady time


@pytest.fixture(autouse=True)
def frozen(monkeypatch):
    monkeypatch.setattr(ar.time, "monotonic_ns", lambda: NOW)
    monkeypatch.setattr(ar.time, "time_ns", lambda: NOW + OFFSET)


class Schedule:
    """Firing times every period from *first* (due = fire: no jitter)."""

    def __init__(self, first, period=DT):
        self.t, self.period = first - period, period

    def next(self):
        self.t += self.period
        return self.t, self.t


class Clocked(ar.RealtimeAgent):
    """The clock part of the mixin over a stand-in protocol and run."""

    def __init__(self, state_ns, fire, rtf=1.0):
        self.dt_ns, self.state_wait_ns, self.rtf = DT, int(ar.STATE_WAIT * DT), rtf
        self.hold_ns = ar.CLOCK_HOLD_NS
        self.rt = types.SimpleNamespace(state_ns=state_ns)
        self.run = types.SimpleNamespace(run_id=7, ours=lambda run_id, topic: run_id == 7)
        self.topic = {"swarm_status": "/swarm/status"}
        self.early_clock, self.missed, self.ticks = None, 0, []
        self.schedule = Schedule(fire)
        self.due, self.fire = self.schedule.next()
        self.epoch_ns = NOW  # simulated t = 0 now

    def tick(self, now, due):
        self.ticks.append((now, due))


def test_a_tick_is_due_at_its_firing_time_once_its_periods_state_is_here():
    a = Clocked(state_ns=3 * DT, fire=3 * DT + 2_000_000)
    assert a.next_tick_ns() == a.epoch_ns + 3 * DT + 2_000_000


def test_a_tick_waits_for_its_periods_state_at_most_half_a_period():
    a = Clocked(state_ns=2 * DT, fire=3 * DT + 2_000_000)  # state 3 not here yet
    assert a.next_tick_ns() == a.epoch_ns + 3 * DT + 2_000_000 + DT // 2
    a.rt.state_ns = 3 * DT  # it arrives: due at once
    assert a.next_tick_ns() == a.epoch_ns + 3 * DT + 2_000_000


def test_the_clock_holds_past_the_newest_state():
    a = Clocked(state_ns=0, fire=ar.CLOCK_HOLD_NS + 1)
    assert a.next_tick_ns() is None
    a.rt.state_ns = None
    assert a.next_tick_ns() is None


@pytest.mark.parametrize("rtf", [0.5, 1.0, 5.0])
def test_the_deadline_is_in_wall_time_at_any_rtf(rtf):
    a = Clocked(state_ns=4 * DT, fire=4 * DT, rtf=rtf)
    assert a.next_tick_ns() == a.epoch_ns + int(4 * DT / rtf)


def test_the_epoch_moves_onto_the_steady_clock_and_waits_for_the_run_id():
    a = Clocked(state_ns=0, fire=0)
    wall_epoch = NOW + OFFSET - 2 * NS  # simulated t = 0 two seconds ago, in system time
    msg = types.SimpleNamespace(run_id=7, epoch_ns=wall_epoch, rtf=2.0)
    a.run.run_id = None
    a.on_swarm_status(msg)
    assert a.early_clock is msg  # kept until the run id is known
    a.run.run_id = 7
    a.epoch_ns = None
    a.next_tick_ns()
    assert a.rtf == 2.0 and a.early_clock is None
    assert a.epoch_ns == NOW - 2 * NS and a.sim_now_ns() == 2 * 2 * NS  # 2 s of wall at rtf 2
    a.on_swarm_status(types.SimpleNamespace(run_id=8, epoch_ns=1, rtf=1.0))  # another run's: ignored
    assert a.rtf == 2.0


def test_a_held_up_process_misses_the_ticks_its_clock_passed():
    a = Clocked(state_ns=100 * DT, fire=DT)
    a.epoch_ns = NOW - int(5.5 * DT)  # the clock is at 5.5 periods
    a.on_tick_due()
    assert len(a.ticks) == 1 and a.ticks[0][1] == DT
    assert a.missed == 4 and a.fire == 6 * DT  # ticks 2..5 passed


def test_the_wait_and_the_hold_follow_dt_and_the_control_period():
    """A dt of 0.1 s: the hold is two dt (a state is up to a dt old while the simulator runs); a
    control period shorter than dt caps the wait at half of it."""
    a = Clocked(state_ns=0, fire=9 * DT)
    a.dt_ns, a.hold_ns = 10 * DT, max(ar.CLOCK_HOLD_NS, 20 * DT)
    assert a.next_tick_ns() == NOW + 9 * DT  # 90 ms past the state of its period: not held
    a.fire = 19 * DT  # period 1's state (at 100 ms) not here: it waits
    a.state_wait_ns = int(ar.STATE_WAIT * min(10 * DT, 2 * DT))
    assert a.next_tick_ns() == NOW + 19 * DT + DT
