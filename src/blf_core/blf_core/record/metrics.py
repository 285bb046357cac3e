"""Metrics of a run record (paper Table 2 and Section VI claims).

All functions take plain arrays so that they can be checked against
hand-computed series.
"""

import math
import re

import numpy as np

INTERRUPTED = "interrupted"
"""How the stop reason of a run stopped by Ctrl-C or a signal begins."""

_CROSSING = re.compile(
    r"^(?P<who>[^:]+): barrier margin (?P<name>a_[be][1-5])(?: \((?P<kind>[^)]*)\))? = "
    r"(?P<value>\S+) <= 0 at step (?P<step>\d+) \(t = (?P<t>\S+) s\)"
)


def position_error_norm(pos, pos_d):
    """|p - p_d| per sample and agent, m; inputs (T, N, 3), output (T, N)."""
    return np.linalg.norm(np.asarray(pos) - np.asarray(pos_d), axis=-1)


def rmse(err):
    """Root mean square over time of an error-norm series (T, N) -> (N,)."""
    err = np.asarray(err, dtype=float)
    return np.sqrt(np.mean(err**2, axis=0))


def steady_state_error(t, err, window):
    """Mean error norm over the last *window* seconds, (T,), (T, N) -> (N,)."""
    t = np.asarray(t, dtype=float)
    mask = t >= t[-1] - window
    return np.mean(np.asarray(err)[mask], axis=0)


def settling_time(t, err, tol):
    """First time after which the error stays below *tol* for good, per agent (NaN if it never does).

    A series that is below *tol* from the first sample on settles at t[0].
    """
    t = np.asarray(t, dtype=float)
    err = np.asarray(err, dtype=float)
    out = np.full(err.shape[1], np.nan)
    for i in range(err.shape[1]):
        above = np.flatnonzero(err[:, i] >= tol)
        if above.size == 0:
            out[i] = t[0]
        elif above[-1] < len(t) - 1:
            out[i] = t[above[-1] + 1]
    return out


def signal_stats(t, u, window):
    """Peak |u|, RMS and steady value (mean over the last *window* s) of (T, N) signals -> dicts of (N,)."""
    u = np.asarray(u, dtype=float)
    t = np.asarray(t, dtype=float)
    mask = t >= t[-1] - window
    return {
        "peak": np.max(np.abs(u), axis=0),
        "rms": np.sqrt(np.mean(u**2, axis=0)),
        "steady": np.mean(u[mask], axis=0),
    }


def control_effort(t, u):
    """Integral of u^2 dt (trapezoid) of (T, N) signals -> (N,); units of u^2 s."""
    u = np.asarray(u, dtype=float)
    if len(t) < 2:
        return np.zeros(u.shape[1])
    return np.trapezoid(u**2, np.asarray(t, dtype=float), axis=0)


def min_pair_distance(pos):
    """Smallest distance between any two agents over the run, and the pair (index pairs) -> (float, (i, j))."""
    pos = np.asarray(pos, dtype=float)
    n = pos.shape[1]
    best, pair = np.inf, None
    for i in range(n):
        for j in range(i + 1, n):
            d = np.min(np.linalg.norm(pos[:, i] - pos[:, j], axis=1))
            if d < best:
                best, pair = float(d), (i, j)
    return best, pair


def json_clean(v):
    if isinstance(v, (np.floating, float)):
        return None if not np.isfinite(v) else float(v)
    if isinstance(v, np.ndarray):
        return [json_clean(x) for x in v.tolist()]
    if isinstance(v, (list, tuple)):
        return [json_clean(x) for x in v]
    if isinstance(v, dict):
        return {k: json_clean(x) for k, x in v.items()}
    return v


def summarize_table(cols, data, agent_ids, mode, tol, window, completed=True):
    """All metrics of a record table (header *cols*, rows *data*), as written to metrics.json.

    Per agent and averaged: position RMSE, steady-state error, settling time, thrust
    and torque peak / RMS / steady value, control effort, minimum inter-agent
    distance, minimum of every barrier margin and the number of samples where a
    margin was <= 0.
    """
    data = np.asarray(data, dtype=float)
    idx = {c: k for k, c in enumerate(cols)}
    col = lambda name: data[:, idx[name]]  # noqa: E731
    per_agent = lambda name: np.stack([col(f"{name}_{a}") for a in agent_ids], axis=1)  # noqa: E731
    t = col("t")
    pos = np.stack([per_agent(c) for c in ("x", "y", "z")], axis=2)
    pos_d = np.stack([per_agent(c) for c in ("xd", "yd", "zd")], axis=2)
    margins = {k: col(k) for k in ("ab1", "ae1", "ab3", "ae3")}
    margins["ab5"] = per_agent("ab5")
    if mode == "distributed":
        for k in ("ab1", "ae1", "ab3", "ae3"):
            margins[k + "_est"] = per_agent(k + "_est")
    out = summarize(t, pos, pos_d, margins, tol, window, agent_ids)
    if len(t) == 0:
        return out
    per = lambda v: {str(a): float(x) for a, x in zip(agent_ids, v)}  # noqa: E731
    ctrl = {}
    for name, unit in (("u1", "N"), ("tau_phi", "N m"), ("tau_theta", "N m"), ("tau_psi", "N m")):
        u = per_agent(name)
        st = signal_stats(t, u, window)
        eff = control_effort(t, u)
        ctrl[name] = {
            "unit": unit,
            **{k: {"mean": float(np.mean(v)), "per_agent": per(v)} for k, v in st.items()},
            "effort": {
                "mean": float(np.mean(eff)),
                "per_agent": per(eff),
                "unit": " ".join(f"{f}^2" for f in unit.split()) + " s",
            },
        }  # N^2 s, N^2 m^2 s
    out["controls"] = ctrl
    tau = np.stack([per_agent(n) for n in ("tau_phi", "tau_theta", "tau_psi")], axis=2)
    tau_norm = np.linalg.norm(tau, axis=2)
    out["torque_norm_N_m"] = {
        k: {"mean": float(np.mean(v)), "per_agent": per(v)} for k, v in signal_stats(t, tau_norm, window).items()
    }
    d, pair = min_pair_distance(pos)
    out["min_inter_agent_distance_m"] = {"value": d, "pair": [agent_ids[pair[0]], agent_ids[pair[1]]] if pair else None}
    out["barrier_violations"] = {k: int(np.sum(np.asarray(v) <= 0)) for k, v in margins.items()}
    out["saturated_steps"] = int(np.sum(per_agent("saturated") > 0))
    if f"rotors_clipped_{agent_ids[0]}" in idx:  # records from before the rotor limits lack them
        out["rotors"] = rotor_summary(
            t, per_agent("rotors_clipped"), per_agent("rotor_max"), per_agent("rotor_min"), agent_ids, completed
        )
    return json_clean(out)


def flown(rows, completed):
    """The rows of a record series whose controls the plant flew: all but the last of a
    *completed* run (its control is not applied), every row of a run that stopped."""
    return rows[:-1] if completed else rows


def rotor_summary(t, clipped, fmax, fmin, agent_ids, completed=True):
    """The ``rotors`` entry of metrics.json from (T, N) series of rotors clipped and of the
    largest and smallest commanded rotor thrust (N): agent-steps with a rotor clipped (in total
    and per agent), the first time one was, and the commanded extremes. The last row of a
    *completed* run (its control is not flown) is left out of the clipped counts; a run that
    stopped flew every recorded row's control."""
    per = lambda v: {str(a): x for a, x in zip(agent_ids, v)}  # noqa: E731
    fmax, fmin = np.asarray(fmax, dtype=float), np.asarray(fmin, dtype=float)
    applied = flown(np.asarray(clipped), completed) > 0
    hit = np.flatnonzero(applied.any(axis=1))
    top = [float(np.nanmax(c)) if np.isfinite(c).any() else None for c in fmax.T]
    return {
        "clipped_steps": int(applied.sum()),
        "clipped_steps_per_agent": per(applied.sum(axis=0).tolist()),
        "first_clipped_t": float(t[hit[0]]) if hit.size else None,
        "commanded_max_N": float(np.nanmax(fmax)) if np.isfinite(fmax).any() else None,
        "commanded_min_N": float(np.nanmin(fmin)) if np.isfinite(fmin).any() else None,
        "commanded_max_N_per_agent": per(top),
    }


def rotor_limits(rotors):
    """The distinct finite per-rotor limits (N, sorted) of a metrics ``rotors`` entry: [] when
    there is none or no rotor has an upper limit."""
    return sorted({v for v in ((rotors or {}).get("limit_N") or {}).values() if v is not None})


def summarize(t, pos, pos_d, margins, tol, window, agent_ids):
    """The metrics.json body for a record.

    Parameters
    ----------
    t : (T,) s;  pos, pos_d : (T, N, 3) m
    margins : dict name -> (T,) or (T, N) array of barrier margins
    tol : settling tolerance, m;  window : steady-state window, s
    """
    if len(t) == 0:
        return {
            "rmse_position_m": None,
            "steady_state_error_m": None,
            "settling_time_s": None,
            "min_barrier_margin": {k: None for k in margins},
        }
    err = position_error_norm(pos, pos_d)
    r = rmse(err)
    ss = steady_state_error(t, err, window)
    st = settling_time(t, err, tol)
    per = lambda v: {str(a): json_clean(float(x)) for a, x in zip(agent_ids, v)}  # noqa: E731
    return json_clean(
        {
            "rmse_position_m": {"mean": float(np.mean(r)), "per_agent": per(r)},
            "steady_state_error_m": {"mean": float(np.mean(ss)), "per_agent": per(ss), "window_s": window},
            "settling_time_s": {
                "max": float(np.max(st)) if np.all(np.isfinite(st)) else None,
                "per_agent": per(st),
                "tolerance_m": tol,
            },
            "min_barrier_margin": {  # None: no sample (or none but NaN: an agent that never ran)
                k: float(np.nanmin(v)) if np.size(v) and not np.all(np.isnan(v)) else None for k, v in margins.items()
            },
        }
    )


def parse_stop(reason):
    """What stopped a run, from the engine's stop reason.

    Parameters
    ----------
    reason : str or None
        ``metrics.json`` ``stop_reason``; None for a completed run.

    Returns
    -------
    dict
        ``stop``: ``completed``, ``barrier``, ``interrupted`` or ``fault`` (any other stop:
        thrust <= 0, singular attitude, non-finite state, no agent left); for ``barrier`` also
        ``barrier`` (``a_b1``, ``a_e1``, ``a_b3``, ``a_e3``, ``a_b5``), ``barrier_kind`` (``true``:
        the swarm's true margin or an agent's own a_b5; ``estimate``: an agent's distributed
        estimate), ``barrier_who`` (``swarm``, ``centralized`` or ``agent N``), ``crossed_t_s``,
        ``crossed_step`` and ``crossed_value``.
    """
    if reason is None:
        return {"stop": "completed"}
    if reason.startswith(INTERRUPTED):
        return {"stop": "interrupted"}
    m = _CROSSING.match(reason)
    if not m:
        return {"stop": "fault"}
    kind = "estimate" if "estimate" in (m["kind"] or "") else "true"
    return {
        "stop": "barrier",
        "barrier": m["name"],
        "barrier_kind": kind,
        "barrier_who": m["who"],
        "crossed_t_s": float(m["t"]),
        "crossed_step": int(m["step"]),
        "crossed_value": float(m["value"]),
    }


def margin_key(barrier, kind):
    """The metrics.json key of margin *barrier* (``a_e3``) of *kind* (``true``/``estimate``): ``ae3``, ``ae3_est``."""
    return barrier.replace("_", "") + ("_est" if kind == "estimate" else "")


def count_crossing(m, stop_reason):
    """Count the crossing that stopped a run into its metrics *m* (in place; returns *m*).

    A run stops before the row of the step whose margin reached zero is recorded
    (blf_core.protocol.stepping.StepSequence), so the table never holds the crossing:
    ``barrier_violations`` of the crossed margin gains that one sample, its
    ``min_barrier_margin`` becomes at most the crossing's value, and ``crossing`` says
    which margin of whom, when and how far.
    """
    st = parse_stop(stop_reason)
    if st["stop"] != "barrier":
        return m
    key = margin_key(st["barrier"], st["barrier_kind"])
    viol = m.setdefault("barrier_violations", {})
    viol[key] = int(viol.get(key, 0)) + 1
    mins = m.setdefault("min_barrier_margin", {})
    v, old = st["crossed_value"], mins.get(key)
    if old is None or not math.isfinite(v) or v < old:
        mins[key] = json_clean(v)  # a NaN margin (non-finite state) is written as null
    m["crossing"] = json_clean(
        {
            "margin": key,
            "who": st["barrier_who"],
            "step": st["crossed_step"],
            "t_s": st["crossed_t_s"],
            "value": v,
        }
    )
    return m
