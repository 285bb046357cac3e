"""``blf-report RUN_DIR``: figures (PNG, in the spirit of the paper's Figs. 5-25) and
``report.md`` for any run record (offline or ROS).

Figures written to ``RUN_DIR/figures/``:

==========================  ===========================================================
trajectories_3d.png         3-D controlled vs desired trajectories (Figs. 5, 10, 22, 24)
position_errors.png         position error per agent and axis, with the barrier bounds
                            +-kb3 (x, y) and +-kb1 (z) (Figs. 6, 11, 12, 19)
formation_snapshots.png     formation shape (positions about the centroid, in the x-y,
                            x-z and y-z planes) at five instants (Figs. 7, 14, 23, 25)
euler_angles.png            Euler angles vs desired, attitude errors with +-kb5 (Figs. 8, 15, 20)
controls.png                thrust and torques, all data; after the start-up, zoomed (Figs. 9, 16, 21)
distances.png               inter-agent distances vs desired (Fig. 17)
barrier_margins.png         every barrier quantity (bound^2 - margin) against its bound
consensus_estimates.png     each distributed estimate against its true centralized value
==========================  ===========================================================

Every figure follows the same conventions. Each agent has its own colour *and* line
style (:func:`agent_styles`), so curves that lie on each other stay visible, and a
note in the axes names the curves that coincide. Barrier bounds are red dash-dot-dot
lines, reference values grey, true (swarm) values and desired values black: no
agent has these colours. Axis limits hold every sample and every line drawn; where
a start-up transient dominates, a second, labelled column shows the rest zoomed
(no data is clipped).
"""

import pathlib
import re
import sys

import numpy as np

from blf_core.errors import ArgumentParser, BlfError, short_repr
from blf_core.record.metrics import flown, rotor_limits
from blf_core.record.store import Record, rebuild_metrics

FIGURES = [
    "trajectories_3d",
    "position_errors",
    "formation_snapshots",
    "euler_angles",
    "controls",
    "rotor_thrusts",
    "distances",
    "barrier_margins",
    "consensus_estimates",
]

AGENT_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
"""Agent colours: tab10 without red (bounds) and grey (references)."""
AGENT_LINESTYLES = ("-", "--", ":", "-.")
AGENT_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
BOUND_STYLE = {"color": "tab:red", "lw": 1.4, "ls": (0, (7, 2, 1.5, 2, 1.5, 2))}
"""Barrier bounds: red, dash-dot-dot (a colour and a pattern no data line has)."""
REFERENCE_STYLE = {"color": "0.4", "lw": 1.2, "ls": "-"}
TRUE_STYLE = {"color": "k", "lw": 2.4, "alpha": 0.55}
DESIRED_STYLE = {"color": "k", "lw": 0.7, "alpha": 0.8}
LOG_FLOOR = 1e-14
"""Barrier values below this fraction of their bound are not drawn on a log axis: bound^2 - margin
is then at the rounding level of the recorded margin (about 50 machine epsilons)."""
COINCIDE_RTOL = 0.01
"""Curves closer than this fraction of their range everywhere are named as coinciding (they lie on each other)."""
SNAPSHOTS = (0.0, 0.02, 0.1, 0.3, 1.0)
"""Instants of the formation snapshots, as fractions of the recorded time."""
BARRIERS = (
    ("ab1", "kb1", r"$\|E_1\|^2$", r"m$^2$", r"k_{b1}"),
    ("ae1", "ke1", r"$E_1^\top L E_1$", r"m$^2$", r"k_{e1}"),
    ("ab3", "kb3", r"$\|E_3\|^2$", r"m$^2$", r"k_{b3}"),
    ("ae3", "ke3", r"$E_3^\top (L \otimes I_2) E_3$", r"m$^2$", r"k_{e3}"),
    ("ab5", "kb5", r"$\|e_{5,i}\|^2$", r"rad$^2$", r"k_{b5}"),
)
"""Each barrier: margin column, bound gain, the quantity bound^2 - margin, its unit, the bound's symbol."""


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def agent_styles(n):
    """Line style of each of *n* agents.

    Parameters
    ----------
    n : int
        Number of agents (or of curves, e.g. agent pairs).

    Returns
    -------
    list of dict
        ``color``, ``ls``, ``lw`` for each agent: colour and line style both change
        from one agent to the next, and every (colour, line style) pair is distinct.
        Widths shrink with the index; agents are drawn in order, so a curve drawn
        over an equal one leaves the wider one below it visible.
    """
    if n <= len(AGENT_COLORS):
        colors = list(AGENT_COLORS[:n])
    else:
        cmap = pyplot().get_cmap("viridis")
        colors = [cmap(i / (n - 1)) for i in range(n)]
    return [
        {"color": colors[i], "ls": AGENT_LINESTYLES[i % len(AGENT_LINESTYLES)], "lw": max(2.2 - 0.45 * i, 0.9)}
        for i in range(n)
    ]


def _save(fig, path):
    fig.savefig(path, dpi=110)
    pyplot().close(fig)


def _thin(n_rows, max_points=4000):
    step = max(1, n_rows // max_points)
    return slice(None, None, step)


def _span(*values):
    """(min, max) of the finite numbers among *values* (arrays or scalars); (0, 1) if there are none."""
    v = np.concatenate([np.ravel(np.asarray(x, dtype=float)) for x in values])
    v = v[np.isfinite(v)]
    return (float(v.min()), float(v.max())) if v.size else (0.0, 1.0)


def _set_ylim(ax, *values, pad=0.06):
    """Linear y-limits holding every finite number of *values*: the data and each bound or reference line."""
    lo, hi = _span(*values)
    d = pad * (hi - lo) if hi > lo else max(0.01 * abs(hi), 1e-9)
    ax.set_ylim(lo - d, hi + d)


def _startup(r):
    """End of the start-up window, s: 2 % of the recorded time, at least 20 steps."""
    return float(min(r.t[-1], max(0.02 * r.t[-1], 20 * (r.t[1] - r.t[0]))))


def _startup_dominates(t, v, t0, share=0.25):
    """True when the samples of *v* after *t0* span less than *share* of the range of all samples."""
    lo, hi = _span(v)
    lo0, hi0 = _span(v[t >= t0])
    return hi0 - lo0 < share * (hi - lo)


def _coincident(series, labels, rtol=COINCIDE_RTOL):
    """Groups of labels whose curves (columns of *series*) coincide within *rtol* of the curves' range."""
    v = np.asarray(series, dtype=float)
    lo, hi = _span(v)
    tol = rtol * (hi - lo)
    groups, left = [], list(range(v.shape[1]))
    while left:
        i = left.pop(0)
        diff = np.abs(v[:, left] - v[:, [i]])
        same = [j for j, d in zip(left, diff.T) if np.isfinite(d).any() and np.all(d[np.isfinite(d)] <= tol)]
        if same:
            groups.append([labels[i]] + [labels[j] for j in same])
            left = [j for j in left if j not in same]
    return groups


def _names(labels):
    """*labels* as a phrase: ``true and agents 1, 2`` for ``["true", "agent 1", "agent 2"]``."""
    agents = [lab.removeprefix("agent ") for lab in labels if re.fullmatch(r"agent \S+", lab)]
    parts = [lab for lab in labels if not re.fullmatch(r"agent \S+", lab)]
    if agents:
        parts.append(("agents " if len(agents) > 1 else "agent ") + ", ".join(agents))
    return " and ".join(parts)


def _plot_lines(ax, t, series, labels, styles, log=False, notes=()):
    """One line per column of *series*, in *styles*, labelled (and gid) *labels*.

    A box in the axes' emptiest corner (gid ``note``) holds *notes* and names the curves
    that lie on each other (:func:`_coincident`, on log10 of the values for a *log* axis).
    """
    for k, (lab, st) in enumerate(zip(labels, styles)):
        ax.plot(t, series[:, k], label=lab, **st)[0].set_gid(lab)
    with np.errstate(divide="ignore", invalid="ignore"):
        shown = np.log10(series) if log else series
    notes = list(notes) + [
        f"{_names(g)} coincide (to {100 * COINCIDE_RTOL:g} % of the range)" for g in _coincident(shown, labels)
    ]
    if notes:
        from matplotlib.lines import Line2D

        blank = Line2D([], [], ls="none")
        box = ax.legend([blank] * len(notes), notes, loc="best", fontsize=7, handlelength=0, handletextpad=0)
        box.set_gid("note")
        ax.add_artist(box)  # an artist of its own: stays when the axes get a legend
        ax.legend_ = None


def _plot_agents(ax, t, series, ids):
    """One line per agent (columns of *series*) in :func:`agent_styles`, labelled ``agent <a>``."""
    _plot_lines(ax, t, series, [f"agent {a}" for a in ids], agent_styles(len(ids)))


def _bound(ax, value, text, both=False):
    """Barrier bound at *value* (and at -*value* when *both*): red dash-dot-dot, gid ``bound``, and
    *text* written under the line at the right edge."""
    for v in (value, -value) if both else (value,):
        ax.axhline(v, label="barrier bound", **BOUND_STYLE).set_gid("bound")
    ax.annotate(
        text,
        xy=(0.995, value),
        xycoords=("axes fraction", "data"),
        xytext=(0, -3),
        textcoords="offset points",
        ha="right",
        va="top",
        fontsize=8,
        color=BOUND_STYLE["color"],
    )


def _figure_legend(fig, axs, ncol=6):
    """One legend below the axes: every labelled line of *axs*, each label once."""
    seen = {}
    for ax in np.ravel(axs):
        for h, lab in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(lab, h)
    fig.legend(
        list(seen.values()),
        list(seen),
        loc="outside lower center",
        ncol=min(len(seen), ncol),
        fontsize=8,
        frameon=False,
    )


def fig_trajectories(r):
    """3-D trajectories: each agent in its style, the desired ones thin black, start points marked.

    Parameters
    ----------
    r : record.Record

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()
    fig = plt.figure(figsize=(7.5, 7), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    s = _thin(len(r.t))
    for k, a in enumerate(r.ids):
        ax.plot(
            *(r.col(f"{c}d_{a}")[s] for c in "xyz"),
            label="desired (each agent)" if k == 0 else None,
            **(DESIRED_STYLE | {"lw": 0.5, "alpha": 0.4}),
        )
    for k, (a, st) in enumerate(zip(r.ids, agent_styles(len(r.ids)))):
        x, y, z = (r.col(f"{c}_{a}")[s] for c in "xyz")
        ax.plot(x, y, z, label=f"agent {a}", **(st | {"lw": 0.6 * st["lw"]}))[0].set_gid(f"agent {a}")
        ax.scatter(
            x[0],
            y[0],
            z[0],
            color=st["color"],
            marker=AGENT_MARKERS[k % len(AGENT_MARKERS)],
            edgecolor="k",
            s=40,
            depthshade=False,
        )
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(
        "controlled trajectories (agent colours and styles; markers: start) vs desired (thin black)", fontsize=10
    )
    ax.legend(fontsize=8, loc="upper left")
    return fig


def fig_position_errors(r):
    """Position errors p - p_d per agent and axis, with the barrier bounds.

    |e_i| <= ||E|| < kb for each agent's error component, so the bounds drawn are
    +-kb3 (x and y, eq. 15) and +-kb1 (z, eq. 14). When the errors of an axis stay
    within a fifth of its bound, a second column shows the errors zoomed (the bounds
    outside it, as a note there says).

    Parameters
    ----------
    r : record.Record

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()
    g = r.config["gains"]
    rows = (("x", "kb3", r"k_{b3}"), ("y", "kb3", r"k_{b3}"), ("z", "kb1", r"k_{b1}"))
    err = {c: r.agent(c) - r.agent(f"{c}d") for c in "xyz"}
    zoom = any(max(abs(v) for v in _span(err[c])) < 0.2 * g[kb] for c, kb, _ in rows)
    fig, axs = plt.subplots(
        3, 2 if zoom else 1, figsize=(12 if zoom else 8, 8), sharex=True, squeeze=False, layout="constrained"
    )
    for row, (c, kb, sym) in zip(axs, rows):
        e = err[c]
        for ax in row:
            _plot_agents(ax, r.t, e, r.ids)
            ax.axhline(0, color="0.6", lw=0.5)
            ax.set_ylabel(f"${c} - {c}_d$ [m]")
            ax.grid(alpha=0.3)
        _bound(row[0], g[kb], rf"$\pm {sym}$ = $\pm${g[kb]:g} m", both=True)
        _set_ylim(row[0], e, g[kb], -g[kb])
        if zoom:
            _set_ylim(row[1], e)
            row[1].annotate(
                rf"zoomed: the bounds $\pm {sym}$ = $\pm${g[kb]:g} m are outside this axis",
                xy=(0.995, 0.97),
                xycoords="axes fraction",
                ha="right",
                va="top",
                fontsize=7,
                color=BOUND_STYLE["color"],
            )
    axs[0, 0].set_title("with the barrier bounds")
    if zoom:
        axs[0, 1].set_title("zoomed on the errors")
    for ax in axs[-1]:
        ax.set_xlabel("t [s]")
    _figure_legend(fig, axs)
    fig.suptitle(r"position errors $e = p - p_d$; bounds from $|e_i| \leq \|E\| < k_b$")
    return fig


def _formation_panel(ax, rel, rel_d, links, styles, p, q, lim):
    """One panel of :func:`fig_formation`: the plane (p, q) of positions about the centroid at one
    instant, rel and rel_d (agents, 3), actual and desired, within +-lim m."""
    for link in links:
        ax.plot(rel_d[link, p], rel_d[link, q], color="0.55", ls="--", lw=1.0)
        ax.plot(rel[link, p], rel[link, q], color="k", lw=1.2)
    for n, st in enumerate(styles):
        mk = AGENT_MARKERS[n % len(AGENT_MARKERS)]
        ax.scatter(
            rel_d[n, p],
            rel_d[n, q],
            s=90,
            marker=mk,
            facecolors="none",
            edgecolors=st["color"],
            linewidths=1.3,
            zorder=3,
        )
        ax.scatter(
            rel[n, p],
            rel[n, q],
            s=35,
            marker=mk,
            color=st["color"],
            edgecolors="k",
            linewidths=0.6,
            zorder=4,
        )
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.tick_params(labelsize=7)
    ax.set_xlabel(rf"${'xyz'[p]} - \bar{{{'xyz'[p]}}}$ [m]", fontsize=8)


def _formation_handles(ids, styles):
    """The legend entries of :func:`fig_formation`: one per agent, then the desired marker and
    the two kinds of link."""
    from matplotlib.lines import Line2D

    handles = [
        Line2D(
            [],
            [],
            ls="none",
            marker=AGENT_MARKERS[n % len(AGENT_MARKERS)],
            color=st["color"],
            markeredgecolor="k",
            label=f"agent {a}",
        )
        for n, (a, st) in enumerate(zip(ids, styles))
    ]
    handles += [
        Line2D(
            [],
            [],
            ls="none",
            marker="o",
            markerfacecolor="none",
            markeredgecolor="0.3",
            markersize=9,
            label="desired position (hollow)",
        ),
        Line2D([], [], color="k", lw=1.2, label="actual link"),
        Line2D([], [], color="0.55", ls="--", lw=1.0, label="desired link"),
    ]
    return handles


def fig_formation(r):
    """Formation shape at the instants :data:`SNAPSHOTS`: positions about the centroid.

    One column per instant, one row per plane (x-y, x-z, y-z), all panels at the same
    scale with equal axes: actual positions (filled markers, black edges along the
    topology's links) about their centroid, desired ones (hollow markers, grey dashed
    edges) about theirs.

    Parameters
    ----------
    r : record.Record

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()

    edges = r.config["topology"]["edges"]
    idx = {a: k for k, a in enumerate(r.ids)}
    links = [[idx[edges[k]], idx[edges[k + 1]]] for k in range(0, len(edges), 2)]
    pos = np.stack([r.agent(c) for c in "xyz"], axis=2)
    des = np.stack([r.agent(f"{c}d") for c in "xyz"], axis=2)
    rel = pos - pos.mean(axis=1, keepdims=True)
    rel_d = des - des.mean(axis=1, keepdims=True)
    ks = np.unique(np.round(np.array(SNAPSHOTS) * (len(r.t) - 1)).astype(int))
    lim = 1.15 * max(_span(np.abs(rel[ks]), np.abs(rel_d[ks]))[1], 1e-3)
    styles = agent_styles(len(r.ids))
    planes = ((0, 1), (0, 2), (1, 2))
    fig, axs = plt.subplots(3, len(ks), figsize=(2.7 * len(ks) + 0.8, 9), squeeze=False, layout="constrained")
    for j, k in enumerate(ks):
        for i, (p, q) in enumerate(planes):
            ax = axs[i, j]
            _formation_panel(ax, rel[k], rel_d[k], links, styles, p, q, lim)
            if j == 0:
                ax.set_ylabel(rf"${'xyz'[q]} - \bar{{{'xyz'[q]}}}$ [m]", fontsize=8)
        axs[0, j].set_title(f"t = {r.t[k]:.1f} s", fontsize=9)
    handles = _formation_handles(r.ids, styles)
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 7), fontsize=8, frameon=False)
    fig.suptitle(
        "formation shape: positions about the centroid (actual about the actual centroid, desired about "
        "the desired one), same scale in every panel",
        fontsize=10,
    )
    return fig


def fig_euler(r):
    """Euler angles against their desired values, and the attitude errors with +-kb5.

    |e5_i| < kb5 (eq. 43) bounds each component of agent i's attitude error.

    Parameters
    ----------
    r : record.Record

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()
    kb5 = r.config["gains"]["kb5"]
    fig, axs = plt.subplots(3, 2, figsize=(12, 8), sharex=True, layout="constrained")
    for row, (c, sym) in zip(axs, (("phi", r"\phi"), ("theta", r"\theta"), ("psi", r"\psi"))):
        ang, des = r.agent(c), r.agent(f"{c}d")
        for k in range(len(r.ids)):
            row[0].plot(r.t, des[:, k], label="desired (each agent)" if k == 0 else None, **DESIRED_STYLE)
        _plot_agents(row[0], r.t, ang, r.ids)
        row[0].set_ylabel(f"${sym}$ [rad]")
        e = ang - des
        _plot_agents(row[1], r.t, e, r.ids)
        _bound(row[1], kb5, rf"$\pm k_{{b5}}$ = $\pm${kb5:g} rad", both=True)
        _set_ylim(row[1], e, kb5, -kb5)
        row[1].set_ylabel(f"${sym} - {sym}_d$ [rad]")
        for ax in row:
            ax.grid(alpha=0.3)
    axs[0, 0].set_title("Euler angles (desired: thin black)")
    axs[0, 1].set_title(r"attitude errors; bound $|e_{5,i}| < k_{b5}$ (43)")
    for ax in axs[-1]:
        ax.set_xlabel("t [s]")
    _figure_legend(fig, axs)
    return fig


def fig_controls(r):
    """Thrust and torques with all samples in the axes and the paper's 15 N thrust drawn.

    When a start-up transient dominates a control (the rest spans less than a quarter
    of its range), a second column shows the run after the start-up window
    (:func:`_startup`) with y-limits holding every sample of that time; the 15 N line
    is drawn there too if it falls inside, else a note says where it is.

    Parameters
    ----------
    r : record.Record

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()
    rows = (
        ("u1", r"thrust $u_1$ [N]", (15.0, "15 N (paper)")),
        ("tau_phi", r"$\tau_\phi$ ($u_2$) [N m]", None),
        ("tau_theta", r"$\tau_\theta$ ($u_3$) [N m]", None),
        ("tau_psi", r"$\tau_\psi$ ($u_4$) [N m]", None),
    )
    t0 = _startup(r)
    zoom = any(_startup_dominates(r.t, r.agent(c), t0) for c, _, _ in rows)
    fig, axs = plt.subplots(
        4, 2 if zoom else 1, figsize=(12 if zoom else 8, 9.5), sharex="col", squeeze=False, layout="constrained"
    )
    for row, (c, lab, ref) in zip(axs, rows):
        v = r.agent(c)
        for ax in row:
            _plot_agents(ax, r.t, v, r.ids)
            ax.set_ylabel(lab)
            ax.grid(alpha=0.3)
        _set_ylim(row[0], v, *([ref[0]] if ref else []))
        if zoom:
            _set_ylim(row[1], v[r.t >= t0])
        for ax in row:
            lo, hi = ax.get_ylim()
            if ref and lo <= ref[0] <= hi:
                ax.axhline(ref[0], label=ref[1], **REFERENCE_STYLE).set_gid("reference")
            elif ref:
                ax.annotate(
                    f"{ref[1]}: {'above' if ref[0] > hi else 'below'} this zoomed axis",
                    xy=(0.995, 0.97),
                    xycoords="axes fraction",
                    ha="right",
                    va="top",
                    fontsize=7,
                    color=REFERENCE_STYLE["color"],
                )
    axs[0, 0].set_title("whole run, every sample")
    if zoom:
        axs[0, 1].set_title(f"t >= {t0:g} s (after the start-up), zoomed")
        axs[0, 1].set_xlim(t0, r.t[-1])
    for ax in axs[-1]:
        ax.set_xlabel("t [s]")
    _figure_legend(fig, axs)
    return fig


def fig_rotors(r):
    """The largest and smallest commanded rotor thrust of every agent (the control through the
    mixer) against the limits the plant clips to: [0, max_rotor_thrust] (red).

    Parameters
    ----------
    r : record.Record

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()
    fig, axs = plt.subplots(2, 1, figsize=(8.5, 6.5), sharex=True, layout="constrained")
    lims = rotor_limits(r.metrics.get("rotors"))
    hi, lo = r.agent("rotor_max"), r.agent("rotor_min")
    _plot_agents(axs[0], r.t, hi, r.ids)
    _plot_agents(axs[1], r.t, lo, r.ids)
    for ax, vals in ((axs[0], lims), (axs[1], [0.0])):
        for v in vals:
            ax.axhline(v, label="rotor limit", **BOUND_STYLE).set_gid("bound")
            ax.annotate(
                f"{v:.4g} N",
                xy=(0.995, v),
                xycoords=("axes fraction", "data"),
                xytext=(0, -3),
                textcoords="offset points",
                ha="right",
                va="top",
                fontsize=8,
                color=BOUND_STYLE["color"],
            )
    _set_ylim(axs[0], hi, *lims)
    _set_ylim(axs[1], lo, 0.0)
    clipped = (r.agent("rotors_clipped") > 0).any(axis=1)
    n = int(np.sum(flown(clipped, r.metrics.get("completed"))))
    axs[0].set_title("commanded rotor thrusts" + (f" ({n} steps with a rotor clipped)" if n else " (none clipped)"))
    axs[0].set_ylabel("largest rotor [N]")
    axs[1].set_ylabel("smallest rotor [N]")
    axs[1].set_xlabel("t [s]")
    for ax in axs:
        ax.grid(alpha=0.3)
    _figure_legend(fig, axs)
    return fig


def fig_distances(r):
    """Distance of every pair of agents (own colour and style) against the desired one (thin black).

    Parameters
    ----------
    r : record.Record

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8.5, 4.8), layout="constrained")
    pos = np.stack([r.agent(c) for c in "xyz"], axis=2)
    des = np.stack([r.agent(f"{c}d") for c in "xyz"], axis=2)
    n = len(r.ids)
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    labels = [f"|p{r.ids[i]} - p{r.ids[j]}|" for i, j in pairs]
    d = np.stack([np.linalg.norm(pos[:, i] - pos[:, j], axis=1) for i, j in pairs], axis=1)
    dd = np.stack([np.linalg.norm(des[:, i] - des[:, j], axis=1) for i, j in pairs], axis=1)
    for k in range(len(pairs)):
        ax.plot(r.t, dd[:, k], label="desired" if k == 0 else None, **DESIRED_STYLE)
    _plot_lines(ax, r.t, d, labels, agent_styles(len(pairs)))
    finals = {}
    for lab, v in zip(labels, dd[-1]):
        finals.setdefault(float(f"{v:.6g}"), []).append(lab)
    for v, labs in finals.items():
        ax.annotate(
            f"desired {', '.join(labs)}: {v:g} m",
            xy=(0.995, v),
            xycoords=("axes fraction", "data"),
            ha="right",
            va="bottom",
            fontsize=7,
        )
    _set_ylim(ax, d, dd, 0.0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("distance [m]")
    ax.set_title("inter-agent distances (desired: thin black)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=4, loc="lower right")
    return fig


def _barrier_curves(r, margin, bound_sq):
    """(labels, styles, values (T, k)) of the barrier quantity bound^2 - margin drawn for *margin*:
    each agent's own for ab5, else the true value and (distributed) each agent's estimate
    (labelled ``agent <a>``)."""
    agents = [f"agent {a}" for a in r.ids]
    if margin == "ab5":
        return agents, agent_styles(len(r.ids)), bound_sq - r.agent("ab5")
    labels, styles, cols = ["true (from all states)"], [TRUE_STYLE], [bound_sq - r.col(margin)]
    if r.metrics.get("mode") == "distributed":
        labels += agents
        styles += agent_styles(len(r.ids))
        cols += list((bound_sq - r.agent(f"{margin}_est")).T)
    return labels, styles, np.stack(cols, axis=1)


def fig_margins(r):
    """Every barrier quantity against its bound (the run stops where one reaches it).

    Rows: ||E1||^2 < kb1^2, E1^T L E1 < ke1^2 (23), ||E3||^2 < kb3^2,
    E3^T (L x I2) E3 < ke3^2 (34) (true values, and in distributed mode each agent's
    estimate), ||e5_i||^2 < kb5^2 (43) per agent; each as bound^2 - margin of the
    record. Left: the whole run, on a log axis where the values and the bound span
    more than two decades (values below :data:`LOG_FLOOR` of the bound not drawn, the
    axis says how many); the closest approach to the bound is marked. Right: the
    start-up window (:func:`_startup`) on a linear axis from 0 to the bound.

    Parameters
    ----------
    r : record.Record

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()
    g = r.config["gains"]
    t0 = _startup(r)
    early = r.t <= t0
    fig, axs = plt.subplots(
        len(BARRIERS), 2, figsize=(12, 13), sharex="col", layout="constrained", gridspec_kw={"width_ratios": [3, 2]}
    )
    for row, (margin, gain, quantity, unit, sym) in zip(axs, BARRIERS):
        b = g[gain] ** 2
        labels, styles, q = _barrier_curves(r, margin, b)
        shown = np.where(q >= LOG_FLOOR * b, q, np.nan)
        lo, hi = _span(shown, b)
        log = bool(np.isfinite(shown).any() and hi / lo > 100)
        notes, closest = [], None
        ratio = q / b
        if np.isfinite(ratio).any():
            closest = np.unravel_index(np.nanargmax(ratio), ratio.shape)
            k, c = closest
            who = labels[c] + (" estimate" if c and margin != "ab5" else "")
            notes.append(f"closest: {100 * ratio[k, c]:.3g} % of the bound ({who}, t = {r.t[k]:.3g} s)")
        hidden = int(np.sum(np.isfinite(q) & ~np.isfinite(shown)))
        if log and hidden:
            notes.append(f"{hidden} sample{'s' if hidden > 1 else ''} < {LOG_FLOOR:g} x bound not drawn")
        _plot_lines(row[0], r.t, shown if log else q, labels, styles, log, notes)
        _plot_lines(row[1], r.t[early], q[early], labels, styles)
        if closest is not None:
            for ax in row if r.t[k] <= t0 else row[:1]:
                ax.plot(
                    r.t[k], q[k, c], ls="none", marker="o", ms=7, mfc="none", mec="k", mew=1.3, label="closest approach"
                )
        for ax in row:
            _bound(ax, b, rf"${sym}^2$ = {b:.4g} {unit}")
            ax.set_ylabel(f"{quantity} [{unit}]")
            ax.grid(alpha=0.3)
        if log:
            row[0].set_yscale("log")
            row[0].set_ylim(lo / 3, hi * 3)
        else:
            _set_ylim(row[0], q, 0.0, b)
        _set_ylim(row[1], q[early], 0.0, b)
    axs[0, 0].set_title("whole run (log axis where the values span more than two decades)")
    axs[0, 1].set_title(f"start-up: first {t0:g} s, linear axis from 0 to the bound")
    for ax in axs[-1]:
        ax.set_xlabel("t [s]")
    axs[0, 1].set_xlim(0.0, t0)
    _figure_legend(fig, axs)
    agents = (
        "each agent's estimate (rows 1-4) and its own attitude error (row 5)"
        if r.metrics.get("mode") == "distributed"
        else "each agent's own attitude error (row 5)"
    )
    fig.suptitle(
        r"barrier quantities $k^2 - a$ against their bounds $k^2$ ($a$: the recorded margin; the run "
        f"stops where one reaches its bound)\nagent lines: {agents}",
        fontsize=10,
    )
    return fig


def fig_estimates(r):
    """Each agent's consensus estimates (distributed mode) against the true centralized values.

    Parameters
    ----------
    r : record.Record

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()
    fig, axs = plt.subplots(3, 2, figsize=(11, 8.5), sharex=True, layout="constrained")
    items = (
        ("ab1", r"$a_{b1}$ [m$^2$]"),
        ("ae1", r"$a_{e1}$ [m$^2$]"),
        ("ab3", r"$a_{b3}$ [m$^2$]"),
        ("ae3", r"$a_{e3}$ [m$^2$]"),
    )
    for ax, (name, lab) in zip(axs.flat[:4], items):
        ax.plot(r.t, r.col(name), label="true (centralized)", **TRUE_STYLE)
        _plot_agents(ax, r.t, r.agent(f"{name}_est"), r.ids)
        ax.set_ylabel(lab)
    for ax, (name, lab) in zip(
        axs.flat[4:], (("alpha2", r"$\alpha_{2i} - $ true [m/s]"), ("alpha4x", r"$\alpha_{4i,x} - $ true [m/s]"))
    ):
        _plot_agents(ax, r.t, r.agent(name) - r.agent(f"{name}_true"), r.ids)
        ax.axhline(0, color="0.6", lw=0.5)
        ax.set_ylabel(lab)
    for ax in axs.flat:
        ax.grid(alpha=0.3)
    for ax in axs[-1]:
        ax.set_xlabel("t [s]")
    _figure_legend(fig, axs)
    fig.suptitle(
        "each agent's consensus estimate against the true (centralized) value; bottom: the estimated "
        "virtual controls minus their centralized values",
        fontsize=10,
    )
    return fig


MAKERS = dict(
    zip(
        FIGURES,
        [
            fig_trajectories,
            fig_position_errors,
            fig_formation,
            fig_euler,
            fig_controls,
            fig_rotors,
            fig_distances,
            fig_margins,
            fig_estimates,
        ],
    )
)
"""The function making each figure of :data:`FIGURES` from a record."""


def _unit(u):
    """A unit as the report writes it: ``(N m)^2 s`` (the effort unit of records written before
    metrics.json said ``N^2 m^2 s``) as ``N^2 m^2 s``; any other unit as it is."""
    m = re.fullmatch(r"\(([^()]*)\)\^2(.*)", str(u))
    return " ".join(f"{f}^2" for f in m.group(1).split()) + m.group(2) if m else u


def _fmt(v, nd=4):
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return f"{v:.{nd}g}"
    return str(v)


def report_md(r, figs):
    m = r.metrics
    ids = [str(a) for a in r.ids]
    lines = [f"# Run report: {m.get('scenario')} [{m.get('mode')}]", ""]
    status = "completed" if m.get("completed") else f"STOPPED: {m.get('stop_reason')}"
    lines += [
        f"- status: {status}",
        f"- engine: {m.get('engine')}, {m.get('agents')} agents, dt = {m.get('dt')} s, "
        f"{m.get('steps')} steps, t_final = {_fmt(m.get('t_final'))} s",
        f"- wall time: {_fmt(m.get('wall_time_s'))} s ({_fmt(m.get('real_time_factor'))} x real time)",
    ]
    if m.get("launcher"):
        lines.append(f"- launcher: {m['launcher'].get('stop_reason')}")
    lines += [
        "",
        "## Tracking",
        "",
        "| metric | " + " | ".join(f"agent {a}" for a in ids) + " | mean |",
        "|---|" + "---|" * (len(ids) + 1),
    ]

    def row(label, d, key="mean"):
        if not d:
            return
        pa = d.get("per_agent", {})
        lines.append(f"| {label} | " + " | ".join(_fmt(pa.get(a)) for a in ids) + f" | {_fmt(d.get(key))} |")

    row("position RMSE [m]", m.get("rmse_position_m"))
    ss = m.get("steady_state_error_m") or {}
    row(f"steady-state error, last {ss.get('window_s')} s [m]", ss)
    st = m.get("settling_time_s") or {}
    row(f"settling time, abs(e) < {st.get('tolerance_m')} m [s] (max)", st, "max")
    lines += [
        "",
        "## Controls",
        "",
        "| input | statistic | " + " | ".join(f"agent {a}" for a in ids) + " | mean |",
        "|---|---|" + "---|" * (len(ids) + 1),
    ]
    for name, d in (m.get("controls") or {}).items():
        for stat in ("peak", "rms", "steady", "effort"):
            sd = d.get(stat) or {}
            unit = _unit(sd.get("unit", d.get("unit")))
            pa = sd.get("per_agent", {})
            lines.append(
                f"| {name} [{unit}] | {stat} | "
                + " | ".join(_fmt(pa.get(a)) for a in ids)
                + f" | {_fmt(sd.get('mean'))} |"
            )
    lines += ["", "## Safety", ""]
    mind = m.get("min_inter_agent_distance_m") or {}
    lines.append(f"- minimum inter-agent distance: {_fmt(mind.get('value'))} m (agents {mind.get('pair')})")
    lines.append(f"- steps with the desired attitude clipped to max_tilt: {m.get('saturated_steps')}")
    rot = m.get("rotors")
    if rot:
        lims = rotor_limits(rot)
        lines.append(
            f"- agent-steps with a rotor clipped to [0, {'/'.join(f'{v:.4g}' for v in lims) or 'no limit'}] N: "
            f"{rot.get('clipped_steps')} (first at t = {_fmt(rot.get('first_clipped_t'))} s); commanded rotor "
            f"thrust {_fmt(rot.get('commanded_min_N'))}..{_fmt(rot.get('commanded_max_N'))} N"
        )
    lines += ["", "| barrier margin | minimum | samples <= 0 |", "|---|---|---|"]
    viol = m.get("barrier_violations") or {}
    for k, v in (m.get("min_barrier_margin") or {}).items():
        lines.append(f"| {k} | {_fmt(v)} | {viol.get(k, 'n/a')} |")
    lines += ["", "## Figures", ""]
    for f in figs:
        lines += [f"### {f.replace('_', ' ')}", "", f"![{f}](figures/{f}.png)", ""]
    return "\n".join(lines) + "\n"


def make_report(run_dir, log=None):
    """Write figures/*.png and report.md for a run record; returns the list of figure names."""
    r = Record(run_dir)
    figdir = r.dir / "figures"
    figdir.mkdir(exist_ok=True)
    made = []
    if len(r.t) < 2:
        (r.dir / "report.md").write_text(report_md(r, []))
        return made
    for name in FIGURES:
        if name == "consensus_estimates" and r.metrics.get("mode") != "distributed":
            continue
        if name == "rotor_thrusts" and f"rotor_max_{r.ids[0]}" not in r.idx:  # a record without rotor columns
            continue
        _save(MAKERS[name](r), figdir / f"{name}.png")
        made.append(name)
    tmp = r.dir / ".report.md.tmp"
    tmp.write_text(report_md(r, made))
    tmp.replace(r.dir / "report.md")
    return made


def main(argv=None):

    ap = ArgumentParser(
        prog="blf-report",
        description="Write figures/ and report.md into each run "
        "record (made by blf-run, blf-launch or blf-compare); the metrics of a record "
        "whose writer was killed are rebuilt from its rows first.",
        epilog="Exit codes: 0 every report written; 1 a report cannot be written "
        "(e.g. disk full); 2 a missing or bad run record.",
    )
    ap.add_argument(
        "run_dir",
        nargs="+",
        help="run record directory (config.yaml, timeseries.csv, "
        "metrics.json); several are reported one after the other",
    )
    args = ap.parse_args(argv)
    try:
        for d in args.run_dir:
            try:
                m, rebuilt = rebuild_metrics(d)  # a record whose writer was killed: its metrics, from its rows
            except (OSError, ValueError) as exc:  # a name too long, a NUL in it: no record there
                why = getattr(exc, "strerror", None) or exc
                raise BlfError(f"{short_repr(d)}: not a readable run record: {why}") from None
            if rebuilt:
                print(
                    f"{d}: the writer of this record stopped at step {m['steps']} before the run ended: "
                    "metrics.json rebuilt from its rows (completed: false)"
                )
            elif m.get("in_progress"):
                print(
                    f"{d}: the run is still in progress (writer pid {m.get('writer_pid')}): reporting the rows so far"
                )
            bad = Record(d).inconsistent
            if bad:
                print(f"blf-report: warning: {d}: {bad}; reporting the rows as they are", file=sys.stderr)
            figs = make_report(d)
            print(f"{d}: report.md and {len(figs)} figures in {pathlib.Path(d) / 'figures'}")
    except OSError as exc:
        where = exc.filename or d
        print(f"blf-report: error: cannot write the report of {d}: {where}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    except BlfError as exc:
        print(f"blf-report: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
