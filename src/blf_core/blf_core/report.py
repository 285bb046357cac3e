"""``blf-report RUN_DIR``: figures (PNG, in the spirit of the paper's Figs. 5-25) and
``report.md`` for any run record (offline or ROS).

Figures written to ``RUN_DIR/figures/``:

==========================  ===========================================================
trajectories_3d.png         3-D controlled vs desired trajectories (Figs. 5, 10, 22, 24)
position_errors.png         position error per agent and axis (Figs. 6, 11, 12, 19)
formation_snapshots.png     formation shape at several instants (Figs. 7, 14, 23, 25)
euler_angles.png            Euler angles vs desired (Figs. 8, 15, 20)
controls.png                thrust and torques (Figs. 9, 16, 21)
distances.png               inter-agent distances (Fig. 17)
barrier_margins.png         every barrier margin as a fraction of its bound
consensus_estimates.png     each distributed estimate against its true centralized value
==========================  ===========================================================
"""
import pathlib
import sys

import numpy as np

from .errors import BlfError
from .record import Record, rebuild_metrics

FIGURES = ["trajectories_3d", "position_errors", "formation_snapshots", "euler_angles", "controls", "distances",
           "barrier_margins", "consensus_estimates"]


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _colors(n):
    plt = _plt()
    cmap = plt.get_cmap("tab10" if n <= 10 else "viridis")
    return [cmap(i % 10 if n <= 10 else i / max(n - 1, 1)) for i in range(n)]


def _save(fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)


def _thin(n_rows, max_points=4000):
    step = max(1, n_rows // max_points)
    return slice(None, None, step)


def fig_trajectories(r, out):
    plt = _plt()
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    s = _thin(len(r.t))
    for i, (a, c) in enumerate(zip(r.ids, _colors(len(r.ids)))):
        ax.plot(r.col(f"x_{a}")[s], r.col(f"y_{a}")[s], r.col(f"z_{a}")[s], color=c, lw=1.4, label=f"agent {a}")
        ax.plot(r.col(f"xd_{a}")[s], r.col(f"yd_{a}")[s], r.col(f"zd_{a}")[s], color=c, lw=1.0, ls="--",
                label=f"agent {a} desired")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title("controlled (solid) vs desired (dashed) trajectories")
    ax.legend(fontsize=7, ncol=2, loc="upper left")
    _save(fig, out)


def fig_position_errors(r, out):
    plt = _plt()
    fig, axs = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for ax, c in zip(axs, "xyz"):
        for a, col in zip(r.ids, _colors(len(r.ids))):
            ax.plot(r.t, r.col(f"{c}_{a}") - r.col(f"{c}d_{a}"), color=col, lw=1.1, label=f"agent {a}")
        ax.axhline(0, color="k", lw=0.5)
        ax.set_ylabel(f"{c} - {c}d [m]")
        ax.grid(alpha=0.3)
    axs[0].legend(fontsize=8, ncol=min(len(r.ids), 5))
    axs[0].set_title("position errors")
    axs[-1].set_xlabel("t [s]")
    _save(fig, out)


def fig_formation(r, out):
    plt = _plt()
    edges = r.config["topology"]["edges"]
    pairs = [(edges[k], edges[k + 1]) for k in range(0, len(edges), 2)]
    pos = {a: np.stack([r.col(f"x_{a}"), r.col(f"y_{a}"), r.col(f"z_{a}")], axis=1) for a in r.ids}
    des = {a: np.stack([r.col(f"xd_{a}"), r.col(f"yd_{a}"), r.col(f"zd_{a}")], axis=1) for a in r.ids}
    k_snap = np.unique(np.linspace(0, len(r.t) - 1, 6).astype(int))
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    cols = _colors(len(r.ids))
    for k in k_snap:
        for u, v in pairs:
            ax.plot(*zip(pos[u][k], pos[v][k]), color="tab:orange", lw=1.5)
            ax.plot(*zip(des[u][k], des[v][k]), color="tab:blue", lw=0.8, ls="--")
        for a, c in zip(r.ids, cols):
            ax.scatter(*pos[a][k], color=c, s=18)
        ax.text(*pos[r.ids[0]][k], f" t={r.t[k]:.1f}s", fontsize=7)
    s = _thin(len(r.t), 1500)
    for a, c in zip(r.ids, cols):
        ax.plot(pos[a][s, 0], pos[a][s, 1], pos[a][s, 2], color=c, lw=0.5, alpha=0.5, label=f"agent {a}")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title("formation shape: actual (orange) vs desired (blue dashed) edges")
    ax.legend(fontsize=7)
    _save(fig, out)


def fig_euler(r, out):
    plt = _plt()
    fig, axs = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for ax, c, lab in zip(axs, ("phi", "theta", "psi"), ("roll phi", "pitch theta", "yaw psi")):
        for a, col in zip(r.ids, _colors(len(r.ids))):
            ax.plot(r.t, r.col(f"{c}_{a}"), color=col, lw=1.1, label=f"agent {a}")
            ax.plot(r.t, r.col(f"{c}d_{a}"), color=col, lw=0.9, ls="--")
        ax.set_ylabel(f"{lab} [rad]")
        ax.grid(alpha=0.3)
    axs[0].legend(fontsize=8, ncol=min(len(r.ids), 5))
    axs[0].set_title("Euler angles (solid) vs desired (dashed)")
    axs[-1].set_xlabel("t [s]")
    _save(fig, out)


def fig_controls(r, out):
    plt = _plt()
    fig, axs = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    labels = (("u1", "thrust u1 [N]"), ("tau_phi", "tau_phi (u2) [N m]"), ("tau_theta", "tau_theta (u3) [N m]"),
              ("tau_psi", "tau_psi (u4) [N m]"))
    for ax, (c, lab) in zip(axs, labels):
        for a, col in zip(r.ids, _colors(len(r.ids))):
            ax.plot(r.t, r.col(f"{c}_{a}"), color=col, lw=1.0, label=f"agent {a}")
        ax.set_ylabel(lab, fontsize=9)
        ax.grid(alpha=0.3)
        v = r.agent(c)
        lo, hi = np.percentile(v, [0.5, 99.5])        # keep the one-step start-up spike from flattening the plot
        pad = 0.1 * max(hi - lo, 1e-6)
        ax.set_ylim(lo - pad, hi + pad)
    axs[0].axhline(15.0, color="k", lw=0.6, ls=":", label="15 N (paper)")
    axs[0].legend(fontsize=8, ncol=min(len(r.ids) + 1, 5))
    axs[0].set_title("control inputs (axis limits: 0.5-99.5 percentile)")
    axs[-1].set_xlabel("t [s]")
    _save(fig, out)


def fig_distances(r, out):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    n = len(r.ids)
    cols = _colors(n * (n - 1) // 2)
    k = 0
    for i in range(n):
        for j in range(i + 1, n):
            a, b = r.ids[i], r.ids[j]
            d = np.sqrt(sum((r.col(f"{c}_{a}") - r.col(f"{c}_{b}")) ** 2 for c in "xyz"))
            dd = np.sqrt(sum((r.col(f"{c}d_{a}") - r.col(f"{c}d_{b}")) ** 2 for c in "xyz"))
            ax.plot(r.t, d, color=cols[k], lw=1.2, label=f"|p{a} - p{b}|")
            ax.plot(r.t, dd, color=cols[k], lw=0.8, ls="--")
            k += 1
    ax.set_xlabel("t [s]")
    ax.set_ylabel("distance [m]")
    ax.set_title("inter-agent distances (dashed: desired)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=3)
    _save(fig, out)


def fig_margins(r, out):
    plt = _plt()
    g = r.config["gains"]
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for name, bound, lab in (("ab1", g["kb1"], "a_b1 / kb1^2"), ("ae1", g["ke1"], "a_e1 / ke1^2"),
                             ("ab3", g["kb3"], "a_b3 / kb3^2"), ("ae3", g["ke3"], "a_e3 / ke3^2")):
        ax.plot(r.t, r.col(name) / bound ** 2, lw=1.4, label=lab)
    for a in r.ids:
        ax.plot(r.t, r.col(f"ab5_{a}") / g["kb5"] ** 2, lw=0.9, ls="--", label=f"a_b5 / kb5^2 agent {a}")
    ax.axhline(0, color="r", lw=1.0, label="barrier")
    ax.set_ylim(-0.05, 1.05)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("margin / bound [-]")
    ax.set_title("barrier margins (1: at the centre, 0: on the barrier)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=3)
    _save(fig, out)


def fig_estimates(r, out):
    plt = _plt()
    fig, axs = plt.subplots(3, 2, figsize=(10, 8), sharex=True)
    items = (("ab1", "a_b1 [m^2]"), ("ae1", "a_e1 [m^2]"), ("ab3", "a_b3 [m^2]"), ("ae3", "a_e3 [m^2]"))
    cols = _colors(len(r.ids))
    for ax, (name, lab) in zip(axs.flat[:4], items):
        ax.plot(r.t, r.col(name), color="k", lw=2.0, alpha=0.5, label="true (centralized)")
        for a, c in zip(r.ids, cols):
            ax.plot(r.t, r.col(f"{name}_est_{a}"), color=c, lw=1.0, ls="--", label=f"agent {a}")
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    for ax, (name, lab) in zip(axs.flat[4:], (("alpha2", "alpha_2i - true [m/s]"),
                                             ("alpha4x", "alpha_4i,x - true [m/s]"))):
        for a, c in zip(r.ids, cols):
            ax.plot(r.t, r.col(f"{name}_{a}") - r.col(f"{name}_true_{a}"), color=c, lw=1.0, label=f"agent {a}")
        ax.axhline(0, color="k", lw=0.5)
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    axs[0, 0].legend(fontsize=7)
    axs[0, 0].set_title("consensus estimates (dashed) vs true values")
    axs[-1, 0].set_xlabel("t [s]")
    axs[-1, 1].set_xlabel("t [s]")
    _save(fig, out)


MAKERS = dict(zip(FIGURES, [fig_trajectories, fig_position_errors, fig_formation, fig_euler, fig_controls,
                            fig_distances, fig_margins, fig_estimates]))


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
    lines += [f"- status: {status}", f"- engine: {m.get('engine')}, {m.get('agents')} agents, dt = {m.get('dt')} s, "
              f"{m.get('steps')} steps, t_final = {_fmt(m.get('t_final'))} s",
              f"- wall time: {_fmt(m.get('wall_time_s'))} s ({_fmt(m.get('real_time_factor'))} x real time)"]
    if m.get("launcher"):
        lines.append(f"- launcher: {m['launcher'].get('stop_reason')}")
    lines += ["", "## Tracking", "", "| metric | " + " | ".join(f"agent {a}" for a in ids) + " | mean |",
              "|---|" + "---|" * (len(ids) + 1)]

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
    lines += ["", "## Controls", "", "| input | statistic | " + " | ".join(f"agent {a}" for a in ids) + " | mean |",
              "|---|---|" + "---|" * (len(ids) + 1)]
    for name, d in (m.get("controls") or {}).items():
        for stat in ("peak", "rms", "steady", "effort"):
            sd = d.get(stat) or {}
            unit = sd.get("unit", d.get("unit"))
            pa = sd.get("per_agent", {})
            lines.append(f"| {name} [{unit}] | {stat} | " + " | ".join(_fmt(pa.get(a)) for a in ids)
                         + f" | {_fmt(sd.get('mean'))} |")
    lines += ["", "## Safety", ""]
    mind = m.get("min_inter_agent_distance_m") or {}
    lines.append(f"- minimum inter-agent distance: {_fmt(mind.get('value'))} m (agents {mind.get('pair')})")
    lines.append(f"- steps with the desired attitude clipped to max_tilt: {m.get('saturated_steps')}")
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
        MAKERS[name](r, figdir / f"{name}.png")
        made.append(name)
    tmp = r.dir / ".report.md.tmp"
    tmp.write_text(report_md(r, made))
    tmp.replace(r.dir / "report.md")
    return made


def main(argv=None):
    import argparse
    ap = argparse.ArgumentParser(prog="blf-report", description="Figures and report.md for a run record.")
    ap.add_argument("run_dir", nargs="+")
    args = ap.parse_args(argv)
    try:
        for d in args.run_dir:
            m, rebuilt = rebuild_metrics(d)  # a record whose writer was killed: its metrics, from its rows
            if rebuilt:
                print(f"{d}: the writer of this record stopped at step {m['steps']} before the run ended: "
                      "metrics.json rebuilt from its rows (completed: false)")
            elif m.get("in_progress"):
                print(f"{d}: the run is still in progress (writer pid {m.get('writer_pid')}): reporting the rows "
                      "so far")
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
