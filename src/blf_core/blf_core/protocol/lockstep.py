"""The step protocol: which message a node may use, and when a step may advance.

A swarm run is a conversation between one plant side (the simulator node, or the
offline engine's plant) and N agents. The protocol objects here decide, from the
messages offered to them, what a node does next; they know nothing of ROS, of
the control law or of the wire encoding. Every agent node drives an
:class:`AgentLockstep`; the simulator node and the offline engine drive a
:class:`PlantLockstep` (the engine's agents answer all at once, in one kernel
call, so it offers whole steps). They are unit-tested without rclpy
(test/core/test_protocol.py).

Lockstep of step k (the default timing; a run is deterministic and equals the
offline run bit for bit):

1. the plant side publishes every agent's state k;
2. agent a, holding its state k, publishes its consensus message k;
3. agent a, holding the consensus messages k of all its graph neighbours,
   computes its control k (advancing its filters) and publishes it;
4. the plant side, holding every agent's control k, records step k and
   integrates to k + 1.

Every message carries its step. Offers are classified (:class:`Offer`): a
message of an earlier step, or a second message for a step and sender already
held, is dropped; a message of a later step is buffered until its step comes; a
message from a sender that is not expected (not a neighbour, not an agent of
the run) is dropped. An agent that receives a state of step k > 0 before any
state 0 was restarted into a running swarm: :class:`JoinedRunningSwarm`.
``missing()`` names exactly what the current step still waits for, and
``overdue(timeout)`` returns that text once nothing has advanced for *timeout*
seconds of the protocol's clock.

Interface for other timings: :class:`AgentProtocol` and :class:`PlantProtocol`
are what the nodes and the engine call: ``offer_*`` methods that classify and
hold messages, ``next_work()`` (agent side: :data:`Work` items to carry out, in
order) or ``complete()`` / ``take()`` (plant side), ``missing()``, ``overdue()``
and ``finished``. The lockstep classes implement them; an asynchronous protocol
implements the same methods, holding the latest message per sender instead of
one per step and producing work on its own clock.
"""

import enum
import time
from collections import namedtuple

from blf_core.errors import RunStopped


class Offer(enum.Enum):
    """What a protocol did with an offered message."""

    ACCEPTED = "accepted"  # held (for the current or a later step)
    LATE = "late"  # its step is already past
    DUPLICATE = "duplicate"  # a message of that step and sender is already held or used
    FOREIGN = "foreign"  # not from a sender this node listens to
    NOT_STARTED = "not started"  # the plant side has not started the run yet


class JoinedRunningSwarm(RunStopped):
    """An agent saw a state of step k > 0 before step 0: it was (re)started into a running swarm."""


Work = namedtuple("Work", "kind step payload")
"""One thing an agent node must do now: ``kind`` is ``"publish"`` (payload: its own
state of ``step``; publish the consensus message of that step) or ``"control"``
(payload: the neighbours' messages of ``step`` in the order of ``neighbour_ids``;
compute and publish the control of that step)."""


class _Clocked:
    """Progress bookkeeping shared by both sides: the time of the last advance."""

    def __init__(self, clock):
        self.clock = clock or time.monotonic
        self.last_progress = self.clock()

    def progressed(self):
        self.last_progress = self.clock()

    def overdue(self, timeout):
        """``missing()`` once nothing advanced for more than *timeout* s, else None."""
        if self.clock() - self.last_progress <= timeout:
            return None
        return self.missing()


class AgentProtocol(_Clocked):
    """What an agent node asks of a timing protocol (the lockstep here; an
    asynchronous one holds the latest message per sender instead)."""

    finished = False

    def offer_state(self, step, state):
        """Offer the agent's own state stamped *step*; returns an :class:`Offer`."""
        raise NotImplementedError

    def offer_neighbour(self, step, sender, message):
        """Offer neighbour *sender*'s consensus message stamped *step*; returns an :class:`Offer`."""
        raise NotImplementedError

    def next_work(self):
        """The next :data:`Work` item to carry out now, or None."""
        raise NotImplementedError

    def missing(self):
        """What the node waits for, as words (for timeouts and logs)."""
        raise NotImplementedError


class PlantProtocol(_Clocked):
    """What the plant side (simulator node, offline engine) asks of a timing protocol."""

    started = finished = False

    def start(self):
        raise NotImplementedError

    def offer_control(self, step, agent_id, control):
        """Offer agent *agent_id*'s control stamped *step*; returns an :class:`Offer`."""
        raise NotImplementedError

    def offer_all(self, step, controls):
        """Offer every agent's control stamped *step* at once (the offline engine's agents
        all answer in one call), in agent order; returns an :class:`Offer`."""
        raise NotImplementedError

    def complete(self):
        """Whether the plant may take controls and integrate now."""
        raise NotImplementedError

    def take(self):
        """(step, [control of each agent]) to integrate with."""
        raise NotImplementedError

    def missing(self):
        raise NotImplementedError


class AgentLockstep(AgentProtocol):
    """The agent side of the lockstep for agent *agent_id* with graph neighbours
    *neighbour_ids*, over steps 0..*last_step*.

    Drive it with ``offer_state`` / ``offer_neighbour`` as messages arrive, then
    carry out every ``next_work()`` item until it returns None.
    """

    def __init__(self, agent_id, neighbour_ids, last_step, clock=None):
        super().__init__(clock)
        self.agent_id = agent_id
        self.neighbour_ids = list(neighbour_ids)
        self._nbrs = frozenset(self.neighbour_ids)
        self.last_step = int(last_step)
        self.step = 0  # the step whose state we wait for / whose control we owe
        self.published = False  # the consensus message of self.step is out
        self.states = {}  # step -> own state
        self.inbox = {}  # step -> {neighbour id: message}
        self.started = False  # a state of step 0 was seen

    @property
    def finished(self):
        """The control of the last step is done."""
        return self.step > self.last_step

    def offer_state(self, step, state):
        """Offer the agent's own state of *step*; raises :class:`JoinedRunningSwarm`."""
        if step < self.step or (step == self.step and self.published):
            return Offer.LATE if step < self.step else Offer.DUPLICATE
        if step in self.states:
            return Offer.DUPLICATE
        if not self.started:
            if step > 0:
                raise JoinedRunningSwarm(
                    f"agent {self.agent_id}: joined a running swarm at step {step} (expected step 0): restarting an "
                    "agent mid-run is not supported; restart the whole run"
                )
            self.started = True
        self.states[step] = state
        return Offer.ACCEPTED

    def offer_neighbour(self, step, sender, message):
        """Offer neighbour *sender*'s consensus message of *step*."""
        if sender not in self._nbrs:
            return Offer.FOREIGN
        if step < self.step:
            return Offer.LATE
        held = self.inbox.setdefault(step, {})
        if sender in held:
            return Offer.DUPLICATE
        held[sender] = message
        return Offer.ACCEPTED

    def next_work(self):
        """The next :data:`Work` item the node must carry out now, or None (wait)."""
        if self.finished:
            return None
        k = self.step
        if not self.published:
            state = self.states.pop(k, None)
            if state is None:
                return None
            self.published = True
            return Work("publish", k, state)
        have = self.inbox.get(k, {})
        if len(have) < len(self.neighbour_ids):
            return None
        self.inbox.pop(k, None)
        self.step, self.published = k + 1, False
        self.progressed()
        return Work("control", k, [have[j] for j in self.neighbour_ids])

    def missing(self):
        """What the current step waits for, as words."""
        if self.finished:
            return "nothing (finished)"
        if not self.published:
            return f"state of step {self.step} from the simulator"
        have = self.inbox.get(self.step, {})
        return f"consensus of step {self.step} from neighbour(s) {[j for j in self.neighbour_ids if j not in have]}"


class PlantLockstep(PlantProtocol):
    """The plant side of the lockstep (simulator node, offline engine) for the
    agents *agent_ids* over steps 0..*last_step*.

    ``start()`` once every agent is there (state 0 is then published), then
    ``offer_control`` for every control that arrives; when ``complete()``,
    ``take()`` returns the step's controls in the order of *agent_ids* and moves
    on to the next step.
    """

    def __init__(self, agent_ids, last_step, clock=None):
        super().__init__(clock)
        self.agent_ids = list(agent_ids)
        self._ids = frozenset(self.agent_ids)
        self.last_step = int(last_step)
        self.step = None  # None until start()
        self.inbox = {}  # step -> {agent id: control}

    @property
    def started(self):
        return self.step is not None

    @property
    def finished(self):
        """Every step up to the last one was taken."""
        return self.step is not None and self.step > self.last_step

    def start(self):
        self.step = 0
        self.progressed()

    def offer_control(self, step, agent_id, control):
        """Offer agent *agent_id*'s control of *step*."""
        if self.step is None:
            return Offer.NOT_STARTED
        if agent_id not in self._ids:
            return Offer.FOREIGN
        if step < self.step:
            return Offer.LATE
        held = self.inbox.setdefault(step, {})
        if not isinstance(held, dict) or agent_id in held:
            return Offer.DUPLICATE
        held[agent_id] = control
        return Offer.ACCEPTED

    def offer_all(self, step, controls):
        """Offer every agent's control of *step* at once, in the order of *agent_ids*: the
        offline engine, whose agents all answer in one call. Late or already (partly)
        held steps are refused whole."""
        if self.step is None:
            return Offer.NOT_STARTED
        if step < self.step:
            return Offer.LATE
        if step in self.inbox:
            return Offer.DUPLICATE
        if len(controls) != len(self.agent_ids):
            raise ValueError(f"PlantLockstep.offer_all: {len(controls)} controls for {len(self.agent_ids)} agents")
        self.inbox[step] = controls  # a whole step, already in agent_ids order
        return Offer.ACCEPTED

    def complete(self):
        """Every agent's control of the current step is held."""
        if self.step is None or self.finished:
            return False
        return len(self.inbox.get(self.step, ())) == len(self.agent_ids)

    def take(self):
        """(step, [control of each agent in agent_ids order]); the step then advances."""
        k = self.step
        have = self.inbox.get(k) if k is not None and k <= self.last_step else None
        if have is None or len(have) < len(self.agent_ids):
            raise RuntimeError(f"PlantLockstep.take: step {self.step} is not complete ({self.missing()})")
        del self.inbox[k]
        self.step = k + 1
        self.progressed()
        return k, [have[a] for a in self.agent_ids] if isinstance(have, dict) else have

    def missing(self):
        """What the current step (``self.step``) waits for, as words."""
        if self.step is None:
            return "the start of the run"
        if self.finished:
            return "nothing (finished)"
        have = self.inbox.get(self.step, {})
        if not isinstance(have, dict):
            return "nothing (every control is in)"
        return f"the control of agent(s) {[a for a in self.agent_ids if a not in have]}"
