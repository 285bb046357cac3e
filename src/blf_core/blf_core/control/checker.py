"""Barrier feasibility at t = 0 (Theorems 1-2, Section V, and the distributed estimates).

Every theorem holds only if the run starts strictly inside every barrier::

    ||E1(0)||^2 < kb1^2            E1(0)^T L E1(0) < ke1^2                    (Theorem 1)
    ||E3(0)||^2 < kb3^2            E3(0)^T (L kron I2) E3(0) < ke3^2          (Theorem 2)
    ||e5i(0)||^2 < kb5^2  for every agent, with x5d(0) from u_v(0)            (Section V)

and, in distributed mode, every agent's estimates at t = 0 (q(0) = 0)::

    a_b1i(0) = kb1^2 - N e1i^2 > 0           a_e1i(0) = ke1^2 - (N/2) r_ae1i(0) > 0
    a_b3i(0) = kb3^2 - N |e3i|^2 > 0         a_e3i(0) = ke3^2 - (N/2) r_ae3i(0) > 0

The margin of each condition is bound - value (squared quantities, so that the
margin is the barrier function's own a_b / a_e). The attitude condition needs
the step-0 control; it is evaluated with the real controller code path.
"""

from dataclasses import dataclass, replace

import numpy as np

from blf_core.control.centralized import CentralizedController, position_terms
from blf_core.control.distributed import Agent
from blf_core.errors import RunStopped


@dataclass
class Condition:
    name: str  # barrier, e.g. "||E1||^2 < kb1^2"
    who: str  # "swarm" or "agent 2"
    value: float
    bound: float
    note: str = ""

    @property
    def margin(self):
        return self.bound - self.value

    @property
    def ok(self):
        return bool(np.isfinite(self.value) and self.margin > 0)


def _errors(scn):
    pd, _, _ = scn.trajectory(0.0)
    return scn.x0[:, 2] - pd[:, 2], scn.x0[:, 0:2] - pd[:, 0:2]


def check(scn, mode=None):
    """All t = 0 barrier conditions of a scenario for *mode* (default: the scenario's)."""
    mode = mode or scn.mode
    g, G = scn.gains, scn.graph
    e1, e3 = _errors(scn)
    pt = position_terms(G, g, e1, e3)
    out = [
        Condition("||E1||^2 < kb1^2", "swarm", float(e1 @ e1), g.kb1**2),
        Condition("E1^T L E1 < ke1^2", "swarm", g.ke1**2 - pt["ae1"], g.ke1**2),
        Condition("||E3||^2 < kb3^2", "swarm", float(np.sum(e3 * e3)), g.kb3**2),
        Condition("E3^T (L x I2) E3 < ke3^2", "swarm", g.ke3**2 - pt["ae3"], g.ke3**2),
    ]
    n = G.n
    if mode == "distributed":
        for i, a in enumerate(G.agent_ids):
            nb = G.neighbours(i)
            w = G.adjacency[i, nb]
            r1 = float(w @ (e1[i] - e1[nb]) ** 2)
            r3 = float(w @ np.sum((e3[i] - e3[nb]) ** 2, axis=1))
            who = f"agent {a}"
            out += [
                Condition("N e1i^2 < kb1^2 (a_b1i > 0)", who, n * e1[i] ** 2, g.kb1**2),
                Condition("(N/2) r_ae1i < ke1^2 (a_e1i > 0)", who, 0.5 * n * r1, g.ke1**2),
                Condition("N |e3i|^2 < kb3^2 (a_b3i > 0)", who, n * float(e3[i] @ e3[i]), g.kb3**2),
                Condition("(N/2) r_ae3i < ke3^2 (a_e3i > 0)", who, 0.5 * n * r3, g.ke3**2),
            ]
    if mode in ("centralized", "distributed"):
        out += _attitude(scn, mode, all(c.ok for c in out))
    return out


def lifted_attitude_barrier(gains):
    """*gains* (config.Gains) with kb5 so large that no attitude error crosses it: for computing
    the x5d a control asks for where e5 may lie outside the real kb5."""
    return replace(gains, kb5=1e6)


def desired_attitude(scn, mode=None):
    """x5d(0) (N, 3) in rad and the flags of the agents whose desired tilt was clipped: the
    step-0 control of *mode* (default the scenario's) from the initial state, with the attitude
    barrier lifted so that e5(0) can be measured even where it lies outside kb5. Raises
    RunStopped when the step-0 control cannot be made (e.g. a position barrier is crossed)."""
    mode = mode or scn.mode
    g, G, x0 = scn.gains, scn.graph, scn.x0
    x5d = np.full((G.n, 3), np.nan)
    sat = np.zeros(G.n, dtype=bool)
    big = lifted_attitude_barrier(g)
    if mode == "centralized":
        ctrl = CentralizedController(G, big, scn.params, scn.trajectory, scn.dt)
        _, diag = ctrl(0, x0.copy())
        return diag["x5d"], diag["saturated"]
    agents = [
        Agent(a, G, big, scn.params[i], scn.trajectory, scn.dt, rows=scn.row_inputs, control=scn.control)
        for i, a in enumerate(G.agent_ids)
    ]
    msgs = {ag.id: ag.publish(0, x0[ag.i]) for ag in agents}
    for ag in agents:
        ag.control({j: msgs[j] for j in ag.nbr_ids})
        x5d[ag.i] = ag.last["x5d"]
        sat[ag.i] = ag.last["saturated"]
    return x5d, sat


def _attitude(scn, mode, position_ok):
    """||e5i(0)||^2 < kb5^2 with x5d(0) from the step-0 control of *mode*."""
    g, G = scn.gains, scn.graph
    x0 = scn.x0
    kb5sq = g.kb5**2
    if not position_ok:
        return [
            Condition(
                "||e5i||^2 < kb5^2",
                f"agent {a}",
                float("nan"),
                kb5sq,
                "not evaluated: x5d(0) needs the position barriers above to hold",
            )
            for a in G.agent_ids
        ]
    try:
        x5d, sat = desired_attitude(scn, mode)
    except RunStopped as exc:
        return [
            Condition("||e5i||^2 < kb5^2", f"agent {a}", float("nan"), kb5sq, f"not evaluated: {exc}")
            for a in G.agent_ids
        ]
    out = []
    filtered = mode == "distributed" and scn.control.attitude_filter
    for i, a in enumerate(G.agent_ids):
        e5 = np.zeros(3) if filtered else x0[i, 6:9] - x5d[i]
        note = f"x5d(0) = [{x5d[i, 0]:.4f}, {x5d[i, 1]:.4f}, {x5d[i, 2]:.4f}] rad"
        if filtered:
            note += "; robust form: the filtered reference starts at the measured attitude (e5(0) = 0)"
        if sat[i]:
            note += "; desired tilt clipped to max_tilt (|sin| too large)"
        out.append(Condition("||e5i||^2 < kb5^2", f"agent {a}", float(e5 @ e5), kb5sq, note))
    return out


def format_table(conds):
    """A fixed-width text table of the conditions with their verdicts."""
    rows = [("barrier", "who", "value", "bound", "margin", "verdict")]
    for c in conds:
        val = "n/a" if not np.isfinite(c.value) else f"{c.value:.6g}"
        mar = "n/a" if not np.isfinite(c.value) else f"{c.margin:.6g}"
        verdict = "ok" if c.ok else ("NOT EVALUATED" if not np.isfinite(c.value) else "VIOLATED")
        rows.append((c.name, c.who, val, f"{c.bound:.6g}", mar, verdict))
    widths = [max(len(r[k]) for r in rows) for k in range(6)]
    lines = ["  ".join(s.ljust(w) for s, w in zip(r, widths)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    for c in conds:
        if c.note and (not c.ok or "clipped" in c.note or c.name.startswith("||e5i")):
            lines.append(f"  note ({c.who}, {c.name}): {c.note}")
    return "\n".join(lines)


def as_records(conds):
    """The conditions as plain data (metrics.json ``barrier_check_t0``): every field plus
    ``ok`` and ``margin``."""
    return [c.__dict__ | {"ok": c.ok, "margin": c.margin} for c in conds]


def first_failure(conds):
    """A one-line description of the first failed condition, or None."""
    for c in conds:
        if not c.ok:
            if not np.isfinite(c.value):
                return f"{c.who}: {c.name} could not be evaluated ({c.note})"
            return (
                f"{c.who}: start outside the barrier {c.name}: value {c.value:.6g} >= bound {c.bound:.6g} "
                f"(margin {c.margin:.6g})"
            )
    return None
