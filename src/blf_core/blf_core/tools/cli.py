"""Command-line entry points: ``blf-run`` and ``blf-check``.

Errors a user can act on (bad YAML, bad values, a start outside a barrier)
print one line ``blf-run: error: ...`` and exit with status 2; a run that
stops early exits 1 (its record is written), 3 if it stopped because its swarm was
lost (fewer agents heard from than ``timing.min_agents``); a completed run exits 0.
"""

import contextlib
import json
import math
import os
import pathlib
import signal
import sys

from blf_core.errors import ArgumentParser, EXIT_LOST, SWARM_LOST, BlfError

EXIT_OK, EXIT_STOPPED, EXIT_USAGE = 0, 1, 2


def _scenario_args(ap):
    ap.add_argument("scenario", help="scenario YAML file (see config/)")
    ap.add_argument(
        "--mode",
        choices=["centralized", "distributed", "backstepping", "finite_time"],
        help="overrides the scenario's mode (the last two: comparison methods, blf_core/control/baselines.py)",
    )
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config entry, e.g. --set gains.kb1=2.0 --set horizon=10 (repeatable)",
    )


def summary_text(m, out):
    r = m.get("rmse_position_m") or {}
    s = m.get("settling_time_s") or {}
    ss = m.get("steady_state_error_m") or {}
    lines = [
        f"{'completed' if m['completed'] else 'STOPPED'}: {m['scenario']} [{m['mode']}"
        + (f", {m['control_form']} form" if m.get("control_form") else "")
        + "], "
        f"{m['steps']} steps to t = {m['t_final']:.3f} s"
        + (
            f" in {m['wall_time_s']:.2f} s wall ({m['real_time_factor']:.1f}x real time)"
            if m.get("wall_time_s") and m.get("real_time_factor")
            else ""
        )
    ]
    if r:
        lines.append(
            f"  position RMSE (mean of agents): {r['mean']:.4f} m; steady-state error "
            f"(last {ss.get('window_s')} s): {ss.get('mean', float('nan')):.4g} m; settling time "
            f"(|e| < {s.get('tolerance_m')} m): " + (f"{s['max']:.2f} s" if s.get("max") is not None else "not settled")
        )
    mins = m.get("min_barrier_margin") or {}
    if mins:
        lines.append("  min barrier margins: " + ", ".join(f"{k} {v:.4g}" for k, v in mins.items() if v is not None))
    lines += rotor_lines(m.get("rotors"))
    lines += timing_lines(m.get("timing"))
    lines += mission_lines(m.get("mission"))
    if not m["completed"]:
        lines.append(f"  stop reason: {m['stop_reason']}")
    lines.append(f"  record: {out}")
    return "\n".join(lines)


def mission_lines(ms):
    """The summary line of a mission (commands.jsonl holds each decision)."""
    if not ms:
        return []
    w = ms["prediction_wall_s"]
    text = (
        f"  mission: {ms['commands']} commands, {ms['accepted']} accepted, {ms['refused']} refused"
        + (f", {ms['not_reached']} not reached" if ms["not_reached"] else "")
        + (f", emergency stop at t = {ms['emergency_at']:g} s" if ms["emergency_at"] is not None else "")
    )
    if w["n"]:
        text += f"; {w['n']} predictions, median {w['median'] * 1e3:.0f} ms, longest {w['max'] * 1e3:.0f} ms"
    return [text + " (commands.jsonl)"]


def rotor_lines(r):
    """The summary line of the plant's rotor saturation (none when no rotor was clipped)."""
    if not r or not r.get("clipped_steps"):
        return []
    from blf_core.record.metrics import rotor_limits

    lims = rotor_limits(r)
    return [
        f"  rotors clipped: {r['clipped_steps']} agent-steps, first at t = {r['first_clipped_t']:.3f} s; "
        f"commanded rotor thrust {r['commanded_min_N']:.3g}..{r['commanded_max_N']:.3g} N, limit "
        + ("/".join(f"{v:.3g}" for v in lims) + " N" if lims else "0 N (no upper limit)")
    ]


def timing_lines(t):
    """Summary lines of an asynchronous or real-time run's ``timing`` metrics (none for the lockstep)."""
    if not t or not isinstance(t, dict) or "agents" not in t:
        return []
    head = f"  timing: {t['mode']}, physics step {t['physics_step_s'] * 1e3:g} ms, control {t['control_rate_hz']:g} Hz"
    if t["mode"] == "realtime" and t.get("rtf_achieved") is not None:
        head += (
            f", real-time factor {t['rtf_achieved']:.2f} (asked {t['rtf_asked']:g}), {t['overruns']} overruns, "
            f"consensus QoS {t['qos']}"
        )
    c = t.get("consensus")
    if c and c.get("sent"):
        head += f", consensus {c['lost']} of {c['sent']} lost"
    out = [head]
    fmt = lambda v: "-" if v is None else f"{v:.3g}"  # noqa: E731
    for a, s in t["agents"].items():
        out.append(
            f"    agent {a}: {fmt(s['control_rate_hz'])} Hz, jitter p99 {fmt(s['jitter_ms']['p99'])} ms, "
            f"state-to-control p50/p99 {fmt(s['latency_ms']['p50'])}/{fmt(s['latency_ms']['p99'])} ms, "
            f"neighbour age p50 {fmt(s['neighbour_age_ms']['p50'])} ms, stale {100 * s['stale_fraction']:.3g} %, "
            f"fallback {fmt(s.get('fallback_s'))} s"
        )
    return out


def timing_args(ap, mode, mode_help):
    """The timing options of blf-run (*mode* async) and blf-launch (*mode* realtime): --timing
    lockstep | *mode*, and the schedule --kill / --start / --graph (timing.faults)."""
    ap.add_argument("--timing", choices=["lockstep", mode], help=mode_help)
    for kind, meta, what in (
        ("kill", "A@T", "agent A's process ends at T s (its neighbours find it gone after timing.leave_after)"),
        ("start", "A@T", "agent A starts at T s and joins the running swarm (after a kill: a restart)"),
        (
            "graph",
            "FILE@T",
            "at T s the running swarm is asked to take the topology of FILE (a topology YAML as "
            "topology: takes); refused, and recorded so, if it is not connected over the "
            "members; taken timing.switch_after later",
        ),
    ):
        ap.add_argument(
            f"--{kind}", action="append", default=[], metavar=meta, help=f"{what}; repeatable; asynchronous timing only"
        )


def timing_sets(args):
    """The --set entries of timing_args' options (none of those not given); a --graph FILE
    relative to the working directory is made absolute."""
    entries = [f"{kind} {v}" for kind in ("kill", "start") for v in getattr(args, kind)]
    for v in args.graph:
        f, at, t = v.rpartition("@")
        entries.append(f"graph {os.path.abspath(f) if at and f.strip() else f}{at}{t}")
    return ([f"timing.mode={args.timing}"] if args.timing else []) + (
        [f"timing.faults={json.dumps(entries)}"] if entries else []
    )


def horizon_set(text):
    """The ``--set horizon=S`` entry of a ``--horizon S`` option (blf-robustness, blf-tune); BlfError
    naming a value that is not a positive number of seconds."""
    try:
        h = float(text)
    except ValueError:
        raise BlfError(f"--horizon: {text!r} is not a number of seconds") from None
    if not (math.isfinite(h) and h > 0):
        raise BlfError(f"--horizon: {text} s must be > 0")
    return f"horizon={h!r}"


@contextlib.contextmanager
def sigterm_as_interrupt():
    """SIGTERM stops a run as Ctrl-C does: the record so far is written, exit 1."""

    def on_term(_sig, _frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, on_term)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def run_main(argv=None):
    ap = ArgumentParser(
        prog="blf-run",
        description="Run a scenario offline (one process) and write "
        "its run record (config.yaml, timeseries.csv, metrics.json).",
    )
    _scenario_args(ap)
    ap.add_argument("--out", required=True, help="output directory of the run record: new or empty (else --force)")
    ap.add_argument(
        "--force",
        action="store_true",
        help="run anyway: even if the t = 0 barrier check fails, and into a non-empty --out (the run "
        "record there is replaced; other files stay)",
    )
    ap.add_argument("--progress", dest="progress", action="store_true", default=None, help="always show progress")
    ap.add_argument("--no-progress", dest="progress", action="store_false", help="never show progress")
    ap.add_argument("--no-report", action="store_true", help="skip figures and report.md (blf-report does them)")
    ap.add_argument(
        "--mission",
        metavar="FILE",
        help="fly the commands of a mission file (YAML: commands with their times; "
        "blf_core/scenario/mission.py), each admitted by a prediction; lockstep only",
    )
    timing_args(
        ap,
        "async",
        "lockstep (default): every agent waits for its neighbours' messages of the step; async: "
        "every agent on its own clock over links that delay and drop (the scenario's timing: section, e.g. "
        "--set timing.delay=uniform:0,0.05 --set timing.loss=bernoulli:0.1; "
        "blf_core/scenario/timing.py lists the keys)",
    )
    args = ap.parse_args(argv)
    from blf_core.scenario.config import load_scenario
    from blf_core.scenario.timing import refuse_ignored
    from blf_core.scenario.mission import load_mission
    from blf_core.engine import run
    from blf_core.record.store import RECORD_NAMES, claim_dir

    try:
        sets = list(args.set) + timing_sets(args)
        scn = load_scenario(args.scenario, sets, args.mode)
        refuse_ignored(args.set, scn.timing)
        mission = load_mission(args.mission, scn) if args.mission is not None else None
        out, _ = claim_dir(
            args.out,
            force=args.force,
            outputs=RECORD_NAMES,
            hint="--force replaces the run record there",
            create=False,  # the engine makes it after the t = 0 check
        )
        with sigterm_as_interrupt():
            m = run(scn, out, progress=args.progress, force=args.force, mission=mission)
    except BlfError as exc:
        print(f"blf-run: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if not args.no_report and not m.get("record_error"):  # a full disk takes no figures either
        report_or_warn(out)
    print(summary_text(m, out))
    if m["completed"]:
        return EXIT_OK
    return EXIT_LOST if (m.get("stop_reason") or "").startswith(SWARM_LOST) else EXIT_STOPPED


def report_or_warn(run_dir):
    """Figures and report.md for a finished run; a failure here never loses the record."""
    from blf_core.tools.report import make_report

    try:
        figs = make_report(run_dir)
        print(f"report: {pathlib.Path(run_dir) / 'report.md'} ({len(figs)} figures in figures/)", file=sys.stderr)
    except Exception as exc:  # noqa: BLE001 - the record is already written; say why the report is missing
        print(
            f"warning: no report for {run_dir}: {type(exc).__name__}: {exc} (the run record is complete; "
            f"retry with blf-report)",
            file=sys.stderr,
        )


def check_main(argv=None):
    ap = ArgumentParser(
        prog="blf-check",
        description="Check every barrier condition of a scenario "
        "at t = 0 (Theorems 1-2, Section V, distributed estimates).",
    )
    _scenario_args(ap)
    ap.add_argument("--json", action="store_true", help="print the conditions as JSON")
    args = ap.parse_args(argv)
    from blf_core.control import checker
    from blf_core.scenario.config import load_scenario

    from blf_core.control.sampled import sampled_note

    try:
        scn = load_scenario(args.scenario, args.set, args.mode)
        conds = checker.check(scn)
        note = None if args.json else sampled_note(scn)
    except BlfError as exc:
        print(f"blf-check: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    ok = all(c.ok for c in conds)
    if args.json:
        from blf_core.record.metrics import json_clean

        print(json.dumps(json_clean([c.__dict__ | {"margin": c.margin, "ok": c.ok} for c in conds]), indent=1))
    else:
        form = "" if scn.control.form == "paper" else f", {scn.control.form} form"
        print(f"{scn.name} [{scn.mode}{form}], N = {scn.n}, t = 0")
        print(checker.format_table(conds))
        print(
            "verdict: "
            + ("feasible: every barrier holds at t = 0" if ok else "INFEASIBLE: " + checker.first_failure(conds))
        )
        if note:
            print("note: " + note)
    return EXIT_OK if ok else EXIT_STOPPED
