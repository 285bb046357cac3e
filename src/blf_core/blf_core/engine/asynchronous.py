"""The offline asynchronous engine (``blf-run --timing async``): an event loop in simulated time.

The protocol is :mod:`blf_core.protocol.asynchronous` (what an agent does at a tick, what the
plant holds); this module plays it deterministically for ``timing.seed``. Every happening is a
named event type with one handler (``Engine.on_<event>``), queued as (time ns, priority,
sequence number, event); the priority orders the events of one instant as the protocol says
(state sample, publish, rows, control, delivery), the sequence number keeps the order of
pushing among equals. Between events the plant (:class:`blf_core.engine.plant.AsyncPlant`)
integrates on its physics step with each agent's newest control held.

Events and what their handler does:

==================  =====================================================================
StateArrives        the plant's sample of an agent's state reaches that agent
Tick                an agent's timer fires: it publishes its consensus row to its readers
RowArrives          a neighbour's row reaches an agent (after the link's delay; lost rows
                    never become an event)
Control             the agent computes its control (after the rows of the same instant)
                    and its timer is set for the next tick
ControlArrives      the control reaches the plant (after the control link's delay)
Kill, Start         the fault schedule: an agent's process ends, or a new one starts
TopologyAsked       a scheduled topology change is asked for and judged
TopologySwitch      an accepted change takes effect on the plant side
==================  =====================================================================
"""

import heapq
import sys
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from blf_core.control import checker
from blf_core.control.distributed import Agent
from blf_core.engine.common import Outcome, preflight, progress_bar
from blf_core.engine.plant import AsyncPlant
from blf_core.model.links import Delay, Loss
from blf_core.protocol.asynchronous import JoinRefused, agent_side, directed_links, seeds
from blf_core.record.store import Recorder
from blf_core.scenario.timing import NS

# event priorities at one instant (blf_core.protocol.asynchronous, module docstring)
STATE, PUBLISH, CONSENSUS, CONTROL, DELIVER = range(5)


@dataclass(slots=True)
class StateArrives:
    priority: ClassVar[int] = STATE
    agent: int
    stamp_ns: int
    x: np.ndarray


@dataclass(slots=True)
class Tick:
    priority: ClassVar[int] = PUBLISH
    agent: object  # the AsyncAgent incarnation whose timer fired


@dataclass(slots=True)
class RowArrives:
    priority: ClassVar[int] = CONSENSUS
    to: int
    sender: int
    stamp_ns: int
    row: np.ndarray
    topology_version: int
    epochs: np.ndarray


@dataclass(slots=True)
class Control:
    priority: ClassVar[int] = CONTROL
    agent: object  # the AsyncAgent incarnation that ticked


@dataclass(slots=True)
class ControlArrives:
    priority: ClassVar[int] = DELIVER
    agent: int
    tick_ns: int
    u: np.ndarray
    D: np.ndarray
    state_ns: int
    lateness_ns: int
    stats: dict
    epochs: np.ndarray


@dataclass(slots=True)
class Kill:
    priority: ClassVar[int] = STATE
    agent: int


@dataclass(slots=True)
class Start:
    priority: ClassVar[int] = STATE
    agent: int


@dataclass(slots=True)
class TopologyAsked:
    priority: ClassVar[int] = STATE
    source: str  # the topology file of a "graph FILE@T" entry


@dataclass(slots=True)
class TopologySwitch:
    priority: ClassVar[int] = STATE


def to_ns(d):
    """Seconds -> integer ns."""
    return int(round(d * NS))


class Links:
    """The run's seeded links (blf_core.model.links): per directed consensus link a delay and a loss,
    per agent a state-link and a control-link delay."""

    def __init__(self, scn):
        tm, g = scn.timing, scn.graph
        self.seed, self.tm = tm.seed, tm
        links = directed_links(g)
        sd = seeds(tm.seed, g.n, len(links))
        self.delay = {ln: Delay(tm.delay, sd["delay"][k]) for k, ln in enumerate(links)}
        self.loss = {ln: Loss(tm.loss, sd["loss"][k]) for k, ln in enumerate(links)}
        self.state = {a: Delay(tm.state_delay, sd["state"][i]) for i, a in enumerate(g.agent_ids)}
        self.control = {a: Delay(tm.control_delay, sd["control"][i]) for i, a in enumerate(g.agent_ids)}
        self.sent = self.lost = 0

    def consensus(self, a, j):
        """The delay and loss of link a -> j (one a topology change made: seeded by its ends)."""
        if (a, j) not in self.delay:
            d, l_ = np.random.SeedSequence([int(self.seed), 0x6C696E6B, int(a), int(j)]).spawn(2)
            self.delay[(a, j)], self.loss[(a, j)] = Delay(self.tm.delay, d), Loss(self.tm.loss, l_)
        return self.delay[(a, j)], self.loss[(a, j)]


class Engine:
    """One offline asynchronous run of scenario *scn* into the recorder *rec* (module docstring)."""

    def __init__(self, scn, rec, log):
        self.scn, self.log, self.rec = scn, log, rec
        self.plant = AsyncPlant(scn, rec)
        self.swarm = self.plant.swarm
        self.links = Links(scn)
        self.heap, self.n_ev = [], 0
        self.agents, self.clocks, self.due = {}, {}, {}
        self.incarnation = dict.fromkeys(scn.graph.agent_ids, 0)
        self.handlers = {
            StateArrives: self.on_state,
            Tick: self.on_tick,
            RowArrives: self.on_row,
            Control: self.on_control,
            ControlArrives: self.on_control_arrives,
            Kill: self.on_kill,
            Start: self.on_start,
            TopologyAsked: self.on_topology_asked,
            TopologySwitch: self.on_topology_switch,
        }
        for a in scn.graph.agent_ids:
            self.agents[a], self.clocks[a] = self.make(a)
        for a in scn.graph.agent_ids:
            if a not in self.swarm.initial:
                self.agents[a] = None  # started later by the fault schedule
                continue
            self.schedule(self.agents[a])
        for kind, a, t in scn.timing.faults:
            self.push(to_ns(t), {"kill": Kill, "start": Start, "graph": TopologyAsked}[kind](a))

    def make(self, a, start_ns=0, incarnation=0):
        """Agent *a*'s asynchronous parts (protocol.asynchronous.agent_side): (AsyncAgent, Schedule)."""
        scn = self.scn
        i = scn.graph.index(a)
        agent = Agent(
            a, scn.graph, scn.gains, scn.params[i], scn.trajectory, scn.dt, rows=scn.row_inputs, control=scn.control
        )
        return agent_side(scn, agent, start_ns, incarnation, self.swarm.latest)

    def push(self, t_ns, event):
        heapq.heappush(self.heap, (t_ns, event.priority, self.n_ev, event))
        self.n_ev += 1

    def schedule(self, ag):
        """Set agent incarnation *ag*'s timer for its next tick."""
        due, fire = self.clocks[ag.id].next()
        self.due[ag.id] = due
        self.push(fire, Tick(ag))

    # ------------------------------------------------------------------ the loop
    def run(self, bar):
        """Integrate to the horizon, playing every event when its time has come."""
        plant, K = self.plant, self.plant.K
        while True:
            t = plant.t_ns
            if plant.row is not None:
                x = plant.begin()
                plant.observe()  # the true margins of x_k first, as the lockstep
                plant.check_present()
                for i, a in enumerate(self.scn.graph.agent_ids):
                    self.push(t + to_ns(self.links.state[a].sample()), StateArrives(a, t, x[i].copy()))
            while self.heap and self.heap[0][0] <= t:
                te, _, _, event = heapq.heappop(self.heap)
                self.handlers[type(event)](te, event)
            k = plant.step()
            if k is not None and bar is not None and k:
                bar.update(1)
            if k == K:
                return

    # ------------------------------------------------------------------ handlers
    def on_state(self, t, ev):
        ag = self.agents[ev.agent]
        if ag is not None:
            ag.offer_state(ev.stamp_ns, ev.x)

    def on_tick(self, t, ev):
        ag = ev.agent
        a = ag.id
        if self.agents[a] is not ag:
            return  # a killed incarnation's timer
        try:
            msg = ag.publish(t)
        except JoinRefused as exc:
            self.swarm.refused(t, a, str(exc), self.log)
            self.agents[a] = self.swarm.retire(a, ag)
            return
        if msg is not None:
            version, epochs = ag.membership_key()
            for j in ag.neighbours_ahead():  # who reads its topic (ROS: subscribes)
                self.links.sent += 1
                delay, loss = self.links.consensus(a, j)
                if loss.lost():
                    self.links.lost += 1
                    continue
                self.push(t + to_ns(delay.sample()), RowArrives(j, a, ag.state_ns, msg.copy(), version, epochs.copy()))
        self.push(t, Control(ag))

    def on_row(self, t, ev):
        ag = self.agents[ev.to]
        if ag is not None:
            ag.offer_neighbour(ev.sender, ev.stamp_ns, ev.row, ev.epochs, ev.topology_version)

    def on_control(self, t, ev):
        ag = ev.agent
        a = ag.id
        if self.agents[a] is not ag:
            return
        res = ag.control(t)
        if res is not None:
            u, D, stats = res
            self.push(
                t + to_ns(self.links.control[a].sample()),
                ControlArrives(a, t, u.copy(), D.copy(), ag.state_ns, t - self.due[a], stats, ag.mem.epochs.copy()),
            )
        self.schedule(ag)

    def on_control_arrives(self, t, ev):
        plant = self.plant
        plant.deliver(ev.agent, ev.tick_ns, ev.u, ev.D)
        plant.ticks.add(ev.agent, plant.tb.seconds(ev.tick_ns), ev.lateness_ns / NS, ev.stats, (t - ev.state_ns) / NS)
        plant.merge(t, ev.epochs)

    def on_kill(self, t, ev):
        self.plant.fault(t, "kill", ev.agent)
        self.agents[ev.agent] = self.swarm.retire(ev.agent, self.agents[ev.agent])

    def on_start(self, t, ev):
        a = ev.agent
        self.plant.fault(t, "start", a)
        self.incarnation[a] += 1
        self.agents[a], self.clocks[a] = self.make(a, t, self.incarnation[a])
        self.schedule(self.agents[a])

    def on_topology_asked(self, t, ev):
        g = self.scn.topology_changes[ev.source]
        version, at = self.swarm.ask_topology(t, g, ev.source, self.plant.x)
        if version is None:
            self.log(f"warning: topology change {ev.source} at t = {t / NS:g} s refused: {at}")
            return
        for ag in self.agents.values():
            if ag is not None:
                ag.take_topology(g, version, at)
        self.push(at, TopologySwitch())

    def on_topology_switch(self, t, ev):
        self.plant.switch(t)

    # ------------------------------------------------------------------ the end
    def metrics(self):
        """The simulated duration (s) and metrics.json's ``timing`` and ``membership`` (present when
        agents left or joined or the graph changed) after the loop."""
        plant, tm = self.plant, self.scn.timing
        for a in self.scn.graph.agent_ids:
            self.swarm.retire(a, self.agents[a])
        last = self.swarm.last  # each agent's last incarnation, for its counts
        duration = min(plant.t_ns, plant.K * plant.dt_ns) / NS
        fallback = plant.fallback_metrics()
        per_agent = {
            a: {
                **(
                    {
                        "skipped_ticks": last[a].skipped,
                        "same_state_ticks": last[a].same_state,
                        "euler_bound_exceeded": last[a].euler_exceeded,
                    }
                    if a in last
                    else {}
                ),
                **fallback[a],
                "clock_phase_ms": self.clocks[a].phase_ns / 1e6,
                "clock_skew_ppm": self.clocks[a].skew * 1e6,
            }
            for a in self.scn.graph.agent_ids
        }
        consensus = {"sent": self.links.sent, "lost": self.links.lost, "delay": tm.delay, "loss": tm.loss}
        timing = plant.timing_metrics("async", duration, per_agent, consensus=consensus)
        memb = plant.membership_metrics(self.rec)
        return duration, {"timing": timing, **({"membership": memb} if memb else {})}


def run(scn, out_dir, progress=None, force=False, log=None):
    """Run a scenario offline with the asynchronous protocol (module docstring) and write its record
    into *out_dir* (as :func:`blf_core.engine.lockstep.run`, plus ``ticks.csv`` and metrics
    ``timing``, and ``membership`` when agents left, joined or the graph changed)."""
    log = log or (lambda s: print(s, file=sys.stderr))
    conds = preflight(scn, out_dir, force, log)
    rec = Recorder(scn, out_dir, head={"engine": "offline", "timing": "async"})
    engine = Engine(scn, rec, log)
    bar = progress_bar(progress, scn.steps, f"{scn.name} [async]")
    with Outcome(rec, log, bar) as end:
        engine.run(bar)
    duration, extra = engine.metrics()
    if scn.ground is not None:
        extra["ground"] = engine.plant.plant.ground_summary(rec.ids)
    engine.plant.write_ticks(rec.out, log)
    wall = end.wall
    return end.write(
        out_dir,
        {
            "wall_time_s": wall,
            "real_time_factor": duration / wall if wall > 0 else None,
            "barrier_check_t0": checker.as_records(conds),
            **extra,
        },
    )
