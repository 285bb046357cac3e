"""The asynchronous plant side's logs: every control tick (``ticks.csv``, metrics.json ``timing``)
and who is in the swarm as the plant sees it (metrics.json ``membership``).

Both are kept by :class:`blf_core.engine.plant.AsyncPlant`, the one plant side of the offline
asynchronous engine and of the ROS simulator node's real-time mode.
"""

import io

import numpy as np

from blf_core.protocol import membership as mb
from blf_core.record.store import atomic_write
from blf_core.scenario.timing import NS, initial_members


TICK_COLS = ("agent", "t", "h", "lateness", "state_age", "latency", "nbr_age_max", "nbr_age_mean", "stale")


class TickLog:
    """Every control tick of every agent of *graph* (ticks.csv) and its summary (metrics.json ``timing``).

    The ticks are kept in float64 blocks of BLOCK rows (72 bytes a tick, where a tuple of Python
    floats took about 300): a real-time run holds them until its end, and a long one has many
    (six agents at 100 Hz: 2.2 million an hour, 155 MiB).
    """

    BLOCK = 65536

    def __init__(self, graph):
        self.ids = list(graph.agent_ids)
        self.degree = {a: len(graph.neighbour_ids(a)) for a in self.ids}
        self.blocks = []
        self.n = 0  # ticks in the last block

    def add(self, agent_id, t, lateness, stats, latency):
        if not self.blocks or self.n == self.BLOCK:
            self.blocks.append(np.empty((self.BLOCK, len(TICK_COLS))))
            self.n = 0
        self.blocks[-1][self.n] = (
            agent_id,
            t,
            stats["h"],
            lateness,
            stats["state_age"],
            latency,
            stats["nbr_age_max"],
            stats["nbr_age_mean"],
            stats["stale"],
        )
        self.n += 1

    def __len__(self):
        return max(len(self.blocks) - 1, 0) * self.BLOCK + (self.n if self.blocks else 0)

    def table(self):
        if not self.blocks:
            return np.zeros((0, len(TICK_COLS)))
        return np.concatenate(self.blocks[:-1] + [self.blocks[-1][: self.n]])

    def write(self, out_dir):
        text = io.StringIO()
        text.write(",".join(TICK_COLS) + "\n")
        np.savetxt(text, self.table(), delimiter=",", fmt="%.12g")
        atomic_write(out_dir / "ticks.csv", text.getvalue())

    def summary(self, duration, nominal_rate, extra=None):
        """Per agent: achieved control rate (Hz), tick jitter |h - period| (ms), state-to-control
        latency (ms: from the state's sampling to its control reaching the plant), delivery (ms: from
        the tick to the plant), neighbour row ages (ms): p50 and p99; the stale fraction of the rows
        used."""
        T = self.table()
        out = {}

        def q(v):
            if not len(v):
                return {"p50": None, "p99": None}
            return {"p50": float(np.percentile(v, 50)) * 1e3, "p99": float(np.percentile(v, 99)) * 1e3}

        for a in self.ids:
            r = T[T[:, 0] == a]
            h = r[1:, 2] if len(r) > 1 else r[:0, 2]
            lat = r[:, 5][np.isfinite(r[:, 5])]
            out[str(a)] = {
                "ticks": int(len(r)),
                "control_rate_hz": len(r) / duration if duration > 0 else None,
                "asked_rate_hz": nominal_rate,
                "jitter_ms": q(np.abs(h - 1.0 / nominal_rate)),
                "lateness_ms": q(r[:, 3]),
                "latency_ms": q(lat),
                "delivery_ms": q((r[:, 5] - r[:, 4])[np.isfinite(r[:, 5])]),
                "neighbour_age_ms": q(r[:, 7]),
                "neighbour_age_max_ms": q(r[:, 6]),
                "stale_fraction": float(r[:, 8].sum() / (len(r) * self.degree[a]))
                if len(r) and self.degree[a]
                else 0.0,
            }
            if extra and a in extra:
                out[str(a)].update(extra[a])
        return out


class SwarmLog:
    """Who is in the swarm as the plant side sees it (the epochs the controls carry, merged), and
    the record of it: the scheduled faults, every change of the members, each agent's own
    membership events, refused joins; :meth:`summary` is metrics.json ``membership``."""

    def __init__(self, scn):
        self.scn = scn
        self.initial = initial_members(scn.timing.faults, scn.graph)
        self.mem = mb.Membership(scn.graph, self.initial)
        self.views = self.mem.views()  # the components of the members, as the plant sees them
        self.segments = [(-np.inf, self.mem.topology, self._components())]  # (from t s, topology, components)
        self.changes = []  # (t s, members, components)
        self.faults = []  # (t s, kind, agent)
        self.refusals = []
        self.by_agent = {}  # agent -> [(t s, what, detail)] of its incarnations
        self.last = {}
        self.topology_changes = []  # every change asked for: judged, with its times
        self.accepted = []  # (at_ns, graph, version) not yet in effect
        self.latest = None  # (graph, version, at_ns) of the last accepted change

    def ask_topology(self, t_ns, graph, source, x=None):
        """A topology change asked for at *t_ns*: judged (membership.judge_change, with the true
        errors of the plant state *x* (N, 12) if given) and recorded. Returns (version, at_ns),
        the change every agent takes from its first tick at or after at_ns, or (None, reason)."""
        errors = None
        if x is not None:
            pd = self.scn.trajectory(t_ns / NS)[0]
            errors = (x[:, 2] - pd[:, 2], x[:, 0:2] - pd[:, 0:2])
        lam, why = mb.judge_change(
            graph, self.mem.members(), self.scn.dt, errors, self.scn.gains, self.scn.control.consensus_step
        )
        if self.accepted and not why:
            # one change at a time: an agent holds one pending change, and the plant's truth must
            # follow the graphs the agents actually fly
            why = (
                f"the change to version {self.accepted[-1][2]} takes effect only at t = "
                f"{self.accepted[-1][0] / NS:g} s; ask again after it"
            )
        entry = {
            "t": t_ns / NS,
            "source": str(source),
            "lambda2": lam,
            "members": self.mem.members(),
            "accepted": not why,
        }
        self.topology_changes.append(entry)
        if why:
            entry["reason"] = why
            return None, why
        version = max([self.mem.topology_version] + [v for _, _, v in self.accepted]) + 1
        at_ns = int(t_ns + round(self.scn.timing.switch_after * NS))
        entry.update(
            version=version,
            effective_t=at_ns / NS,
            edges=[[graph.agent_ids[i], graph.agent_ids[j], w] for i, j, w in graph.edges()],
        )
        self.accepted.append((at_ns, graph, version))
        self.latest = (graph, version, at_ns)
        return version, at_ns

    def switch(self, t_ns):
        """Put the accepted changes due by *t_ns* into effect on the plant side (its truth per
        component); returns whether the views changed."""
        due = [c for c in self.accepted if c[0] <= t_ns]
        if not due:
            return False
        self.accepted = [c for c in self.accepted if c[0] > t_ns]
        for at_ns, g, v in due:
            self.mem.set_topology(g, v)
        self._changed(t_ns)
        return True

    def merge(self, t_ns, epochs):
        """Merge the epochs a control carried; returns whether the members changed (then recorded)."""
        if not self.mem.merge(epochs):
            return False
        self._changed(t_ns)
        return True

    def _components(self):
        return [list(v.members) for v in self.views]

    def _changed(self, t_ns):
        """The members or the topology changed at *t_ns*: new views, recorded."""
        self.views = self.mem.views()
        self.changes.append((t_ns / NS, self.mem.members(), self._components(), [int(e) for e in self.mem.epochs]))
        self.segments.append((t_ns / NS, self.mem.topology, self._components()))

    def fault(self, t_ns, kind, agent):
        self.faults.append((t_ns / NS, kind, agent))

    def refused(self, t_ns, agent, why, log):
        self.refusals.append({"t": t_ns / NS, "agent": agent, "reason": why})
        log(f"warning: {why}")

    def event(self, agent, t, what, detail):
        """One membership event of *agent* at *t* s (the ROS simulator hears them as they happen)."""
        self.by_agent.setdefault(agent, []).append((t, what, detail))

    def retire(self, agent, ag):
        """An incarnation *ag* (AsyncAgent, or None) of *agent* ends (killed, refused, or the run is
        over): its membership events are kept, it is the agent's last; returns None (its place)."""
        if ag is not None:
            self.last[agent] = ag
            self.by_agent.setdefault(agent, []).extend((t / NS, what, d) for t, what, d in ag.events)
        return None

    def in_swarm(self, t):
        """(T, N) bool: whether each agent was a member (as the plant saw it) at the times *t* (s)."""
        ids = list(self.scn.graph.agent_ids)
        mask = np.zeros((len(t), len(ids)), dtype=bool)
        members, since = set(self.initial), -np.inf
        for tc, m, _, _ in self.changes + [(np.inf, [], None, None)]:
            sel = (t >= since) & (t < tc)
            for i, a in enumerate(ids):
                if a in members:
                    mask[sel, i] = True
            members, since = set(m), tc
        return mask

    def member_metrics(self, cols, data):
        """Metrics over the members only: per agent position RMSE over its time in the swarm, the
        steady-state error, and the distributed estimates against the true margins of the
        agent's component (largest |estimate - true| over the last steady window, m^2)."""
        data = np.asarray(data, dtype=float)
        if not len(data):
            return {}
        ids = list(self.scn.graph.agent_ids)
        c = {n: k for k, n in enumerate(cols)}
        t = data[:, c["t"]]
        mask = self.in_swarm(t)
        win = t >= t[-1] - self.scn.metrics["steady_window"]
        out = {"rmse_m": {}, "steady_state_error_m": {}, "estimate_error": {}}
        for i, a in enumerate(ids):
            e = np.sqrt(sum((data[:, c[f"{v}_{a}"]] - data[:, c[f"{v}d_{a}"]]) ** 2 for v in "xyz"))
            m = mask[:, i]
            out["rmse_m"][str(a)] = float(np.sqrt(np.mean(e[m] ** 2))) if m.any() else None
            out["steady_state_error_m"][str(a)] = float(np.mean(e[m & win])) if (m & win).any() else None
        out["estimate_error"] = self._own_estimate_errors(c, data, win)
        vals = [v for v in out["rmse_m"].values() if v is not None]
        out["rmse_mean_m"] = float(np.mean(vals)) if vals else None
        return out

    def _own_estimate_errors(self, c, data, win):
        """Each agent's largest |estimate - true margin of its own component| (m^2) over the rows of
        *win* it was a member in: the true margins of eqs. (23), (34) recomputed from the record's
        positions per component and topology in force (the record's ab1.. columns hold the smallest
        over the components)."""
        g = self.scn.gains
        t = data[:, c["t"]]
        ends = [s[0] for s in self.segments[1:]] + [np.inf]
        worst = {}
        for (t0, topo, comps), t1 in zip(self.segments, ends):
            rows = win & (t >= t0) & (t < t1)
            if not rows.any():
                continue
            for comp in comps:
                E1 = np.stack([data[rows, c[f"z_{a}"]] - data[rows, c[f"zd_{a}"]] for a in comp], 1)
                E3 = [np.stack([data[rows, c[f"{v}_{a}"]] - data[rows, c[f"{v}d_{a}"]] for a in comp], 1) for v in "xy"]
                lap = mb.sub_laplacian(topo, comp)
                true = {
                    "ab1": g.kb1**2 - np.sum(E1**2, 1),
                    "ae1": g.ke1**2 - np.einsum("ti,ij,tj->t", E1, lap, E1),
                    "ab3": g.kb3**2 - sum(np.sum(E**2, 1) for E in E3),
                    "ae3": g.ke3**2 - sum(np.einsum("ti,ij,tj->t", E, lap, E) for E in E3),
                }
                for a in comp:
                    w = worst.setdefault(str(a), {})
                    for k, v in true.items():
                        err = float(np.max(np.abs(data[rows, c[f"{k}_est_{a}"]] - v)))
                        w[k] = max(w.get(k, 0.0), err)
        return {a: worst[a] for a in sorted(worst, key=int)}

    def summary(self, cols=None, data=None):
        """{} when nothing happened; else the faults with their detection, the changes, per agent
        events, and (given the record table) the members' metrics."""
        if not (self.faults or self.changes or self.refusals or self.topology_changes):
            return {}
        faults = []
        for t, kind, a in self.faults:
            f = {"t": t, "kind": kind, "agent": a}
            if kind == "kill":
                seen = [
                    (ts, who)
                    for who, evs in self.by_agent.items()
                    for ts, what, d in evs
                    if what == "left" and d["agent"] == a and ts >= t
                ]
                if seen:
                    ts, who = min(seen)
                    f["detected_t"], f["detected_by"], f["detection_s"] = ts, who, ts - t
                plant = [tc for tc, members, _, _ in self.changes if tc >= t and a not in members]
                if plant:
                    f["plant_sees_s"] = plant[0] - t
            else:
                joined = [ts for ts, what, d in self.by_agent.get(a, []) if what == "joined" and ts >= t]
                if joined:
                    f["joined_t"], f["join_s"] = joined[0], joined[0] - t
            faults.append(f)
        return {
            "initial_members": list(self.initial),
            "remedy": self.scn.timing.remedy,
            "leave_after_s": self.scn.timing.leave_after,
            "faults": faults,
            "changes": [{"t": t, "members": m, "components": c, "epochs": e} for t, m, c, e in self.changes],
            "refused_joins": self.refusals,
            "topology_changes": self.topology_changes,
            "members_only": self.member_metrics(cols, data) if cols is not None else {},
            "agents": {
                str(a): [{"t": t, "event": what, **d} for t, what, d in evs] for a, evs in sorted(self.by_agent.items())
            },
        }
