"""``blf-sweep SCENARIO --out DIR``: Monte Carlo of the offline engine on Dask.

Every sample k is drawn from its own random stream (``numpy.random.SeedSequence([seed,
k])``) in this process, before anything runs, so the samples and their results do not
depend on how many workers run them or in which order they finish:

- N uniform in ``--agents LO:HI`` (default: the scenario's N);
- a random connected graph on agents 1..N, unit weights: a random spanning tree (agent
  k + 1 joined to a uniformly drawn earlier agent) plus every other pair with probability
  ``--edge-prob`` (default 0.2); the scenario's own graph when N is the scenario's and
  ``--edge-prob`` is not given;
- the formation: the scenario's offsets for its own N, else a vertical line 0.5 m apart;
  the scenario's path, yaw, gains, parameters, dt and timing;
- the initial errors inside the barrier sets: a direction of (E1, E3) drawn from the
  standard normal distribution, scaled so that the tightest of the position conditions
  at t = 0 (blf-check: ||E1||^2 < kb1^2, E1^T L E1 < ke1^2, ||E3||^2 < kb3^2,
  E3^T (L x I2) E3 < ke3^2 and, distributed, the per-agent ones; all quadratic in the
  errors) uses the fraction u of its bound, u uniform in ``--fill LO:HI`` (default
  0.1:0.9); the velocities the desired ones at t = 0 (X2, X4), the attitude its desired
  value x5d(0) (blf-check's step-0 control), the rates x6 the scenario's first row;
- the gains: the scenario's, or one of the ``--gains FILE`` scenarios' gains (repeatable),
  drawn uniformly.

A sample whose t = 0 conditions fail anyway (e.g. a desired tilt clipped at max_tilt) is
counted ``infeasible`` and not run. A sample succeeds when its run
completes with every barrier margin (true and estimated) above 0 over the run.

Writes into DIR: ``samples.csv`` (one row per sample, in sample order: N, edges, u, gain
set, dt lambda_max(L), outcome, settling time, steady-state error, RMSE, smallest margin as
a fraction of its barrier, largest rotor thrust, what stopped it), ``summary.json`` (success
rate over all samples, per N and per class of dt lambda_max(L)) and ``sweep.png`` (success
rate against N and against dt lambda_max(L), the settling-time and margin distributions).

``journal.jsonl`` keeps the settings and every finished sample as it finishes;
``--resume`` runs only the others (``--samples`` may grow: the first samples of a seed
are always the same), ``--force`` starts afresh (:mod:`blf_core.studies.harness`).

Runs on a Dask local cluster of ``--workers`` processes on 127.0.0.1 (default 2; 1: in
this process), or on an existing cluster with ``--scheduler ADDRESS`` (its workers need
this package installed). Exit codes: 0 the sweep ran (failed samples are results); 1
interrupted or a sample's task raised (what finished is written); 2 bad input.
"""

import copy
import csv
import io
import json
import math
import pathlib
import sys
import tempfile

import numpy as np

from blf_core.errors import ArgumentParser, BlfError
from blf_core.studies import harness as hs
from blf_core.studies.harness import EXIT_INTERRUPTED, EXIT_OK, parse_int

OUTPUTS = ("samples.csv", "summary.json", "sweep.png", hs.JOURNAL)
"""What blf-sweep writes in --out (what --force removes first)."""
LINE_SPACING = 0.5
"""m: the vertical spacing of the formation of an N the scenario has no offsets for."""
COLUMNS = (
    "sample",
    "agents",
    "edges",
    "dt_lambda_max",
    "fill",
    "gain_set",
    "outcome",
    "completed",
    "settling_s",
    "steady_state_m",
    "rmse_m",
    "min_margin_fraction",
    "rotor_max_N",
    "stop_reason",
)
LAMBDA_BINS = (0.0, 0.025, 0.05, 0.075, 0.1, 0.15, 0.2, 0.3, 0.5, 1.0, 2.0, 5.0, math.inf)
"""Edges of the dt * lambda_max(L) classes of summary.json and sweep.png (the loader refuses >= 2
with the paper's consensus step, not with the robust form's)."""


# ------------------------------------------------------------------ drawing the samples
def random_connected_edges(n, rng, p):
    """The edges of a random connected graph on nodes 1..n as the flat id list of a topology
    (``[i1, j1, i2, j2, ...]``, i < j): a random spanning tree (node k joined to a uniformly
    drawn earlier node) plus every other pair with probability *p*."""
    edges = set()
    for k in range(1, n):
        edges.add((int(rng.integers(0, k)), k))
    for i in range(n):
        for j in range(i + 1, n):
            if (i, j) not in edges and rng.random() < p:
                edges.add((i, j))
    return [v + 1 for e in sorted(edges) for v in e]


def _position_ratios(scn):
    """value / bound of every position condition of blf-check at t = 0 (quadratic in the errors)."""
    from blf_core.control.checker import check

    conds = check(scn)
    n_pos = 4 + (4 * scn.n if scn.mode == "distributed" else 0)  # checker.check lists them first
    return np.array([c.value / c.bound for c in conds[:n_pos]])


def draw_sample(base_raw, base_scn, k, seed, agents, fill, edge_prob, gain_sets):
    """The scenario mapping of sample *k* (module docstring) and its descriptors."""
    from blf_core.scenario.config import Scenario
    from blf_core.model.trajectory import Trajectory

    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(k)]))
    n = int(rng.integers(agents[0], agents[1] + 1))
    raw = copy.deepcopy(base_raw)
    if n == base_scn.n and edge_prob is None:
        raw["topology"] = base_scn.graph.to_dict()
    else:
        raw["topology"] = {
            "agent_ids": list(range(1, n + 1)),
            "edges": random_connected_edges(n, rng, 0.2 if edge_prob is None else edge_prob),
        }
    spec = dict(base_scn.trajectory_spec)
    if n != base_scn.n:
        spec["offsets"] = [[0.0, 0.0, LINE_SPACING * (n - 1 - i)] for i in range(n)]
        if isinstance(spec.get("yaw"), list):
            spec["yaw"] = spec["yaw"][0]
    raw["trajectory"] = spec
    gi = int(rng.integers(0, len(gain_sets))) if gain_sets else -1
    if gi >= 0:
        raw["gains"] = dict(gain_sets[gi])
    u = float(rng.uniform(fill[0], fill[1]))
    e1 = rng.standard_normal(n)
    e3 = rng.standard_normal((n, 2))
    x0 = base_scn.x0
    raw["initial"] = {
        "X1": [0.0] * n,
        "X2": [0.0] * n,
        "X3": [0.0] * (2 * n),
        "X4": [0.0] * (2 * n),
        "x5": x0[0, 6:9].tolist(),
        "x6": x0[0, 9:12].tolist(),
    }
    pd, vd, _ = Trajectory(spec, n)(0.0)

    def place(scale):
        raw["initial"].update(
            {
                "X1": (pd[:, 2] + scale * e1).tolist(),
                "X2": vd[:, 2].tolist(),
                "X3": (pd[:, 0:2] + scale * e3).reshape(-1).tolist(),
                "X4": vd[:, 0:2].reshape(-1).tolist(),
            }
        )

    place(1.0)
    unit = Scenario(raw, base_dir=_base_dir(base_scn), mode=base_scn.mode)
    worst = float(np.max(_position_ratios(unit)))
    place(math.sqrt(u / worst))
    # the attitude at its desired value of t = 0 (x5d(0) depends on the attitude through the
    # thrust direction: two passes of the fixed point; what is left of e5 is checked before the run)
    from blf_core.control.checker import desired_attitude
    from blf_core.errors import RunStopped

    for _ in range(2):
        try:
            x5d, _sat = desired_attitude(Scenario(raw, base_dir=_base_dir(base_scn), mode=base_scn.mode))
        except RunStopped:
            break
        raw["initial"]["x5"] = x5d.tolist()
    edges = int(np.count_nonzero(np.triu(unit.graph.adjacency, 1)))
    return raw, {
        "sample": int(k),
        "agents": n,
        "edges": edges,
        "dt_lambda_max": unit.dt * unit.graph.lambda_max,
        "fill": u,
        "gain_set": gi,
    }


def _base_dir(scn):
    return str(pathlib.Path(scn.source).resolve().parent) if scn.source else "."


# ------------------------------------------------------------------ one sample (a Dask task)
def run_sample(raw, base_dir, mode, desc, max_rotor):
    """Run one sample offline; its row of samples.csv (a dict of COLUMNS)."""
    from blf_core.control.checker import check, first_failure
    from blf_core.scenario.config import Scenario
    from blf_core.engine import run
    from blf_core.studies.tune import score

    row = dict(
        desc,
        outcome="",
        completed=False,
        settling_s=math.nan,
        steady_state_m=math.nan,
        rmse_m=math.nan,
        min_margin_fraction=math.nan,
        rotor_max_N=math.nan,
        stop_reason="",
    )
    scn = Scenario(raw, base_dir=base_dir, mode=mode)
    bad = first_failure(check(scn))
    if bad:
        row.update(outcome="infeasible", stop_reason=f"t = 0: {bad}")
        return row
    with tempfile.TemporaryDirectory(prefix="blf-sweep-") as d:
        out = pathlib.Path(d) / "run"
        m = run(scn, out, progress=False, log=lambda s: None)
        _, _, met = score(scn, m, 0.0, max_rotor)
    ok = met["completed"] and met["min_margin_fraction"] > 0
    # a failed run's record ends where it stopped: its margins are those recorded until then, and
    # it has no settling time
    row.update(
        outcome="success" if ok else "failure",
        completed=met["completed"],
        settling_s=met["settling_s"] if ok else math.nan,
        steady_state_m=met["steady_state_m"],
        rmse_m=met["rmse_m"],
        min_margin_fraction=met["min_margin_fraction"],
        rotor_max_N=met["rotor_max_N"],
        stop_reason=met["stop_reason"],
    )
    return row


# ------------------------------------------------------------------ results
def summarize(rows):
    """Success rates over all samples and per N, and the distributions' quantiles."""

    def rate(rs):
        ran = [r for r in rs if r["outcome"] != "infeasible"]
        return {
            "samples": len(rs),
            "ran": len(ran),
            "success": sum(r["outcome"] == "success" for r in rs),
            "success_rate": (sum(r["outcome"] == "success" for r in ran) / len(ran)) if ran else None,
        }

    def quantiles(vals):
        v = np.array([x for x in vals if isinstance(x, float) and math.isfinite(x)])
        return (
            None
            if v.size == 0
            else {q: float(np.quantile(v, p)) for q, p in (("p05", 0.05), ("p50", 0.5), ("p95", 0.95))}
        )

    ok = [r for r in rows if r["outcome"] == "success"]
    return {
        "overall": rate(rows),
        "per_agents": {
            str(n): rate([r for r in rows if r["agents"] == n]) for n in sorted({r["agents"] for r in rows})
        },
        "per_dt_lambda_max": {
            f"{a:g}:{b:g}": rate(sel)
            for a, b in zip(LAMBDA_BINS, LAMBDA_BINS[1:])
            if (sel := [r for r in rows if a <= r["dt_lambda_max"] < b])
        },
        "settling_s": quantiles([r["settling_s"] for r in ok]),
        "settled": sum(math.isfinite(r["settling_s"]) for r in ok),
        "min_margin_fraction": quantiles([r["min_margin_fraction"] for r in rows if r["outcome"] != "infeasible"]),
    }


def write_samples(path, rows):
    f = io.StringIO()
    w = csv.DictWriter(f, fieldnames=COLUMNS)
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r[k] is None else r[k]) for k in COLUMNS})
    hs.write_text(path, f.getvalue())


def sweep_figure(path, rows, title):
    """Success rate against N, the settling-time histogram of the successes, the margin histogram."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(2, 2, figsize=(11, 7.5))
    ax = [axs[0, 0], axs[1, 0], axs[1, 1], axs[0, 1]]

    def rate_of(sel):
        ran = [r for r in sel if r["outcome"] != "infeasible"]
        return (sum(r["outcome"] == "success" for r in ran) / len(ran) if ran else math.nan), len(ran)

    ns = sorted({r["agents"] for r in rows})
    rates = [rate_of([r for r in rows if r["agents"] == n])[0] for n in ns]
    ax[0].plot(ns, rates, "o-")
    ax[0].set(xlabel="agents N", ylabel="success rate", ylim=(-0.05, 1.05), title="completed, every barrier held")
    mids, lrates, counts = [], [], []
    for a, b in zip(LAMBDA_BINS, LAMBDA_BINS[1:]):
        v, c = rate_of([r for r in rows if a <= r["dt_lambda_max"] < b])
        if c:
            mids.append(0.5 * (a + b) if math.isfinite(b) else 1.5 * a)
            lrates.append(v)
            counts.append(c)
    ax[3].plot(mids, lrates, "o-")
    for x, y, c in zip(mids, lrates, counts):
        ax[3].annotate(str(c), (x, y), textcoords="offset points", xytext=(0, 5), ha="center", fontsize=7)
    ax[3].set(
        xlabel=r"dt $\lambda_{max}(L)$",
        ylabel="success rate",
        ylim=(-0.05, 1.1),
        title="against the graph's fastest mode (samples per class)",
    )
    st = [r["settling_s"] for r in rows if r["outcome"] == "success" and math.isfinite(r["settling_s"])]
    if st:
        ax[1].hist(st, bins=20)
    else:
        ax[1].text(0.5, 0.5, "none settled", ha="center", transform=ax[1].transAxes)
    ax[1].set(xlabel="settling time, s", ylabel="samples", title="successes that settled")
    mm = [
        r["min_margin_fraction"]
        for r in rows
        if r["outcome"] != "infeasible" and math.isfinite(r["min_margin_fraction"])
    ]
    if mm:
        ax[2].hist(mm, bins=20)
    ax[2].axvline(0.0, color="r", lw=1)
    ax[2].set(
        xlabel="smallest margin / its barrier",
        ylabel="samples",
        title="over the recorded rows (a failure: up to its stop)",
    )
    fig.suptitle(title)
    fig.tight_layout()
    hs.save_figure(fig, path)


# ------------------------------------------------------------------ command line
def _range(text, option, lo_min, cast):
    parts = str(text).split(":")
    try:
        vals = [cast(p) for p in parts]
    except ValueError:
        raise BlfError(f"{option}: {text!r} is not LO:HI (or one value)") from None
    if len(vals) == 1:
        vals = vals * 2

    def finite(v):
        try:
            return math.isfinite(v)
        except OverflowError:  # an integer with hundreds of digits
            return False

    if len(vals) != 2 or not all(finite(v) for v in vals) or vals[0] > vals[1] or vals[0] < lo_min:
        raise BlfError(f"{option}: {text!r} must be LO:HI with {lo_min} <= LO <= HI")
    return vals


def _parser():
    ap = ArgumentParser(
        prog="blf-sweep",
        description="Monte Carlo over initial conditions inside the barrier sets, random connected graphs and "
        "gain sets, run offline on a Dask cluster; writes samples.csv, summary.json and sweep.png.",
        epilog="Exit codes: 0 the sweep ran; 1 interrupted or a task failed (finished samples are written); "
        "2 bad input.",
    )
    ap.add_argument("scenario", help="scenario YAML file (see config/)")
    ap.add_argument("--samples", default="100", metavar="N", help="number of samples (default 100)")
    ap.add_argument("--seed", default="0", metavar="N", help="seed of the samples (default 0)")
    ap.add_argument(
        "--agents", metavar="LO:HI", help="N drawn uniformly in [LO, HI], 2 <= LO (default: the scenario's N)"
    )
    ap.add_argument(
        "--edge-prob",
        metavar="P",
        help="probability of each edge beyond the spanning tree "
        "(default 0.2; with neither this nor --agents: the "
        "scenario's graph)",
    )
    ap.add_argument(
        "--fill",
        default="0.1:0.9",
        metavar="LO:HI",
        help="fraction of the tightest t = 0 barrier the initial errors use (default 0.1:0.9)",
    )
    ap.add_argument(
        "--gains",
        action="append",
        default=[],
        metavar="FILE",
        help="a scenario whose gains block is one of the gain sets (repeatable; default: the scenario's gains)",
    )
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a scenario entry")
    ap.add_argument("--horizon", metavar="S", help="simulated seconds per sample (shortcut for --set horizon=S)")
    ap.add_argument(
        "--max-rotor-thrust",
        metavar="N",
        help="rotor limit reported against, N, above hover (default the scenario's params.max_rotor_thrust)",
    )
    hs.add_options(
        ap,
        workers_default="2",
        workers_help="worker processes of the local Dask cluster (default 2; 1 runs in this process)",
        resume_help="go on with the sweep in a non-empty --out: the samples its journal.jsonl holds are kept, "
        "the others run (the same settings; --samples may grow)",
    )
    return ap


def _read_inputs(args):
    from blf_core.scenario.config import Scenario, apply_overrides, read_yaml
    from blf_core.studies.tune import offline_scenario, rotor_limit

    scn, sets = offline_scenario(args, "blf-sweep's samples")
    if scn.timing.faults:
        raise BlfError(
            f"{args.scenario}: timing.faults {scn.timing.faults[0]!r}: a fault schedule names agents of "
            "the scenario's graph, which the samples replace; remove it for a sweep"
        )
    base_raw = apply_overrides(read_yaml(pathlib.Path(args.scenario), "scenario file"), sets)
    n_samples = parse_int(args.samples, "--samples", 1, hs.MAX_JOBS)
    seed = parse_int(args.seed, "--seed", 0, hs.MAX_SEED)
    workers = hs.workers_of(args)
    agents = [int(v) for v in _range(args.agents, "--agents", 2, int)] if args.agents else [scn.n, scn.n]
    fill = _range(args.fill, "--fill", 0.0, float)
    if not fill[1] < 1.0 or not fill[0] > 0.0:
        raise BlfError(f"--fill: {args.fill!r} must lie inside (0, 1): 1 is on the barrier")
    edge_prob = None
    if args.edge_prob is not None:
        try:
            edge_prob = float(args.edge_prob)
        except ValueError:
            raise BlfError(f"--edge-prob: {args.edge_prob!r} is not a number") from None
        if not 0.0 <= edge_prob <= 1.0:
            raise BlfError(f"--edge-prob: {edge_prob} must be in [0, 1]")
    if agents[0] != agents[1] or agents[0] != scn.n:
        edge_prob = 0.2 if edge_prob is None else edge_prob
    gain_sets = []
    for f in args.gains:
        d = read_yaml(pathlib.Path(f), "gains file")
        g = d.get("gains") if isinstance(d, dict) else None
        if not isinstance(g, dict):
            raise BlfError(f"--gains {f}: no 'gains' mapping in it")
        try:
            Scenario(dict(base_raw, gains=g), base_dir=_base_dir(scn))  # validates them, naming the key
        except BlfError as exc:
            raise BlfError(f"--gains {f}: {exc}") from None
        gain_sets.append(g)
    max_rotor = rotor_limit(args.max_rotor_thrust, scn)
    return scn, sets, base_raw, n_samples, seed, workers, agents, fill, edge_prob, gain_sets, max_rotor


def _journal_settings(args, scn, sets, seed, agents, fill, edge_prob, gain_sets, max_rotor, n_samples):
    """What makes two sweeps the same sweep (a resumed one must match; only the samples may grow)."""
    return {
        "scenario": str(pathlib.Path(args.scenario).resolve()),
        "sets": sets,
        "mode": scn.mode,
        "seed": seed,
        "agents": agents,
        "fill": fill,
        "edge_prob": edge_prob,
        "gain_sets": gain_sets,
        "max_rotor_thrust_N": max_rotor,
        "samples": n_samples,
    }


def _prepare(args):
    """Validate the input, claim --out, open the journal and draw the samples not yet in it.

    Returns (scenario, inputs (dict), journal, the jobs to run); BlfError for bad input.
    """
    scn, sets, base_raw, n_samples, seed, workers, agents, fill, edge_prob, gain_sets, max_rotor = _read_inputs(args)
    hs.check_out(args.out, resume=args.resume, force=args.force, holds="samples")  # before the long draw
    # the draw checks each sample at t = 0 (one distributed control per agent, O(N^2) each): seconds
    # a sample from N = 100 on, so it has its own progress bar; nothing is written before it ends
    bar = hs.progress(n_samples, "sample", f"{scn.name} draw", args.no_progress, transient=True)
    try:
        specs = []
        for k in range(n_samples):
            specs.append(draw_sample(base_raw, scn, k, seed, agents, fill, edge_prob, gain_sets))
            bar.update(1)
    finally:
        bar.close()
    out, resume = hs.claim_out(args.out, resume=args.resume, force=args.force, outputs=OUTPUTS, holds="samples")
    same = _journal_settings(args, scn, sets, seed, agents, fill, edge_prob, gain_sets, max_rotor, n_samples)
    journal = hs.Journal(out, same, resume, growable=("samples",))
    jobs = [(*specs[k], _base_dir(scn), scn.mode, max_rotor) for k in range(n_samples) if str(k) not in journal.done]
    inputs = dict(
        out=out,
        n_samples=n_samples,
        seed=seed,
        workers=workers,
        agents=agents,
        fill=fill,
        edge_prob=edge_prob,
        gain_sets=gain_sets,
        max_rotor=max_rotor,
    )
    return scn, inputs, journal, jobs


def _run_job(job):
    """Run one sample: job = (raw, desc, base_dir, mode, max_rotor) (:func:`run_sample`)."""
    raw, desc, base_dir, mode, max_rotor = job
    return run_sample(raw, base_dir, mode, desc, max_rotor)


def _write_outputs(prog, args, scn, inp, journal, ran):
    """samples.csv, summary.json and sweep.png of the samples of this sweep that finished."""
    out, n_samples = inp["out"], inp["n_samples"]
    done = [journal.done[str(k)] for k in range(n_samples) if str(k) in journal.done]
    write_samples(out / "samples.csv", done)
    summary = summarize(done) if done else {"overall": None}
    summary.update(
        {
            "scenario": str(args.scenario),
            "seed": inp["seed"],
            "samples_asked": n_samples,
            "agents": inp["agents"],
            "fill": inp["fill"],
            "edge_prob": inp["edge_prob"],
            "gain_sets": len(inp["gain_sets"]) or 1,
            "max_rotor_thrust_N": inp["max_rotor"],
            "wall_s": ran.wall_s,
            "resumed": journal.resumed,
            "interrupted": ran.interrupted,
            "task_errors": [f"{type(exc).__name__}: {exc}" for _job, exc in ran.errors],
        }
    )
    hs.write_text(out / "summary.json", json.dumps(summary, indent=2, default=float) + "\n")
    if done:
        form = "" if scn.control.form == "paper" else f" ({scn.control.form} form)"
        fill = inp["fill"]
        title = (
            f"{scn.name}{form}: {len(done)} samples, seed {inp['seed']}, errors {fill[0]:g}-{fill[1]:g} of the barrier"
        )
        sweep_figure(out / "sweep.png", done, title)
        o = summary["overall"]
        rate = "n/a" if o["success_rate"] is None else f"{100 * o['success_rate']:.1f} %"
        print(
            f"{prog}: {len(done)} samples ({o['ran']} run, {o['samples'] - o['ran']} infeasible at t = 0): "
            f"success {o['success']} ({rate}) -> {out}"
        )


def main(argv=None):
    """``blf-sweep``: validate, draw the samples, run them (harness.run_jobs), write the outputs."""
    argv = sys.argv[1:] if argv is None else argv
    args = _parser().parse_args(argv)
    prog = "blf-sweep"
    try:
        scn, inp, journal, jobs = _prepare(args)
    except BlfError as exc:
        return hs.fail(prog, exc)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted while drawing the samples: nothing written", file=sys.stderr)
        return EXIT_INTERRUPTED
    if journal.resumed:
        print(f"{prog}: resuming: {inp['n_samples'] - len(jobs)} samples are in {journal.path}", file=sys.stderr)
    bar = hs.progress(
        inp["n_samples"], "sample", f"{scn.name} sweep", args.no_progress, initial=inp["n_samples"] - len(jobs)
    )

    def on_result(_job, row):
        hs.stopped_by_interrupt(row["stop_reason"])
        journal.add(str(row["sample"]), row)
        bar.update(1)

    try:
        workers = max(1, min(inp["workers"], len(jobs)))
        ran = hs.run_jobs(_run_job, jobs, workers=workers, scheduler=args.scheduler, on_result=on_result)
    except BlfError as exc:
        return hs.fail(prog, exc)
    finally:
        bar.close()
    _write_outputs(prog, args, scn, inp, journal, ran)
    if ran.errors:
        job, exc = ran.errors[0]
        print(f"{prog}: error: {len(ran.errors)} task(s) raised: {type(exc).__name__}: {exc}", file=sys.stderr)
    if ran.interrupted:
        print(f"{prog}: interrupted: the samples that finished are written; --resume goes on", file=sys.stderr)
    return EXIT_INTERRUPTED if ran.interrupted or ran.errors else EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
