"""Executors of the blf nodes: :class:`LeanExecutor` (the default) and the choice by ``BLF_EXECUTOR``."""

import inspect
import os
import time
import weakref

from rclpy.executors import ExternalShutdownException

from blf_core.errors import ConfigError


def make_executor():
    """The executor of a blf node, chosen by ``BLF_EXECUTOR``:

    - ``lean`` (default): :class:`LeanExecutor`, one reused wait set, no tasks;
    - ``single``: rclpy's SingleThreadedExecutor;
    - ``events``: rclpy.experimental.EventsExecutor (not recommended: it stalled the
      simulator and ignored SIGTERM with the Jazzy wheels).
    """
    kind = os.environ.get("BLF_EXECUTOR", "lean")
    if kind == "lean":
        return LeanExecutor()
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    if kind != "single":
        raise ConfigError(f"BLF_EXECUTOR: must be 'lean', 'single' or 'events', got {kind!r}")
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor()


DEFERRED = object()
"""What a service callback made with :func:`deferred` returns when it answers later itself
(``service.send_response(response, header)``)."""


def deferred(callback):
    """A service callback ``callback(request, response, header)`` that may return DEFERRED and answer
    later: the LeanExecutor passes it the request's header. rclpy's executors call it with
    (request, response) only, header None: it must then answer at once."""

    def cb(request, response, header=None):
        return callback(request, response, header)

    cb.deferred = True
    return cb


_DEADLINES = weakref.WeakKeyDictionary()
"""node -> (deadline, callback) of :func:`at_deadline`."""

DEADLINE_POLL = 0.0005
"""s: how often rclpy's executors (BLF_EXECUTOR=single, events) look at a node's deadline (a steady
timer); the LeanExecutor needs none."""


def at_deadline(node, deadline, callback):
    """Call ``callback()`` whenever the steady clock (``time.monotonic_ns()``) has reached
    ``deadline()`` (ns; None: nothing due). The LeanExecutor ends its wait at the earliest deadline
    of its nodes, one wake-up each, and calls the callbacks due after the messages taken in that
    wake-up; rclpy's executors get a steady timer that looks every DEADLINE_POLL s."""
    _DEADLINES[node] = (deadline, callback)
    if os.environ.get("BLF_EXECUTOR", "lean") != "lean":
        from blf_ros.runtime import wall_timer

        def poll():
            d = deadline()
            if d is not None and time.monotonic_ns() >= d:
                callback()

        wall_timer(node, DEADLINE_POLL, poll)


_LEAN = weakref.WeakKeyDictionary()
"""node -> the LeanExecutor that spins it (entities_changed finds it here)."""


def entities_changed(node):
    """Tell the executor of *node* that it created or destroyed a subscription, timer or service
    (after its first spin): a :class:`LeanExecutor` rebuilds its wait set before it waits again
    and does no more work in the current ``spin_once`` (what it left is still queued); rclpy's
    executors notice by themselves."""
    ex = _LEAN.get(node)
    if ex is not None:
        ex._stale = True


class LeanExecutor:
    """A single-threaded executor for nodes whose entities are fixed after construction.

    rclpy's SingleThreadedExecutor rebuilds its wait set in Python on every
    ``spin_once`` and wraps each callback in a Task (docs/PERFORMANCE.md has what
    that cost in the lockstep). This one builds the entity lists once (at the first spin after ``add_node``), re-adds
    the same handles to one ``rcl`` wait set per wait, and, for each ready
    subscription, takes *every* queued message and calls the callback directly.
    Callbacks run in the order: timers, subscriptions, services, QoS events,
    guard conditions; an exception raised by a callback leaves ``spin_once``, as
    with rclpy's executors.

    Waitables (rclpy's QoS event handlers: two or three per publisher and
    subscription) are costly to add to a wait set from Python, so they are added
    only to one wait every
    *event_period* seconds (0.1 s). QoS events are level-triggered (the status stays
    set until taken), so none is lost; a deadline-missed or liveliness report comes
    at most *event_period* later.

    Supported: subscriptions (plain callbacks), timers, services, guard conditions
    and waitables that follow rclpy's protocol (QoS event handlers). Clients and
    coroutine callbacks are not (use ``BLF_EXECUTOR=single``). Entities created
    or destroyed after the first spin are seen only after :func:`entities_changed`.
    """

    def __init__(self, context=None, event_period=0.1):
        from rclpy.signals import SignalHandlerGuardCondition
        from rclpy.utilities import get_default_context

        self._context = context or get_default_context()
        self._sigint_gc = SignalHandlerGuardCondition(self._context)
        self._nodes = []
        self._ws = None
        self._stale = False
        self._event_period = float(event_period)
        self._next_events = 0.0

    def add_node(self, node):
        if node in self._nodes:
            return False
        self._nodes.append(node)
        _LEAN[node] = self
        self._ws = None
        return True

    def remove_node(self, node):
        if node in self._nodes:
            self._nodes.remove(node)
            _LEAN.pop(node, None)
            self._ws = None

    def get_nodes(self):
        return list(self._nodes)

    def _build(self):
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.subscription import Subscription

        subs, timers, srvs, guards, waitables = [], [], [], [], []
        for n in self._nodes:
            if list(n.clients):
                raise ConfigError(f"LeanExecutor: node {n.get_name()} has service clients; use BLF_EXECUTOR=single")
            subs += list(n.subscriptions)
            timers += list(n.timers)
            srvs += list(n.services)
            guards += list(n.guards)
            waitables += list(n.waitables)
        for e in subs + timers + srvs:
            if inspect.iscoroutinefunction(e.callback):
                raise ConfigError(f"LeanExecutor: coroutine callback {e.callback!r}; use BLF_EXECUTOR=single")
        counts = [w.get_num_entities() for w in waitables]
        self._ws = _rclpy.WaitSet(
            len(subs) + sum(c.num_subscriptions for c in counts),
            len(guards) + 1 + sum(c.num_guard_conditions for c in counts),
            len(timers) + sum(c.num_timers for c in counts),
            sum(c.num_clients for c in counts),
            len(srvs) + sum(c.num_services for c in counts),
            sum(c.num_events for c in counts),
            self._context.handle,
        )
        with_info = Subscription.CallbackType.WithMessageInfo
        self._subs = [
            (s.handle, s.handle.pointer, s.msg_type, s.raw, s.callback, s._callback_type is with_info) for s in subs
        ]
        self._timers = [(t.handle, t.handle.pointer, t.callback) for t in timers]
        self._srvs = [(s, s.handle.pointer) for s in srvs]
        self._guards = [(g, g.handle.pointer) for g in guards]
        self._waitables = waitables
        self._deadlines = [_DEADLINES[n] for n in self._nodes if n in _DEADLINES]

    def _until_deadline(self, timeout_sec):
        """*timeout_sec* shortened to the earliest deadline of the nodes (at_deadline)."""
        due = [d for d in (get() for get, _ in self._deadlines) if d is not None]
        if not due:
            return timeout_sec
        left = max(0.0, (min(due) - time.monotonic_ns()) / 1e9)
        return left if timeout_sec is None else min(timeout_sec, left)

    def _run_due(self):
        """Call the callbacks whose deadline has come; whether one changed the entities."""
        now_ns = time.monotonic_ns()
        for get, cb in self._deadlines:
            d = get()
            if d is not None and now_ns >= d:
                cb()
                if self._stale:
                    return True
        return False

    def spin_once(self, timeout_sec=None):
        """Wait up to *timeout_sec* (None: forever) for work and do all of it (up to a callback that
        changed the entities: :func:`entities_changed`)."""
        if self._ws is None or self._stale:
            self._stale = False
            self._build()
        if not self._context.ok():
            raise ExternalShutdownException()
        ws = self._ws
        ws.clear_entities()
        for h, *_ in self._subs:
            ws.add_subscription(h)
        for h, _, _ in self._timers:
            ws.add_timer(h)
        for s, _ in self._srvs:
            ws.add_service(s.handle)
        for g, _ in self._guards:
            ws.add_guard_condition(g.handle)
        ws.add_guard_condition(self._sigint_gc.handle)
        now = time.monotonic()
        events = bool(self._waitables) and now >= self._next_events
        if events:
            self._next_events = now + self._event_period
            for w in self._waitables:
                w.add_to_wait_set(ws)
        elif self._waitables:
            left = self._next_events - now
            timeout_sec = left if timeout_sec is None else min(timeout_sec, left)
        if self._deadlines:
            timeout_sec = self._until_deadline(timeout_sec)
        ws.wait(-1 if timeout_sec is None else int(timeout_sec * 1e9))
        if not self._context.ok():
            raise ExternalShutdownException()
        if self._timers:
            ready = ws.get_ready_entities("timer")
            for h, ptr, cb in self._timers:
                if ptr in ready and h.is_timer_ready():
                    h.call_timer()
                    cb()
                    if self._stale:
                        return
        ready = ws.get_ready_entities("subscription")
        for h, ptr, mtype, raw, cb, info in self._subs:
            if ptr in ready:
                while True:
                    taken = h.take_message(mtype, raw)
                    if taken is None:
                        break
                    cb(*taken) if info else cb(taken[0])
                    if self._stale:
                        return
        if self._deadlines and self._run_due():
            return
        if self._srvs:
            ready = ws.get_ready_entities("service")
            for s, ptr in self._srvs:
                if ptr in ready:
                    request, header = s.handle.service_take_request(s.srv_type.Request)
                    if header is None:
                        continue
                    if getattr(s.callback, "deferred", False):  # it may answer later (deferred)
                        r = s.callback(request, s.srv_type.Response(), header)
                        if r is not DEFERRED:
                            s.send_response(r, header)
                    else:
                        s.send_response(s.callback(request, s.srv_type.Response()), header)
        for w in self._waitables if events else ():
            if w.is_ready(ws):
                _run_coroutine(w.execute(w.take_data()))
        if self._guards:
            ready = ws.get_ready_entities("guard_condition")
            for g, ptr in self._guards:
                if ptr in ready and g.callback is not None:
                    g.callback()

    def spin(self):
        while self._context.ok():
            self.spin_once()

    def shutdown(self, timeout_sec=None):
        if self._sigint_gc is not None:
            self._sigint_gc.destroy()
            self._sigint_gc = None
        self._nodes, self._ws = [], None
        return True


def _run_coroutine(coro):
    """Run a coroutine that never awaits a pending future (rclpy's waitable execute())."""
    try:
        coro.send(None)
    except StopIteration:
        return
    coro.close()
    raise ConfigError("LeanExecutor: a waitable's execute() awaited a future; use BLF_EXECUTOR=single")
