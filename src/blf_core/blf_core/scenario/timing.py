"""The ``timing:`` section of a scenario: lockstep, or agents on their own clocks.

::

    timing:
      mode: lockstep         # lockstep (default) | async (blf-run) | realtime (blf-launch)
      physics_step: 0.001    # s, RK4 step of the plant; divides dt
      control_rate: 100.0    # Hz, each agent's timer (default 1 / dt)
      phase: random          # random: each agent's first tick uniform in [0, period); zero: all at t = 0
      jitter: 0.0            # s, scale of each tick's lateness (half-normal: |N(0, jitter)|, at most period / 2)
      skew_ppm: 0.0          # each agent's clock rate off by a uniform draw in [-skew_ppm, skew_ppm] ppm
      delay: fixed:0         # one-way delay of every consensus link, offline (blf_core.model.links.Delay)
      loss: none             # loss of every consensus link, offline (blf_core.model.links.Loss)
      state_delay: fixed:0   # simulator -> agent state link, offline only (in ROS it is what it is)
      control_delay: fixed:0 # agent -> simulator control link, offline only
      stale_after: 0.1       # s: a neighbour message older than this counts as stale
      control_timeout: 0.1   # s: a control older than this is replaced by the fallback
      seed: 0                # clocks, jitter, delays and losses of the run
      rtf: 1.0               # real-time factor of the ROS real-time mode
      qos: reliable          # ROS real-time state, consensus and control links: reliable, or best_effort (depth 1)
      leave_after: 0.5       # s: a neighbour whose newest message is older than this has left the swarm
      remedy: reset          # what the survivors do with a departed agent's filter states: reset | absorb | none
      faults: []             # fault schedule: "kill A@T" (agent A's process ends at T s), "start A@T" (it starts),
                             # "graph FILE@T" (the topology of FILE is asked for at T s: a run-time change)
      switch_after: 0.5      # s: an accepted topology change takes effect this long after it is announced
      min_agents: 1          # the run stops ("swarm lost") when fewer agents than this are heard from

In the lockstep (the default) only ``mode`` is read: every other key is accepted
and recorded, and changes nothing. In real time (ROS) the links are the real ones:
``delay``, ``loss``, ``state_delay`` and ``control_delay`` are recorded and not read
(REALTIME_IGNORED). A ``graph`` entry's FILE is a topology file as
``topology:`` takes (relative to the scenario's directory); the change is judged when
it is asked for (blf_core.protocol.membership.judge_change). ``dt`` stays the record's step (rows at
t = k dt, the simulator's state rate) and the nominal control period when
``control_rate`` is not given. The semantics of the two asynchronous modes:
:mod:`blf_core.protocol.asynchronous`; of ``leave_after``, ``remedy``, ``faults`` and ``switch_after``:
:mod:`blf_core.protocol.membership`.
"""

import math
import re
from dataclasses import asdict, dataclass

from blf_core.errors import ConfigError, short_repr
from blf_core.limits import MAX_EVENTS, MAX_SKEW_PPM, MAX_TIME, MAX_WALL_RATE_PER_CPU, MIN_PHYSICS_STEP, RTF_RANGE
from blf_core.limits import cpus as machine_cpus
from blf_core.model.links import Delay, Loss

NS = 1_000_000_000
"""Nanoseconds per second: every asynchronous time is an integer number of ns."""

MODES = ("lockstep", "async", "realtime")
PHASES = ("random", "zero")
REMEDIES = ("absorb", "reset", "none")
FAULT_RE = re.compile(r"^\s*(kill|start)\s+(\d+)\s*@\s*([0-9.eE+-]+)\s*$")
GRAPH_RE = re.compile(r"^\s*graph\s+(\S(?:.*\S)?)\s*@\s*([0-9.eE+-]+)\s*$")
QOS = ("reliable", "best_effort")


def to_ns(seconds, key):
    """*seconds* as an integer number of ns, refusing values that are not whole ns."""
    t = round(seconds * NS)
    if abs(t - seconds * NS) > 1e-6 * max(1.0, abs(seconds * NS)):
        raise ConfigError(f"{key}: {seconds!r} s is not a whole number of nanoseconds")
    return int(t)


@dataclass
class Timing:
    """A validated ``timing:`` section (module docstring); times in s, rates in Hz."""

    mode: str = "lockstep"
    physics_step: float = 0.001
    control_rate: float = None
    phase: str = "random"
    jitter: float = 0.0
    skew_ppm: float = 0.0
    delay: str = "fixed:0"
    loss: str = "none"
    state_delay: str = "fixed:0"
    control_delay: str = "fixed:0"
    stale_after: float = 0.1
    control_timeout: float = 0.1
    seed: int = 0
    rtf: float = 1.0
    qos: str = "reliable"
    leave_after: float = 0.5
    remedy: str = "reset"
    faults: tuple = ()
    switch_after: float = 0.5
    min_agents: int = 1

    @property
    def asynchronous(self):
        return self.mode != "lockstep"

    def as_dict(self):
        d = asdict(self)
        d["faults"] = [fault_text(e) for e in self.faults]
        return d


REALTIME_IGNORED = ("timing.delay", "timing.loss", "timing.state_delay", "timing.control_delay")
"""The timing keys the ROS real-time mode does not read: its links are the real ones (delay and loss
are injected there by the relay node or nftables, docs/ROS.md); the offline async engine draws them."""


def refuse_ignored(entries, timing, option="--set"):
    """Refuse the ``timing.KEY=VALUE`` *entries* (``--set`` style, given as *option*) that the
    chosen mode ignores: in lockstep *timing* only ``timing.mode`` acts (module docstring), in
    real time the link models of REALTIME_IGNORED are not drawn, so an override of such a key
    would change nothing the run does. ConfigError naming the keys and the way to make them act."""
    keys = [e.partition("=")[0].strip() for e in entries]
    if timing.mode == "realtime":
        ignored = [k for k in keys if k in REALTIME_IGNORED]
        if ignored:
            raise ConfigError(
                f"{option} {', '.join(ignored)}: timing.mode is realtime, whose links are the real ones "
                f"(nothing would change; inject delay and loss with the relay node or nftables, docs/ROS.md); "
                f"these keys act offline, with timing.mode=async"
            )
        return
    if timing.asynchronous:
        return
    ignored = [k for k in keys if k.startswith("timing.") and k != "timing.mode"]
    if ignored:
        raise ConfigError(
            f"{option} {', '.join(ignored)}: timing.mode is lockstep, which ignores every timing key but "
            f"mode (nothing would change); add {option} timing.mode=async"
        )


def _number(d, key, default, positive=False, nonneg=False):
    v = d.get(key, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"timing.{key}: expected a finite number, got {short_repr(v)}")
    try:
        v = float(v)
    except OverflowError:  # an integer with hundreds of digits
        raise ConfigError(f"timing.{key}: must be a finite float64, got {short_repr(v)}") from None
    if not math.isfinite(v):
        raise ConfigError(f"timing.{key}: expected a finite number, got {short_repr(v)}")
    if positive and not v > 0:
        raise ConfigError(f"timing.{key}: must be > 0, got {v!r}")
    if nonneg and v < 0:
        raise ConfigError(f"timing.{key}: must be >= 0, got {v!r}")
    return float(v)


def _choice(d, key, default, options):
    v = d.get(key, default)
    if v not in options:
        raise ConfigError(f"timing.{key}: must be one of {list(options)}, got {short_repr(v)}")
    return v


def parse(d, dt):
    """The :class:`Timing` of a scenario's ``timing:`` mapping *d* (None: the lockstep) for the
    record step *dt* (s). Raises ConfigError naming the key and the value."""
    if d is None:
        d = {}
    if not isinstance(d, dict):
        raise ConfigError(f"timing: expected a mapping, got {short_repr(d)}")
    unknown = sorted(set(d) - set(Timing.__dataclass_fields__))
    if unknown:
        raise ConfigError(f"timing: unknown key(s) {unknown}; allowed: {sorted(Timing.__dataclass_fields__)}")
    t = Timing(
        mode=_choice(d, "mode", "lockstep", MODES),
        physics_step=_number(d, "physics_step", 0.001, positive=True),
        control_rate=_number(d, "control_rate", 1.0 / dt, positive=True),
        phase=_choice(d, "phase", "random", PHASES),
        jitter=_number(d, "jitter", 0.0, nonneg=True),
        skew_ppm=_number(d, "skew_ppm", 0.0, nonneg=True),
        stale_after=_number(d, "stale_after", 0.1, positive=True),
        control_timeout=_number(d, "control_timeout", 0.1, positive=True),
        rtf=_number(d, "rtf", 1.0, positive=True),
        qos=_choice(d, "qos", "reliable", QOS),
        leave_after=_number(d, "leave_after", 0.5, positive=True),
        remedy=_choice(d, "remedy", "reset", REMEDIES),
        faults=parse_faults(d.get("faults", [])),
        switch_after=_number(d, "switch_after", 0.5, positive=True),
    )
    for key in ("delay", "loss", "state_delay", "control_delay"):
        v = d.get(key, getattr(t, key))
        if not isinstance(v, str):
            raise ConfigError(
                f"timing.{key}: expected a specification string such as "
                f"{'fixed:0.01' if key != 'loss' else 'bernoulli:0.1'}, got {short_repr(v)}"
            )
        (Loss if key == "loss" else Delay)(v)  # validates, naming the specification
        setattr(t, key, v)
    seed = d.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"timing.seed: expected an integer >= 0, got {short_repr(seed)}")
    t.seed = seed
    t.min_agents = d.get("min_agents", 1)
    if isinstance(t.min_agents, bool) or not isinstance(t.min_agents, int) or t.min_agents < 1:
        raise ConfigError(f"timing.min_agents: expected an integer >= 1, got {short_repr(t.min_agents)}")
    for key in ("jitter", "stale_after", "control_timeout", "leave_after", "switch_after"):
        if getattr(t, key) > MAX_TIME:
            raise ConfigError(f"timing.{key}: {getattr(t, key)!r} s is more than {MAX_TIME:g} s")
    if not RTF_RANGE[0] <= t.rtf <= RTF_RANGE[1]:
        raise ConfigError(f"timing.rtf: must be in [{RTF_RANGE[0]:g}, {RTF_RANGE[1]:g}], got {t.rtf!r}")
    if t.physics_step < MIN_PHYSICS_STEP:
        raise ConfigError(f"timing.physics_step: must be >= {MIN_PHYSICS_STEP:g} s, got {t.physics_step!r}")
    if t.skew_ppm > MAX_SKEW_PPM:
        raise ConfigError(f"timing.skew_ppm: {t.skew_ppm!r} ppm is a clock 10 % off or more; at most {MAX_SKEW_PPM}")
    if t.faults and t.mode == "lockstep":
        raise ConfigError("timing.faults: a fault schedule needs timing.mode async or realtime")
    if not t.asynchronous:
        return t
    dt_ns = to_ns(dt, "dt")
    if dt_ns / NS != dt:
        raise ConfigError(f"dt: {dt!r} s is not a whole number of nanoseconds (asynchronous timing counts ns)")
    h_ns = to_ns(t.physics_step, "timing.physics_step")
    if dt_ns % h_ns:
        raise ConfigError(
            f"timing.physics_step: {t.physics_step!r} s does not divide dt = {dt!r} s (the record's "
            "rows are states of the plant's steps)"
        )
    if t.control_rate * t.physics_step > 1.0 + 1e-9:
        raise ConfigError(
            f"timing.control_rate: {t.control_rate!r} Hz is faster than the plant's steps "
            f"(1 / physics_step = {1.0 / t.physics_step:g} Hz): a tick between two steps sees no new state"
        )
    period_ns = NS / t.control_rate
    if abs(period_ns - round(period_ns)) > 1e-6 * period_ns:
        raise ConfigError(f"timing.control_rate: {t.control_rate!r} Hz is not a period of whole nanoseconds")
    if t.leave_after <= period_ns / NS:
        raise ConfigError(
            f"timing.leave_after: {t.leave_after!r} s is not longer than the control period "
            f"{period_ns / NS!r} s (every neighbour would leave at once)"
        )
    if t.jitter * NS > period_ns:
        raise ConfigError(f"timing.jitter: {t.jitter!r} s is more than the control period {period_ns / NS!r} s")
    return t


def check_work(t, horizon, n, cpus=None):
    """Refuse an asynchronous *t* that asks more than the machine serves: for *n* agents over
    *horizon* s, the plant steps and control ticks of an offline run (``async``) at most
    MAX_EVENTS; per wall-clock second of a real-time run (``realtime``, rtf times faster) at
    most MAX_WALL_RATE_PER_CPU per CPU of *cpus* (default: those of this process). ConfigError
    naming the values."""
    if not t.asynchronous:
        return
    per_s = 1.0 / t.physics_step + n * t.control_rate
    what = f"1 / physics_step = {1.0 / t.physics_step:g} plant steps and {n} agents x {t.control_rate:g} Hz"
    if t.mode == "async" and per_s * horizon > MAX_EVENTS:
        raise ConfigError(
            f"timing: {what} over horizon {horizon:g} s are {per_s * horizon:.4g} events, more than the "
            f"{MAX_EVENTS:.3g} an offline run serves: raise physics_step, lower control_rate or shorten the horizon"
        )
    cpus = cpus or machine_cpus()
    if t.mode == "realtime" and per_s * t.rtf > MAX_WALL_RATE_PER_CPU * cpus:
        raise ConfigError(
            f"timing: {what} at rtf {t.rtf:g} are {per_s * t.rtf:.4g} events per wall-clock second, more than "
            f"the {MAX_WALL_RATE_PER_CPU * cpus:.3g} this machine's {cpus} CPUs serve "
            f"({MAX_WALL_RATE_PER_CPU:g} each): lower rtf or control_rate, or raise physics_step"
        )


def parse_faults(v):
    """The fault schedule ``timing.faults`` (module docstring) as a tuple of (kind, arg, t s),
    sorted by time; *arg* is the agent id of ``"kill A@T"`` / ``"start A@T"`` and the file of
    ``"graph FILE@T"`` (a list, or one string with several separated by commas). Raises
    ConfigError naming the entry."""
    if isinstance(v, str):
        v = [x for x in v.split(",") if x.strip()]
    if not isinstance(v, (list, tuple)):
        raise ConfigError(
            f"timing.faults: expected a list of 'kill A@T' / 'start A@T' / 'graph FILE@T', got {short_repr(v)}"
        )
    out = []
    for k, e in enumerate(v):
        if isinstance(e, (list, tuple)) and len(e) == 3:
            kind, a, t = e
        else:
            m = FAULT_RE.match(e) if isinstance(e, str) else None
            g = GRAPH_RE.match(e) if isinstance(e, str) and m is None else None
            if m is None and g is None:
                raise ConfigError(
                    f"timing.faults[{k}]: expected 'kill A@T', 'start A@T' (agent id A, time T in s) "
                    f"or 'graph FILE@T' (a topology file), got {short_repr(e)}"
                )
            kind, a, t = (m.group(1), int(m.group(2)), m.group(3)) if m else ("graph", g.group(1), g.group(2))
        try:
            t = float(t)
        except (TypeError, ValueError):
            raise ConfigError(f"timing.faults[{k}]: time {short_repr(t)} is not a number") from None
        if kind not in ("kill", "start", "graph") or not math.isfinite(t) or t < 0:
            raise ConfigError(
                f"timing.faults[{k}]: {short_repr(e)}: the kind must be kill, start or graph and the "
                "time finite and >= 0"
            )
        if (kind == "graph") != isinstance(a, str) or (isinstance(a, str) and not a.strip()):
            raise ConfigError(f"timing.faults[{k}]: {short_repr(e)}: kill and start take an agent id, graph a file")
        out.append((kind, a if kind == "graph" else int(a), t))
    return tuple(sorted(out, key=lambda e: (e[2], e[0] == "graph", str(e[1]))))


def fault_text(e):
    """The schedule entry (kind, arg, t) as its string, e.g. ``kill 3@10``, ``graph ring.yaml@5``."""
    return f"{e[0]} {e[1]}@{e[2]:g}"


def periods_ns(t, dt):
    """(record step, physics step, control period) of Timing *t* in integer ns."""
    return to_ns(dt, "dt"), to_ns(t.physics_step, "timing.physics_step"), int(round(NS / t.control_rate))


def check_faults(faults, graph, horizon):
    """Validate a fault schedule (timing.parse_faults) against the topology and the horizon: known
    agents, times inside the run, per agent alternating kill and start, and somebody at t = 0."""
    alive = {a: True for a in graph.agent_ids}
    first = {}
    for e in faults:
        kind, a, t = e
        if kind == "graph":
            if t >= horizon:
                raise ConfigError(
                    f"timing.faults: {fault_text(e)}: t = {t:g} s is not before the horizon {horizon:g} s"
                )
            continue
        if a not in alive:
            raise ConfigError(
                f"timing.faults: {fault_text(e)}: agent {a} is not in topology.agent_ids {list(graph.agent_ids)}"
            )
        if t >= horizon:
            raise ConfigError(f"timing.faults: {fault_text(e)}: t = {t:g} s is not before the horizon {horizon:g} s")
        if a not in first:
            first[a] = kind
            alive[a] = kind == "kill"  # an agent first started later is absent at t = 0
        if (kind == "kill") != alive[a]:
            raise ConfigError(
                f"timing.faults: {fault_text(e)}: agent {a} is "
                f"{'not running' if kind == 'kill' else 'already running'} then"
            )
        alive[a] = kind == "start"
    if not initial_members(faults, graph):
        raise ConfigError("timing.faults: no agent is running at t = 0 (each one's first event is a start)")


def initial_members(faults, graph):
    """The agents running at t = 0: all, except those whose first scheduled event is a start."""
    first = {}
    for kind, a, _ in faults:
        if kind != "graph":
            first.setdefault(a, kind)
    return [a for a in graph.agent_ids if first.get(a) != "start" or _start_at_zero(faults, a)]


def _start_at_zero(faults, a):
    return any(k == "start" and b == a and t == 0.0 for k, b, t in faults)
