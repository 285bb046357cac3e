"""The figures of blf-report, inspected as matplotlib objects (issue #14, item 6).

Each test renders the figure of a short offline run and checks what a reader of the
figure relies on: every barrier bound drawn at the value of the record's gains, the
barrier values on a log axis where they span decades, the closest approach to the
attitude barrier near t = 0 visible, every agent with its own (colour, line style),
axis limits that hold all the data and the reference lines, a formation drawn at its
own scale, and a unit on every axis.
"""

import re

import numpy as np
import pytest
from matplotlib.colors import to_rgba

from blf_core.tools import report
from blf_core.record.store import Record

from helpers import CONFIG as CFG

RUNS = ("s1_distributed", "s1_centralized", "helix4_distributed")


@pytest.fixture(scope="module")
def records(tmp_path_factory):
    from blf_core.scenario.config import load_scenario
    from blf_core.engine import run

    base = tmp_path_factory.mktemp("figs")
    out = {}
    for name in RUNS:
        run(load_scenario(CFG / f"{name}.yaml", ["horizon=2"]), base / name, progress=False)
        out[name] = Record(base / name)
    return out


@pytest.fixture
def figure():
    """Make a figure of a record; closes it after the test."""
    made = []

    def make(fn, r):
        fig = fn(r)
        made.append(fig)
        return fig

    yield make
    for fig in made:
        report.pyplot().close(fig)


def lines(ax, gid=None, prefix=None):
    out = []
    for ln in ax.get_lines():
        g = ln.get_gid() or ""
        if (gid is None or g == gid) and (prefix is None or g.startswith(prefix)):
            out.append(ln)
    return out


def data_lines(ax):
    """The lines that draw data (not bounds, references or markers)."""
    return [ln for ln in ax.get_lines() if ln.get_gid() not in (None, "bound", "reference")]


def finite_y(lns, xlim=None):
    vals = []
    for ln in lns:
        x, y = np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float)
        keep = np.isfinite(y)
        if xlim is not None:
            keep &= (x >= xlim[0]) & (x <= xlim[1])
        vals.append(y[keep])
    return np.concatenate(vals) if vals else np.array([])


def assert_ylim_holds(ax, values):
    lo, hi = ax.get_ylim()
    v = np.asarray(values, float)
    assert v.size and lo <= v.min() and v.max() <= hi, (ax.get_ylabel(), (lo, hi), (v.min(), v.max()))


# ---------------------------------------------------------------- barrier figure
@pytest.mark.parametrize("name", ["s1_distributed", "s1_centralized"])
def test_every_barrier_is_drawn_against_its_bound(records, figure, name):
    r = records[name]
    g = r.config["gains"]
    fig = figure(report.fig_margins, r)
    axs = np.array(fig.axes[:10]).reshape(5, 2)
    bound_rgba = to_rgba(report.BOUND_STYLE["color"])
    for row, (margin, gain, *_) in zip(axs, report.BARRIERS):
        for ax in row:
            (bound,) = lines(ax, "bound")
            assert np.allclose(bound.get_ydata(), g[gain] ** 2)
            lo, hi = ax.get_ylim()
            assert lo < g[gain] ** 2 < hi
            # no data line shares the bound's colour: it stays apart from every curve
            assert all(to_rgba(ln.get_color()) != bound_rgba for ln in data_lines(ax))
        # the drawn values are the barrier quantities bound^2 - margin of the record, not a normalised margin
        left = row[0]
        if margin == "ab5":
            expect = g[gain] ** 2 - r.agent("ab5")
            drawn = np.stack([ln.get_ydata() for ln in lines(left, prefix="agent ")], axis=1)
        else:
            expect = (g[gain] ** 2 - r.col(margin))[:, None]
            drawn = np.asarray(lines(left, "true (from all states)")[0].get_ydata(), float)[:, None]
        shown = np.isfinite(drawn)
        np.testing.assert_allclose(drawn[shown], expect[shown], rtol=1e-12)


@pytest.mark.parametrize("name", ["s1_distributed", "s1_centralized"])
def test_barrier_axis_is_logarithmic_exactly_where_the_values_span_decades(records, figure, name):
    r = records[name]
    g = r.config["gains"]
    fig = figure(report.fig_margins, r)
    scales = []
    for ax, (_, gain, *_) in zip(fig.axes[0:10:2], report.BARRIERS):
        b = g[gain] ** 2
        v = finite_y(data_lines(ax))
        v = v[v >= report.LOG_FLOOR * b]
        spans_decades = max(v.max(), b) / v.min() > 100
        scales.append(ax.get_yscale())
        assert ax.get_yscale() == ("log" if spans_decades else "linear"), ax.get_ylabel()
        assert_ylim_holds(ax, np.append(v, b))
    assert "log" in scales  # the 2 s runs have barriers far from their bounds


def test_the_closest_approach_to_the_attitude_barrier_near_t0_is_visible(records, figure):
    """s1_distributed: |e5|^2 of agent 3 reaches 90 % of kb5^2 at t = 0 (a_b5 = 0.1 kb5^2), the dip the
    normalised plot hid. The start-up panel shows it on a linear axis from 0 to the bound."""
    r = records["s1_distributed"]
    kb5sq = r.config["gains"]["kb5"] ** 2
    closest = 1 - np.min(r.agent("ab5")) / kb5sq
    assert closest > 0.8
    fig = figure(report.fig_margins, r)
    ax = fig.axes[9]  # row ab5, start-up column
    assert ax.get_yscale() == "linear" and ax.get_xlim()[0] <= 0.0
    lo, hi = ax.get_ylim()
    peak = finite_y(lines(ax, prefix="agent "), ax.get_xlim()).max()
    assert peak == pytest.approx(closest * kb5sq, rel=1e-9)
    assert (peak - lo) / (hi - lo) > 0.7  # the approach fills most of the axis height
    marker = [ln for ln in ax.get_lines() if ln.get_label() == "closest approach"]
    assert marker and marker[0].get_ydata()[0] == pytest.approx(peak)
    notes = [t.get_text() for leg in ax.figure.axes[8].artists for t in leg.get_texts()]
    assert any(re.search(r"closest: 9\d(\.\d+)? % of the bound \(agent 3", n) for n in notes), notes


def test_values_below_the_rounding_floor_are_counted_not_hidden(records, figure):
    r = records["s1_centralized"]
    fig = figure(report.fig_margins, r)
    for ax, (margin, gain, *_) in zip(fig.axes[0:10:2], report.BARRIERS):
        if ax.get_yscale() != "log":
            continue
        b = r.config["gains"][gain] ** 2
        q = b - (r.agent("ab5") if margin == "ab5" else r.col(margin))
        below = int(np.sum(q < report.LOG_FLOOR * b))
        notes = " ".join(t.get_text() for leg in ax.artists for t in leg.get_texts())
        assert (f"{below} sample" in notes) == (below > 0), (margin, below, notes)


# ---------------------------------------------------------------- agents
def test_agent_styles_differ_in_colour_and_line_style():
    reserved = {to_rgba(c) for c in (report.BOUND_STYLE["color"], report.REFERENCE_STYLE["color"], "k", "tab:gray")}
    for n in (1, 2, 3, 4, 8, 9, 40):
        st = report.agent_styles(n)
        pairs = {(to_rgba(s["color"]), s["ls"]) for s in st}
        assert len(pairs) == n
        assert not {p[0] for p in pairs} & reserved
        for a, b in zip(st, st[1:]):
            assert to_rgba(a["color"]) != to_rgba(b["color"]) and a["ls"] != b["ls"]


@pytest.mark.parametrize("name", ["s1_distributed", "helix4_distributed"])
def test_every_figure_gives_each_agent_its_own_colour_and_line_style(records, figure, name):
    r = records[name]
    for fig_name, fn in report.MAKERS.items():
        if fig_name in ("formation_snapshots", "distances"):  # markers, agent pairs: checked elsewhere
            continue
        fig = figure(fn, r)
        checked = 0
        for ax in fig.axes:
            agents = lines(ax, prefix="agent ")
            if not agents:
                continue
            assert sorted(ln.get_gid() for ln in agents) == sorted(f"agent {a}" for a in r.ids), fig_name
            pairs = {(to_rgba(ln.get_color()), ln.get_linestyle()) for ln in agents}
            assert len(pairs) == len(r.ids), (fig_name, ax.get_ylabel())
            checked += 1
        assert checked, fig_name
        legend_text = {
            t.get_text()
            for leg in fig.legends + [ax.get_legend() for ax in fig.axes if ax.get_legend()]
            for t in leg.get_texts()
        }
        assert {f"agent {a}" for a in r.ids} <= legend_text, (fig_name, legend_text)
    fig = figure(report.fig_distances, r)
    (ax,) = fig.axes
    n = len(r.ids)
    pairs = [ln for ln in ax.get_lines() if (ln.get_gid() or "").startswith("|p")]
    assert len(pairs) == n * (n - 1) // 2
    assert len({(to_rgba(ln.get_color()), ln.get_linestyle()) for ln in pairs}) == len(pairs)


def test_curves_that_lie_on_each_other_are_named(tmp_path, figure):
    """s1_distributed on the complete graph with the same altitude error for every agent: the three
    agents are alike (same start errors, same neighbours), so their x errors coincide."""
    from blf_core.scenario.config import load_scenario
    from blf_core.engine import run

    sets = ["horizon=2", "topology=topology_complete3.yaml"]
    zd0 = load_scenario(CFG / "s1_distributed.yaml", sets).trajectory(0.0)[0][:, 2]
    sets.append(f"initial.X1={[float(z) + 0.25 for z in zd0]}")  # e1(0) = 0.25 m for every agent
    run(load_scenario(CFG / "s1_distributed.yaml", sets), tmp_path / "r", progress=False)
    r = Record(tmp_path / "r")
    e = r.agent("x") - r.agent("xd")
    assert np.ptp(e[:, 0] - e[:, 1]) < 1e-9 * np.ptp(e) and np.ptp(e[:, 0] - e[:, 2]) < 1e-9 * np.ptp(e)
    fig = figure(report.fig_position_errors, r)
    notes = [t.get_text() for leg in fig.axes[0].artists for t in leg.get_texts()]
    assert any("agents 1, 2, 3 coincide" in n for n in notes), notes


# ---------------------------------------------------------------- errors
@pytest.mark.parametrize("name", ["s1_distributed", "s1_centralized"])
def test_error_plots_draw_plus_minus_the_barrier_bound(records, figure, name):
    r = records[name]
    g = r.config["gains"]
    fig = figure(report.fig_position_errors, r)
    ncol = 2 if len(fig.axes) >= 6 else 1
    left = fig.axes[0 : 3 * ncol : ncol]
    for ax, kb in zip(left, ("kb3", "kb3", "kb1")):
        ys = sorted(float(ln.get_ydata()[0]) for ln in lines(ax, "bound"))
        assert ys == pytest.approx([-g[kb], g[kb]])
        assert_ylim_holds(ax, ys + list(finite_y(lines(ax, prefix="agent "))))
    fig = figure(report.fig_euler, r)
    for ax in fig.axes[1:6:2]:
        ys = sorted(float(ln.get_ydata()[0]) for ln in lines(ax, "bound"))
        assert ys == pytest.approx([-g["kb5"], g["kb5"]])
        assert_ylim_holds(ax, ys + list(finite_y(lines(ax, prefix="agent "))))


# ---------------------------------------------------------------- controls
@pytest.mark.parametrize("name", ["s1_distributed", "s1_centralized"])
def test_control_limits_hold_every_sample_and_the_15_N_line(records, figure, name):
    r = records[name]
    fig = figure(report.fig_controls, r)
    ncol = 2 if len(fig.axes) == 8 else 1
    for k, (ax, c) in enumerate(zip(fig.axes[::ncol], ("u1", "tau_phi", "tau_theta", "tau_psi"))):
        assert_ylim_holds(ax, r.agent(c))  # the whole column: every sample, no percentile clipping
        if c == "u1":
            (ref,) = lines(ax, "reference")
            assert ref.get_ydata()[0] == 15.0 and ref.get_label() == "15 N (paper)"
            assert_ylim_holds(ax, [15.0])
    if ncol == 2:  # the zoomed column: every sample of its time window
        for ax, c in zip(fig.axes[1::2], ("u1", "tau_phi", "tau_theta", "tau_psi")):
            t0, t1 = ax.get_xlim()
            assert t0 > 0 and re.search(r"t >= [\d.]+ s", fig.axes[1].get_title())
            assert_ylim_holds(ax, r.agent(c)[(r.t >= t0) & (r.t <= t1)])
            for ref in lines(ax, "reference"):
                assert_ylim_holds(ax, ref.get_ydata())


# ---------------------------------------------------------------- formation
@pytest.mark.parametrize("name", ["s1_distributed", "helix4_distributed"])
def test_formation_snapshots_are_drawn_at_the_formation_scale(records, figure, name):
    r = records[name]
    offsets = np.asarray(r.config["trajectory"]["offsets"], float)
    size = np.max(np.abs(offsets - offsets.mean(axis=0)))
    fig = figure(report.fig_formation, r)
    agent_rgba = {to_rgba(s["color"]) for s in report.agent_styles(len(r.ids))}
    for ax in fig.axes:
        lo, hi = ax.get_xlim()
        assert hi - lo < 4 * size  # zoomed on the formation, not the 8 m trajectory
        assert ax.get_ylim() == (lo, hi) and ax.get_aspect() == 1.0
        for ln in ax.get_lines():  # the links: never an agent's colour
            assert to_rgba(ln.get_color()) not in agent_rgba
        assert re.search(r"\[m\]", ax.get_xlabel())
    labels = {t.get_text() for t in fig.legends[0].get_texts()}
    assert {f"agent {a}" for a in r.ids} | {"actual link", "desired link"} <= labels


# ---------------------------------------------------------------- units
def test_every_axis_has_a_unit_and_none_is_written_as_a_parenthesised_square(records, figure, tmp_path):
    for name in ("s1_distributed", "s1_centralized"):
        r = records[name]
        for fig_name, fn in report.MAKERS.items():
            if fig_name == "consensus_estimates" and name == "s1_centralized":
                continue
            fig = figure(fn, r)
            for ax in fig.axes:
                spec = ax.get_subplotspec()
                labels = [ax.get_xlabel(), ax.get_ylabel()] + ([ax.get_zlabel()] if hasattr(ax, "get_zlabel") else [])
                for lab in labels + [ax.get_title()]:
                    assert "(N)^2" not in lab and ")^2" not in lab, (fig_name, lab)
                required = [ax.get_ylabel()] if spec.is_first_col() else []
                required += [ax.get_xlabel()] if spec.is_last_row() else []
                for lab in [lab for lab in labels if lab] + required:
                    assert re.search(r"\[[^\]]+\]", lab), (fig_name, lab)
    assert report._unit("(N)^2 s") == "N^2 s" and report._unit("(N m)^2 s") == "N^2 m^2 s"
    assert report._unit("N m") == "N m"


@pytest.mark.slow
def test_the_report_writes_effort_units_as_squares(tmp_path):
    from blf_core.scenario.config import load_scenario
    from blf_core.engine import run

    run(load_scenario(CFG / "s1_centralized.yaml", ["horizon=0.5"]), tmp_path / "r", progress=False)
    made = report.make_report(tmp_path / "r")
    assert made == [f for f in report.FIGURES if f != "consensus_estimates"]
    md = (tmp_path / "r" / "report.md").read_text()
    assert "| u1 [N^2 s] | effort |" in md and "| tau_phi [N^2 m^2 s] | effort |" in md
    assert "(N)^2" not in md and "(N m)^2" not in md
