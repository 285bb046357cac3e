"""``blf-robustness SCENARIO --out DIR``: the controller's robustness map under communication faults.

Runs a distributed scenario on the offline asynchronous engine
(:func:`blf_core.engine.asynchronous.run`) over a grid of consensus-link faults: one-way
delay of every consensus link (``timing.delay=fixed:D``, ms on the command line)
x Bernoulli loss (``timing.loss=bernoulli:P``, % on the command line) x seeds
(``timing.seed`` 0..S-1: clock phases and losses). The ``--set`` overrides apply
first, then ``timing.mode=async`` and the grid point's delay, loss and seed. Every
run is deterministic for its seed, and the rows are ordered by (delay, loss,
seed), so the results do not depend on ``--workers``.

A run *held every barrier* when it reached the horizon: the engine checks the true
margins a_b1, a_e1, a_b3, a_e3 at every record step and each agent its a_b5 and
its distributed estimates at every control, and stops at the first one <= 0 (a
crossing). A run can also stop on a numerical fault (thrust <= 0, singular
attitude): that is no crossing, but it did not hold either.

Output files in DIR:

=======================  ===================================================================
``runs.csv``             one row per run: grid point, seed, completed, how it stopped
                         (``completed``, ``barrier``, ``fault``), the barrier crossed (margin
                         a_b1/a_e1/a_b3/a_e3/a_b5, ``true`` or ``estimate``, who, time,
                         value), position RMSE, settling time, steady-state error, the
                         minimum of every margin (true and estimated; for the margin
                         crossed, the value at the crossing), consensus messages sent/lost
``table.csv``            one row per grid point (delay_ms, loss_pct): runs, completed,
                         crossed (count), faults, the barriers crossed, RMSE mean/max and
                         settling time max over the completed runs (NaN: none completed,
                         or one did not settle), steady-state error mean, the minimum true
                         margins over the seeds, messages sent/lost
``summary.json``         the settings, the table, and per loss the largest delay at which
                         every run of every smaller-or-equal delay held every barrier
``README.md``            the grid as a markdown table, and the largest delays
``figures/*.png``        heat maps (delay x loss, values in the cells): ``rmse.png``,
                         ``settling.png``, ``min_ab5.png``, ``min_ae3.png``,
                         ``crossed_fraction.png``
``runs/<name>/``         with ``--keep-runs`` only: each run's record (blf-report reads it)
=======================  ===================================================================

``journal.jsonl``        the settings and every finished run, as it finished: ``--resume``
                         runs only the others (:mod:`blf_core.studies.harness`)

The runs go on a Dask local cluster of ``--workers`` processes (1: in this process) or
on an existing one (``--scheduler``); a non-empty ``--out`` needs ``--resume`` (the same
settings; delays, losses and seeds may be added) or ``--force``.

Exit codes: 0 the study ran (crossings are results); 1 interrupted (Ctrl-C or
SIGTERM: the files hold the runs that finished), or a run's task raised; 2 bad
input (scenario, grid values, a non-empty ``--out`` without ``--resume`` or
``--force``, a resumed study with other settings).
"""

import csv
import io
import json
import math
import pathlib
import shutil
import sys
import tempfile

from blf_core.errors import ArgumentParser, BlfError
from blf_core.record.metrics import json_clean, parse_stop
from blf_core.studies import harness as hs
from blf_core.studies.harness import EXIT_INTERRUPTED, EXIT_OK

OUTPUTS = ("runs.csv", "table.csv", "summary.json", "README.md", "figures", "runs", hs.JOURNAL)
"""What blf-robustness writes in --out (what --force removes first)."""
DEFAULT_DELAYS_MS = "0,10,20,50,100,200"
DEFAULT_LOSSES_PCT = "0,10,30,50"
MARGINS = ("ab1", "ae1", "ab3", "ae3", "ab5")
"""The true margins of the table, as metrics.json names them."""
ESTIMATES = ("ab1_est", "ae1_est", "ab3_est", "ae3_est")


RUN_COLS = (
    [
        "name",
        "delay_ms",
        "loss_pct",
        "seed",
        "completed",
        "stop",
        "barrier",
        "barrier_kind",
        "barrier_who",
        "crossed_t_s",
        "crossed_value",
        "t_final_s",
        "rmse_m",
        "settling_s",
        "steady_state_m",
    ]
    + [f"min_{k}" for k in MARGINS + ESTIMATES]
    + ["sent", "lost", "stop_reason"]
)
TABLE_COLS = (
    [
        "delay_ms",
        "loss_pct",
        "runs",
        "completed",
        "crossed",
        "faults",
        "barriers",
        "first_crossing_t_s",
        "rmse_mean_m",
        "rmse_max_m",
        "settling_max_s",
        "steady_state_mean_m",
    ]
    + [f"min_{k}" for k in MARGINS]
    + ["sent", "lost"]
)


# ------------------------------------------------------------------ input
def parse_values(text, option, lo, hi, unit):
    """The sorted numbers of a comma-separated list *text* of option *option*.

    Parameters
    ----------
    text : str
        e.g. ``"0,10,50"``.
    option : str
        The option's name, for the error message.
    lo, hi : float
        Allowed range (inclusive); *hi* may be ``math.inf``.
    unit : str
        Unit of the values (``ms``, ``%``), for the error message.

    Returns
    -------
    list of float, ascending.

    Raises
    ------
    BlfError
        Naming the value at fault: not a number, out of range, repeated, or an empty list.
    """
    out = []
    for part in str(text).split(","):
        p = part.strip()
        try:
            v = float(p)
        except ValueError:
            raise BlfError(
                f"{option}: {p!r} is not a number (give a comma-separated list in {unit}, e.g. {option} 0,10,50)"
            ) from None
        if not math.isfinite(v):
            raise BlfError(f"{option}: {p!r} is not a finite number")
        if not lo <= v <= hi:
            rng = f">= {lo:g} {unit}" if hi == math.inf else f"in {lo:g}..{hi:g} {unit}"
            raise BlfError(f"{option}: {p} {unit} is out of range (each value must be {rng})")
        if v in out:
            raise BlfError(f"{option}: {p} {unit} is given twice")
        out.append(v)
    return sorted(out)


def run_name(delay_ms, loss_pct, seed):
    """Directory name of one run: ``d50ms-l30pct-s2``."""
    return f"d{delay_ms:g}ms-l{loss_pct:g}pct-s{seed}"


def grid_sets(delay_ms, loss_pct, seed):
    """The ``--set`` overrides of one grid point (after the user's)."""
    loss = "none" if loss_pct == 0 else f"bernoulli:{loss_pct / 100.0!r}"
    return [
        "timing.mode=async",
        f"timing.delay=fixed:{delay_ms / 1000.0!r}",
        f"timing.loss={loss}",
        f"timing.seed={seed}",
    ]


# ------------------------------------------------------------------ one run
def _num(v):
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and v is not None else math.nan


def run_one(job):
    """Run one grid point and seed; returns its ``runs.csv`` row (dict).

    Parameters
    ----------
    job : dict
        ``scenario`` (path), ``sets`` (list of str), ``delay_ms``, ``loss_pct``, ``seed``,
        ``force`` (bool), ``dir`` (the run record's directory), ``keep`` (keep the record).
    """
    from blf_core.engine.asynchronous import run
    from blf_core.scenario.config import load_scenario

    scn = load_scenario(job["scenario"], list(job["sets"]) + grid_sets(job["delay_ms"], job["loss_pct"], job["seed"]))
    d = pathlib.Path(job["dir"])
    try:
        m = run(scn, d, progress=False, force=job["force"], log=lambda _line: None)
    finally:
        if not job["keep"]:
            shutil.rmtree(d, ignore_errors=True)
    st = parse_stop(m.get("stop_reason"))
    mins = dict(m.get("min_barrier_margin") or {})
    row = {
        "name": run_name(job["delay_ms"], job["loss_pct"], job["seed"]),
        "delay_ms": job["delay_ms"],
        "loss_pct": job["loss_pct"],
        "seed": job["seed"],
        "completed": bool(m["completed"]),
        "stop": st["stop"],
        "barrier": st.get("barrier", ""),
        "barrier_kind": st.get("barrier_kind", ""),
        "barrier_who": st.get("barrier_who", ""),
        "crossed_t_s": st.get("crossed_t_s", math.nan),
        "crossed_value": st.get("crossed_value", math.nan),
        "t_final_s": _num(m.get("t_final")),
        "rmse_m": _num((m.get("rmse_position_m") or {}).get("mean")),
        "settling_s": _num((m.get("settling_time_s") or {}).get("max")),
        "steady_state_m": _num((m.get("steady_state_error_m") or {}).get("mean")),
    }
    for k in MARGINS + ESTIMATES:
        row[f"min_{k}"] = _num(mins.get(k))
    c = (m.get("timing") or {}).get("consensus") or {}
    row["sent"], row["lost"] = int(c.get("sent", 0)), int(c.get("lost", 0))
    row["stop_reason"] = m.get("stop_reason") or ""
    return row


# ------------------------------------------------------------------ aggregation
def _nanmin(values):
    v = [x for x in values if math.isfinite(x)]
    return min(v) if v else math.nan


def aggregate(rows, delays, losses):
    """The ``table.csv`` rows: one per grid point (delay, loss), in grid order (module docstring).

    RMSE, settling time and steady-state error are over the completed runs (a stopped
    run's are over a shorter time); the margins' minima are over every run.
    """
    table = []
    for d in delays:
        for p in losses:
            rs = [r for r in rows if r["delay_ms"] == d and r["loss_pct"] == p]
            ok = [r for r in rs if r["completed"]]
            crossed = [r for r in rs if r["stop"] == "barrier"]
            kinds = {}
            for r in crossed:
                k = r["barrier"] + (" est" if r["barrier_kind"] == "estimate" else "")
                kinds[k] = kinds.get(k, 0) + 1
            rm = [r["rmse_m"] for r in ok]
            st = [r["settling_s"] for r in ok]
            row = {
                "delay_ms": d,
                "loss_pct": p,
                "runs": len(rs),
                "completed": len(ok),
                "crossed": len(crossed),
                "faults": sum(1 for r in rs if r["stop"] == "fault"),
                "barriers": " ".join(f"{k}:{n}" for k, n in sorted(kinds.items())),
                "first_crossing_t_s": _nanmin([r["crossed_t_s"] for r in crossed]),
                "rmse_mean_m": sum(rm) / len(rm) if rm else math.nan,
                "rmse_max_m": max(rm) if rm else math.nan,
                "settling_max_s": max(st) if st and all(math.isfinite(s) for s in st) else math.nan,
                "steady_state_mean_m": sum(r["steady_state_m"] for r in ok) / len(ok) if ok else math.nan,
            }
            for k in MARGINS:
                row[f"min_{k}"] = _nanmin([r[f"min_{k}"] for r in rs])
            row["sent"], row["lost"] = sum(r["sent"] for r in rs), sum(r["lost"] for r in rs)
            table.append(row)
    return table


def largest_delays(table, delays, losses, seeds):
    """Per loss, the largest delay at which every run of every smaller-or-equal delay completed.

    Returns
    -------
    list of dict
        ``loss_pct``, ``largest_delay_ms`` (None: not even the smallest delay held),
        ``first_failing_delay_ms`` (None: every tested delay held, or the scan stopped at
        a grid point with missing runs), ``every_tested_delay_held`` (bool).
    """
    out = []
    for p in losses:
        best, failing = None, None
        for d in delays:
            t = next(r for r in table if r["delay_ms"] == d and r["loss_pct"] == p)
            if t["runs"] < seeds:  # interrupted: no verdict from here on
                break
            if t["completed"] < t["runs"]:
                failing = d
                break
            best = d
        out.append(
            {
                "loss_pct": p,
                "largest_delay_ms": best,
                "first_failing_delay_ms": failing,
                "every_tested_delay_held": best == delays[-1],
            }
        )
    return out


# ------------------------------------------------------------------ output
def _cell(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else "nan"
    return str(v)


def write_csv(path, cols, rows):
    """*rows* (dicts) as CSV with header *cols*; floats in full precision (repr), NaN as ``nan``."""
    f = io.StringIO()
    w = csv.writer(f, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_cell(r[c]) for c in cols])
    hs.write_text(path, f.getvalue())


def _f(v, fmt=".3g", none="-"):
    return format(v, fmt) if isinstance(v, float) and math.isfinite(v) else none


def text_table(table):
    """The grid as a compact fixed-width text table (one line per grid point)."""
    head = (
        f"{'delay':>7} {'loss':>5} {'held':>6} {'crossed':>8} {'barriers':<22} {'RMSE':>7} {'settle':>7} "
        f"{'min ab5':>9} {'min ae3':>9} {'lost/sent':>11}"
    )
    lines = [head, f"{'ms':>7} {'%':>5} {'':>6} {'':>8} {'':<22} {'m':>7} {'s':>7}", "-" * len(head)]
    for r in table:
        lines.append(
            f"{r['delay_ms']:>7g} {r['loss_pct']:>5g} {r['completed']:>2}/{r['runs']:<3} {r['crossed']:>8} "
            f"{(r['barriers'] or '-'):<22} {_f(r['rmse_mean_m']):>7} {_f(r['settling_max_s'], '.2f'):>7} "
            f"{_f(r['min_ab5'], '.3g'):>9} {_f(r['min_ae3'], '.3g'):>9} {r['lost']:>5}/{r['sent']:<5}"
        )
    return "\n".join(lines)


def markdown(table, largest, settings, interrupted):
    """README.md of the study: what ran, the grid as a markdown table, the largest delays."""
    lines = [
        f"# Robustness of {settings['scenario_name']} under consensus delay and loss",
        "",
        f"Scenario `{settings['scenario']}`, overrides `{' '.join(settings['sets']) or 'none'}`, "
        f"{settings['seeds']} seed(s) per grid point, offline asynchronous engine "
        f"(`blf_core.protocol.asynchronous`). Held: runs that reached the horizon with every barrier "
        "positive. RMSE and settling time over the completed runs; minimum margins over every run "
        "(a crossed margin counts with its value at the crossing).",
    ]
    if interrupted:
        lines += ["", "**Interrupted**: the table holds only the runs that finished."]
    lines += [
        "",
        "| delay [ms] | loss [%] | held | crossed | barriers | RMSE mean [m] | RMSE max [m] | "
        "settling max [s] | min a_b5 | min a_e3 | lost / sent |",
        "|" + "---|" * 11,
    ]
    for r in table:
        lines.append(
            f"| {r['delay_ms']:g} | {r['loss_pct']:g} | {r['completed']}/{r['runs']} | {r['crossed']} | "
            f"{r['barriers'] or '-'} | {_f(r['rmse_mean_m'], '.4g')} | {_f(r['rmse_max_m'], '.4g')} | "
            f"{_f(r['settling_max_s'], '.2f', 'not settled')} | {_f(r['min_ab5'], '.4g')} | "
            f"{_f(r['min_ae3'], '.4g')} | {r['lost']} / {r['sent']} |"
        )
    lines += ["", "Largest delay at which every barrier held (every run of every smaller-or-equal delay):", ""]
    for x in largest:
        lines.append(f"- loss {x['loss_pct']:g} %: {_largest_text(x)}")
    lines += [
        "",
        "Files: `runs.csv` (one row per run), `table.csv` (one row per grid point), `summary.json`, "
        "`figures/` (heat maps).",
        "",
    ]
    lines += [f"![{n}](figures/{n}.png)" for n, *_ in HEATMAPS]
    return "\n".join(lines) + "\n"


def _largest_text(x):
    if x["largest_delay_ms"] is None:
        return (
            "none (crossed at the smallest delay)"
            if x["first_failing_delay_ms"] is not None
            else "no verdict (runs missing)"
        )
    s = f"{x['largest_delay_ms']:g} ms"
    if x["every_tested_delay_held"]:
        return s + " (every tested delay held)"
    if x["first_failing_delay_ms"] is not None:
        return s + f" (failed at {x['first_failing_delay_ms']:g} ms)"
    return s + " (runs missing beyond)"


HEATMAPS = (
    ("rmse", "rmse_mean_m", "position RMSE, mean of completed runs [m]", ".3g", "RdYlGn_r"),
    ("settling", "settling_max_s", "settling time, max of completed runs [s]", ".1f", "RdYlGn_r"),
    ("min_ab5", "min_ab5", "minimum a_b5 margin over the runs [rad^2]", ".3g", "RdYlGn"),
    ("min_ae3", "min_ae3", "minimum a_e3 margin over the runs [m^2]", ".3g", "RdYlGn"),
    ("crossed_fraction", None, "fraction of runs that crossed a barrier", ".2f", "RdYlGn_r"),
)
"""(file stem, table column (None: crossed / runs), title, cell format, colour map) of each heat map."""


def heatmaps(table, delays, losses, fig_dir, title):
    """Write the heat maps of :data:`HEATMAPS` into *fig_dir*; returns their paths.

    Delay on the x axis, loss on the y axis (one cell per grid point, equal widths),
    the value in each cell (``none held``: no run of the point completed; ``not settled``: a
    completed run did not settle; ``no runs``: interrupted before any run of the point).
    """
    import numpy as np
    from blf_core.tools.report import pyplot

    plt = pyplot()
    fig_dir.mkdir(parents=True, exist_ok=True)
    at = {(r["delay_ms"], r["loss_pct"]): r for r in table}
    paths = []
    for stem, col, label, fmt, cmap in HEATMAPS:
        Z = np.full((len(losses), len(delays)), np.nan)
        for i, p in enumerate(losses):
            for j, d in enumerate(delays):
                r = at[(d, p)]
                if col is None:
                    Z[i, j] = r["crossed"] / r["runs"] if r["runs"] else np.nan
                else:
                    Z[i, j] = r[col]
        fig, ax = plt.subplots(figsize=(1.1 * len(delays) + 2.6, 0.75 * len(losses) + 1.9))
        cm = plt.get_cmap(cmap).with_extremes(bad="0.85")
        finite = Z[np.isfinite(Z)]
        kw = {"vmin": 0.0, "vmax": 1.0} if col is None else {}
        if col is not None and finite.size and finite.min() == finite.max():
            kw = {
                "vmin": finite.min() - 0.5 * abs(finite.min() or 1.0),
                "vmax": finite.max() + 0.5 * abs(finite.max() or 1.0),
            }
        im = ax.imshow(np.ma.masked_invalid(Z), origin="lower", aspect="auto", cmap=cm, **kw)
        for i in range(len(losses)):
            for j in range(len(delays)):
                v, r = Z[i, j], at[(delays[j], losses[i])]
                if not r["runs"]:
                    txt = "no runs"
                elif col is None:
                    txt = f"{r['crossed']}/{r['runs']}"
                elif np.isfinite(v):
                    txt = format(v, fmt)
                elif col in ("rmse_mean_m", "settling_max_s") and not r["completed"]:
                    txt = "none held"
                else:
                    txt = "not settled" if col == "settling_max_s" else "n/a"
                ax.text(
                    j,
                    i,
                    txt,
                    ha="center",
                    va="center",
                    fontsize=8,
                    bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.7},
                )
        ax.set_xticks(range(len(delays)), [f"{d:g}" for d in delays])
        ax.set_yticks(range(len(losses)), [f"{p:g}" for p in losses])
        ax.set_xlabel("one-way consensus delay [ms]")
        ax.set_ylabel("consensus loss (Bernoulli) [%]")
        ax.set_title(f"{title}: {label}", fontsize=9)
        if finite.size:
            fig.colorbar(im, ax=ax, shrink=0.9)
        fig.tight_layout()
        path = fig_dir / f"{stem}.png"
        hs.save_figure(fig, path)
        paths.append(path)
    return paths


def write_outputs(out, rows, delays, losses, seeds, settings, interrupted, wall, workers):
    """Write runs.csv, table.csv, summary.json, README.md and the heat maps into *out*; returns
    (table, largest delays)."""
    key = lambda r: (r["delay_ms"], r["loss_pct"], r["seed"])  # noqa: E731
    rows = sorted(rows, key=key)
    table = aggregate(rows, delays, losses)
    largest = largest_delays(table, delays, losses, seeds)
    write_csv(out / "runs.csv", RUN_COLS, rows)
    write_csv(out / "table.csv", TABLE_COLS, table)
    summary = {
        "settings": settings,
        "interrupted": interrupted,
        "runs_finished": len(rows),
        "runs_planned": len(delays) * len(losses) * seeds,
        "criterion": "a grid point held when every run of it reached the horizon (no barrier crossed, "
        "no numerical fault)",
        "largest_delay_all_barriers_held": largest,
        "table": table,
        "execution": {"workers": workers, "wall_time_s": wall},
    }
    hs.write_text(out / "summary.json", json.dumps(json_clean(summary), indent=1) + "\n")
    hs.write_text(out / "README.md", markdown(table, largest, settings, interrupted))
    heatmaps(table, delays, losses, out / "figures", settings["scenario_name"])
    return table, largest


# ------------------------------------------------------------------ the study
def _parser():
    ap = ArgumentParser(
        prog="blf-robustness",
        description="Map the distributed controller's robustness under communication faults: run a scenario on "
        "the offline asynchronous engine over a grid of one-way consensus delay x Bernoulli loss x "
        "seeds, and write runs.csv, table.csv, summary.json, README.md and heat maps (figures/) "
        "into the output directory.",
        epilog="Exit codes: 0 the study ran (barrier crossings are results); 1 interrupted (the files hold the "
        "runs that finished); 2 bad input.",
    )
    ap.add_argument("scenario", help="scenario YAML file of mode distributed (see config/)")
    ap.add_argument(
        "--delays",
        default=DEFAULT_DELAYS_MS,
        metavar="MS,...",
        help=f"one-way delays of every consensus link, ms, comma-separated (default {DEFAULT_DELAYS_MS})",
    )
    ap.add_argument(
        "--losses",
        default=DEFAULT_LOSSES_PCT,
        metavar="PCT,...",
        help=f"Bernoulli loss of every consensus link, %%, comma-separated, in 0..100 (default {DEFAULT_LOSSES_PCT})",
    )
    ap.add_argument(
        "--seeds", default="3", metavar="N", help="runs per grid point, with timing.seed 0..N-1 (default 3)"
    )
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config entry, e.g. --set gains.kb5=0.45 (repeatable; applied before the "
        "grid's timing.mode, timing.delay, timing.loss and timing.seed)",
    )
    ap.add_argument("--horizon", metavar="S", help="simulated seconds per run (shortcut for --set horizon=S)")
    ap.add_argument(
        "--keep-runs",
        action="store_true",
        help="keep each run's record under DIR/runs/<name> (else only the metrics are kept)",
    )
    ap.add_argument(
        "--force",
        action="store_true",
        help="run anyway: even if the t = 0 barrier check fails, and into a non-empty --out (this tool's "
        "earlier outputs there are removed first)",
    )
    hs.add_options(
        ap,
        workers_default=None,
        workers_help="Dask worker processes on this machine (default: the number of CPUs; 1 runs in this process)",
        resume_help="go on with the study in a non-empty --out: the runs its journal.jsonl holds are kept, the "
        "others run (the same settings; --delays, --losses and --seeds may grow)",
        force=False,
    )
    return ap


def _validate(args):
    """Parse the grid and the options, load the scenario at every grid point and check its
    t = 0 barriers (refused unless ``--force``), claim ``--out`` (:func:`harness.claim_out`);
    BlfError for bad input.

    Returns (delays, losses, seeds, workers, sets, the --set keys the grid overrides,
    scenario, the t = 0 failure or None, out, whether it holds a study to resume).
    """
    from blf_core.control import checker
    from blf_core.scenario.config import load_scenario

    from blf_core.model.links import MAX_DELAY

    delays = parse_values(args.delays, "--delays", 0.0, MAX_DELAY * 1000.0, "ms")
    losses = parse_values(args.losses, "--losses", 0.0, 100.0, "%")
    seeds = hs.parse_int(args.seeds, "--seeds", 1, hs.MAX_JOBS)
    if len(delays) * len(losses) * seeds > hs.MAX_JOBS:
        raise BlfError(
            f"--delays x --losses x --seeds: {len(delays)} x {len(losses)} x {seeds} = "
            f"{len(delays) * len(losses) * seeds} runs, more than the {hs.MAX_JOBS} a study holds"
        )
    workers = hs.workers_of(args, default_all=True)
    sets = list(args.set)
    if args.horizon is not None:
        from blf_core.tools.cli import horizon_set

        sets.append(horizon_set(args.horizon))
    overridden = sorted(
        {s.split("=", 1)[0].strip() for s in sets} & {"timing.mode", "timing.delay", "timing.loss", "timing.seed"}
    )
    # validates the scenario and every grid value; the async mode needs a distributed scenario
    scn = None
    for d in delays:
        for p in losses:
            scn = load_scenario(args.scenario, sets + grid_sets(d, p, seeds - 1))
    fail = checker.first_failure(checker.check(scn))
    if fail and not args.force:
        raise BlfError(f"refusing to run: {fail} (blf-check shows every barrier; --force runs anyway)")
    out, resume = hs.claim_out(args.out, resume=args.resume, force=args.force, outputs=OUTPUTS, holds="runs")
    return delays, losses, seeds, workers, sets, overridden, scn, fail, out, resume


def _jobs(args, points, sets, base):
    """One job (run_one's argument) per grid point (delay_ms, loss_pct, seed) of *points*, its
    record under *base*."""
    return [
        {
            "scenario": str(args.scenario),
            "sets": sets,
            "delay_ms": d,
            "loss_pct": p,
            "seed": s,
            "force": bool(args.force),
            "dir": str(base / run_name(d, p, s)),
            "keep": bool(args.keep_runs),
        }
        for d, p, s in points
    ]


def _settings(args, scn, sets, delays, losses, seeds):
    """The study's settings, as summary.json and README.md state them."""
    return {
        "scenario": str(args.scenario),
        "scenario_name": scn.name,
        "sets": sets,
        "horizon_s": scn.horizon,
        "dt_s": scn.dt,
        "delays_ms": delays,
        "losses_pct": losses,
        "seeds": seeds,
        "timing": {k: v for k, v in scn.timing.as_dict().items() if k not in ("delay", "loss", "seed")},
        "force": bool(args.force),
        "keep_runs": bool(args.keep_runs),
    }


def _run_grid(args, jobs, workers, journal, bar):
    """Run *jobs* (:func:`harness.run_jobs`), each result kept in *journal* as it finishes.

    Returns harness.Ran; BlfError for a grid point the validation let through."""

    def on_result(job, row):
        hs.stopped_by_interrupt(row["stop_reason"])
        journal.add(row["name"], row)
        bar.update(1)

    return hs.run_jobs(run_one, jobs, workers=workers, scheduler=args.scheduler, on_result=on_result)


def _report(prog, out, table, largest, rows, n_runs, resumed, ran, workers, keep_runs):
    """Print the table, the largest delays, the run count and the files written."""
    print(text_table(table))
    print("largest delay at which every barrier held:")
    for x in largest:
        print(f"  loss {x['loss_pct']:>3g} %: {_largest_text(x)}")
    if ran.interrupted:
        print(f"{prog}: interrupted: {len(rows)} of {n_runs} runs finished; written what finished", file=sys.stderr)
    were = f", {resumed} of them from the journal" if resumed else ""
    print(
        f"{len(rows)} runs{were}; {len(rows) - resumed} in {ran.wall_s:.1f} s "
        f"({workers} worker{'s' if workers > 1 else ''})"
    )
    for name in ("runs.csv", "table.csv", "summary.json", "README.md", "figures"):
        print(f"  {out / name}")
    if keep_runs:
        print(f"  {out / 'runs'}")


def main(argv=None):
    """``blf-robustness``: parse, validate, run the grid, write the outputs; returns the exit code."""
    args = _parser().parse_args(argv)
    prog = "blf-robustness"
    try:
        delays, losses, seeds, workers, sets, overridden, scn, fail, out, resume = _validate(args)
        settings = _settings(args, scn, sets, delays, losses, seeds)
        same = dict(settings, scenario=str(pathlib.Path(args.scenario).resolve()))
        journal = hs.Journal(out, same, resume, growable=("delays_ms", "losses_pct", "seeds"))
    except BlfError as exc:
        return hs.fail(prog, exc)
    if overridden:
        print(f"{prog}: warning: --set {', '.join(overridden)} is overridden by the grid", file=sys.stderr)
    if fail:
        print(f"{prog}: warning: {fail}; running anyway (--force)", file=sys.stderr)
    points = [(d, p, s) for d in delays for p in losses for s in range(seeds)]
    names = {run_name(*pt) for pt in points}
    todo = [pt for pt in points if run_name(*pt) not in journal.done]
    if journal.resumed:
        print(
            f"{prog}: resuming: {len(points) - len(todo)} of {len(points)} runs are in {journal.path}", file=sys.stderr
        )
    workers = max(1, min(workers, len(todo)))
    base = out / "runs" if args.keep_runs else pathlib.Path(tempfile.mkdtemp(prefix="blf-robustness-"))
    jobs = _jobs(args, todo, sets, base)
    bar = hs.progress(len(points), "run", f"{scn.name} robustness", args.no_progress, initial=len(points) - len(todo))
    try:
        ran = _run_grid(args, jobs, workers, journal, bar)
    except BlfError as exc:  # a grid point the validation above let through
        return hs.fail(prog, exc)
    finally:
        bar.close()
        if not args.keep_runs:
            shutil.rmtree(base, ignore_errors=True)
    rows = [r for k, r in journal.done.items() if k in names]
    table, largest = write_outputs(out, rows, delays, losses, seeds, settings, ran.interrupted, ran.wall_s, workers)
    _report(prog, out, table, largest, rows, len(points), len(points) - len(todo), ran, workers, args.keep_runs)
    for job, exc in ran.errors[:3]:
        print(
            f"{prog}: error: run {run_name(job['delay_ms'], job['loss_pct'], job['seed'])}: "
            f"{type(exc).__name__}: {exc}",
            file=sys.stderr,
        )
    return EXIT_INTERRUPTED if ran.interrupted or ran.errors else EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
