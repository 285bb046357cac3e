"""``blf-tune SCENARIO --out DIR``: constrained search for gains with Optuna.

Each trial draws gains (by default k1..k6 log-uniform and kb5 uniform up to the
scenario's tilt limit ``gains.max_tilt``; ``--range NAME=LO:HI[:log]`` adds or replaces
one), runs the scenario on the offline engine (:func:`blf_core.engine.run`, its own
timing section: the lockstep unless it says otherwise) and scores it.

Objectives (all minimised; ``--objectives`` picks them, in this order of priority):

==============  ===========================================================================
``settling``    settling time (|e| < ``metrics.settling_tolerance``) of the slowest agent, s;
                a run that does not settle or does not complete scores horizon * (1 +
                min(steady-state error / tolerance, 10)), so that less unsettled is better
                (a trial not run: horizon * 11)
``effort``      torque effort: the integral of tau_phi^2 + tau_theta^2 + tau_psi^2 over the
                run, mean over the agents, N^2 m^2 s (the thrust is mostly the weight)
``peak``        the largest torque norm of any agent, N m
==============  ===========================================================================

Constraints (each must be <= 0; Optuna's samplers prefer feasible trials):

1. ``t0``: the blf-check conditions at t = 0: the largest (value - bound) / bound; a
   trial that fails it is not run;
2. ``completed``: 0 if the run reached its horizon (no barrier crossed, no fault), else 1;
3. ``safety``: ``--safety`` minus the smallest margin over the run as a fraction of its
   barrier (a_b1 / kb1^2, a_e1 / ke1^2, a_b3 / kb3^2, a_e3 / ke3^2, a_b5 / kb5^2; true
   and, distributed, estimated);
4. ``rotors``: every commanded rotor thrust (the inputs through the mixer, the record's
   ``rotor_max`` / ``rotor_min``) within [0, ``--max-rotor-thrust``] (default the scenario's
   ``params.max_rotor_thrust``, twice the hover thrust m g / 4 unless set): the larger of
   max f / f_max - 1 and -min f / f_max. The plant clips the rotors at the scenario's
   ``params.max_rotor_thrust``; the constraint keeps a gain set from leaning on that clipping;
5. ``robust``: with ``--robust KEY=VALUE`` entries (e.g. ``timing.mode=async``,
   ``timing.loss=bernoulli:0.1``, ``timing.delay=fixed:0.012``, ``timing.jitter=0.002``), a
   trial feasible in 1-4 is run again ``--robust-seeds`` times (default 3) under those
   overrides with ``timing.seed=0..N-1``: the largest over those runs of ``--safety`` minus
   the run's smallest margin fraction (at least 1 for a run that did not complete); 1 when
   1-4 already fail (not run), 0 without ``--robust``. The objectives stay those of the run without the overrides.

The study lives in ``--storage`` (default ``sqlite:///DIR/study.db``): the same command
with ``--resume`` goes on with it until it holds ``--trials`` trials (``--force`` starts a
new one; without either a non-empty DIR is refused: :mod:`blf_core.studies.harness`), and
several machines join one study by giving the same database URL (Optuna's own distributed
mode). ``--workers`` Dask worker processes on this machine share the storage the same way.

Output files in DIR: ``trials.csv`` (every trial: parameters, objectives, constraints,
metrics), ``best.yaml`` (the scenario with the best feasible trial's gains, each changed
value commented; lexicographic on the objectives), ``pareto.png`` (the objectives of
every trial, the feasible Pareto front marked), ``summary.json``.

Exit codes: 0 the study ran (infeasible trials are results; no feasible one: no
best.yaml, said so); 1 interrupted, or a worker process failed (what finished is kept in
the storage and the files); 2 bad input. best.yaml holds the trial's scenario: with the
``--set`` and ``--horizon`` of the study (a 20 s horizon runs 20 s).
"""

import csv
import io
import json
import math
import pathlib
import shutil
import sys
import tempfile
import time

from blf_core.errors import ArgumentParser, BlfError
from blf_core.limits import MAX_ROBUST_SEEDS, STORAGE_TIMEOUT
from blf_core.studies import harness as hs
from blf_core.studies.harness import EXIT_INTERRUPTED, EXIT_OK, parse_int

OUTPUTS = ("trials.csv", "best.yaml", "pareto.png", "summary.json", "study.db")
"""What blf-tune writes in --out (what --force removes first; study.db: the default storage)."""
OBJECTIVES = ("settling", "effort", "peak")
CONSTRAINTS = ("t0", "completed", "safety", "rotors", "robust")
DEFAULT_SPACE = {
    "k1": (1e-6, 1.0, True),
    "k2": (0.1, 100.0, True),
    "k3": (1e-6, 1.0, True),
    "k4": (0.1, 100.0, True),
    "k5": (0.1, 100.0, True),
    "k6": (0.1, 100.0, True),
}
"""name -> (low, high, log) of the gains searched by default; kb5 is added up to max_tilt."""
KB5_LOW = 0.05
"""rad: the lower end of kb5's default range."""
try:
    from optuna.trial import TrialState

    FINISHED = (TrialState.COMPLETE, TrialState.FAIL, TrialState.PRUNED)
except ImportError:  # optuna is needed only to run a study
    FINISHED = None
MARGINS = (("ab1", "kb1"), ("ae1", "ke1"), ("ab3", "kb3"), ("ae3", "ke3"), ("ab5", "kb5"))


# ------------------------------------------------------------------ the search space
def parse_range(text, names):
    """``NAME=LO:HI`` or ``NAME=LO:HI:log`` -> (name, (lo, hi, log)); ConfigError naming the problem."""
    name, eq, rest = text.partition("=")
    name = name.strip()
    if not eq or name not in names:
        raise BlfError(f"--range {text!r}: expected NAME=LO:HI[:log] with NAME one of {', '.join(names)}")
    parts = rest.split(":")
    if len(parts) not in (2, 3) or (len(parts) == 3 and parts[2] != "log"):
        raise BlfError(f"--range {text!r}: expected NAME=LO:HI or NAME=LO:HI:log")
    try:
        lo, hi = float(parts[0]), float(parts[1])
    except ValueError:
        raise BlfError(f"--range {text!r}: LO and HI must be numbers") from None
    log = len(parts) == 3
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        raise BlfError(f"--range {text!r}: needs 0 < LO < HI (gains and barriers are positive)")
    return name, (lo, hi, log)


def search_space(gains, ranges):
    """The default space for *gains* (config.Gains), with the ``--range`` entries applied."""
    from blf_core.scenario.config import GAIN_NAMES

    space = dict(DEFAULT_SPACE)
    if gains.max_tilt > KB5_LOW:
        space["kb5"] = (KB5_LOW, float(gains.max_tilt), False)
    for text in ranges:
        name, r = parse_range(text, [n for n in GAIN_NAMES if n != "max_tilt"])
        if name == "kb5" and r[1] > gains.max_tilt:
            raise BlfError(f"--range {text!r}: kb5 above the tilt limit gains.max_tilt = {gains.max_tilt} rad")
        space[name] = r
    return space


# ------------------------------------------------------------------ one trial
def score(scn, m, safety, max_rotor):
    """(objectives dict, constraints dict, metrics dict) of a finished run of *scn* with
    metrics *m* (module docstring)."""
    g = scn.gains
    tol = scn.metrics["settling_tolerance"]
    settle = (m.get("settling_time_s") or {}).get("max")
    steady = (m.get("steady_state_error_m") or {}).get("mean")
    if settle is None or not m["completed"]:
        sse = steady if isinstance(steady, (int, float)) and math.isfinite(steady) else 10 * tol
        settle_obj = scn.horizon * (1.0 + min(sse / tol, 10.0))
    else:
        settle_obj = float(settle)
    ctl = m.get("controls") or {}
    effort = float(
        sum((ctl.get(k) or {}).get("effort", {}).get("mean", 0.0) or 0.0 for k in ("tau_phi", "tau_theta", "tau_psi"))
    )
    peak = max(
        (
            v
            for v in ((m.get("torque_norm_N_m") or {}).get("peak") or {}).get("per_agent", {}).values()
            if v is not None
        ),
        default=math.nan,
    )
    mins = m.get("min_barrier_margin") or {}
    fractions = [mins[k] / getattr(g, b) ** 2 for k, b in MARGINS if mins.get(k) is not None]
    fractions += [mins[k + "_est"] / getattr(g, b) ** 2 for k, b in MARGINS if mins.get(k + "_est") is not None]
    min_frac = min(fractions) if fractions else -1.0
    rot = m.get("rotors") or {}
    fmax, fmin = rot.get("commanded_max_N"), rot.get("commanded_min_N")
    fmax = math.inf if fmax is None else fmax  # no finite command recorded violates every limit
    fmin = -math.inf if fmin is None else fmin
    objectives = {"settling": settle_obj, "effort": effort, "peak": float(peak)}
    constraints = {
        "t0": 0.0,
        "completed": 0.0 if m["completed"] else 1.0,
        "safety": safety - min_frac,
        "rotors": max(fmax / max_rotor - 1.0, -fmin / max_rotor),
    }
    metrics = {
        "completed": bool(m["completed"]),
        "stop_reason": m.get("stop_reason") or "",
        "settling_s": settle if settle is not None else math.nan,
        "steady_state_m": steady if steady is not None else math.nan,
        "rmse_m": (m.get("rmse_position_m") or {}).get("mean", math.nan),
        "min_margin_fraction": min_frac,
        "rotor_max_N": fmax,
        "rotor_min_N": fmin,
    }
    return objectives, constraints, metrics


def robust_score(scores, safety):
    """(the ``robust`` constraint, metrics) of the (objectives, constraints, metrics) *scores*
    of a trial's runs under the ``--robust`` overrides, one per seed (module docstring)."""
    worst = max(
        safety - m["min_margin_fraction"] if m["completed"] else max(1.0, safety - m["min_margin_fraction"])
        for _, _, m in scores
    )
    return float(worst), {
        "robust_completed": sum(1 for _, _, m in scores if m["completed"]),
        "robust_min_margin_fraction": min(m["min_margin_fraction"] for _, _, m in scores),
        "robust_stop_reason": next((m["stop_reason"] for _, _, m in scores if m["stop_reason"]), ""),
    }


def t0_violation(conds):
    """The largest (value - bound) / bound of the t = 0 conditions: < 0 when all hold; 1 when one
    could not be evaluated (e.g. the step-0 thrust is not positive)."""
    from blf_core.control.checker import first_failure

    v = [(c.value - c.bound) / c.bound if c.bound else c.value - c.bound for c in conds]
    finite = [x for x in v if math.isfinite(x)]
    worst = max(finite) if finite else 1.0
    if first_failure(conds):
        return max(worst, 1.0 if len(finite) < len(v) else 1e-9)
    return min(worst, -1e-12)


class Objective:
    """The trial function of one study (picklable: the worker processes build their own)."""

    def __init__(self, settings):
        self.s = settings

    def __call__(self, trial):
        from blf_core.control import checker
        from blf_core.scenario.config import load_scenario

        s = self.s
        gains = {name: trial.suggest_float(name, lo, hi, log=log) for name, (lo, hi, log) in s["space"].items()}
        sets = list(s["sets"]) + [f"gains.{k}={v!r}" for k, v in gains.items()]
        scn = load_scenario(s["scenario"], sets)
        viol = t0_violation(checker.check(scn))
        worst = {"settling": scn.horizon * 11.0, "effort": math.inf, "peak": math.inf}
        if viol >= 0:
            cons = {"t0": viol + 1e-9, "completed": 1.0, "safety": 1.0, "rotors": 1.0, "robust": 1.0}
            metrics = {"completed": False, "stop_reason": "t = 0 barrier check failed"}
            return self._finish(trial, worst, cons, metrics)
        obj, cons, metrics = self._run(scn, trial.number, "")
        cons["t0"] = viol
        cons["robust"] = 0.0 if not s["robust"] else 1.0
        if s["robust"] and all(cons[k] <= 0 for k in ("completed", "safety", "rotors")):
            scores = [
                self._run(
                    load_scenario(s["scenario"], sets + list(s["robust"]) + [f"timing.seed={k}"]),
                    trial.number,
                    f"-robust{k}",
                )
                for k in range(s["robust_seeds"])
            ]
            cons["robust"], more = robust_score(scores, s["safety"])
            metrics.update(more)
        obj = {k: (v if math.isfinite(v) else worst[k]) for k, v in obj.items()}
        return self._finish(trial, obj, cons, metrics)

    def _run(self, scn, number, tag):
        """score() of one offline run of *scn* (its record in a scratch directory, removed)."""
        from blf_core.engine import run

        d = tempfile.mkdtemp(prefix=f"trial{number}{tag}-", dir=self.s["scratch"])
        try:
            m = run(scn, d, progress=False, log=lambda _line: None)
            return score(scn, m, self.s["safety"], self.s["max_rotor"])
        finally:
            shutil.rmtree(d, ignore_errors=True)

    def _finish(self, trial, obj, cons, metrics):
        for k in CONSTRAINTS:
            trial.set_constraint(k, float(cons[k]))
        trial.set_user_attr("objectives", {k: float(v) for k, v in obj.items()})
        trial.set_user_attr(
            "metrics",
            {k: (v if v is None or isinstance(v, (bool, int, str)) else float(v)) for k, v in metrics.items()},
        )
        vals = [min(float(obj[k]), 1e300) for k in self.s["objectives"]]
        return vals[0] if len(vals) == 1 else vals


def constraints_of(trial):
    """The trial's constraint values in the order of CONSTRAINTS (<= 0 feasible; a trial that
    failed has none: all 1)."""
    c = trial.constraints or {}
    # a trial of a study made before the robust constraint existed had no robust runs: 0
    return [float(c.get(k, 0.0 if k == "robust" and c else 1.0)) for k in CONSTRAINTS]


# ------------------------------------------------------------------ the study
def make_sampler(kind, seed):
    """The sampler; both take the trials' constraints (Trial.set_constraint) into account."""
    import warnings
    import optuna

    if kind == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.samplers.TPESampler(seed=seed, multivariate=True)


def check_storage(url):
    """Refuse an explicit ``--storage`` *url* that cannot serve a study, before anything is
    written: a URL SQLAlchemy cannot parse, a database driver that is not installed, an SQLite
    file whose folder does not exist or cannot be written, a server that does not answer within
    STORAGE_TIMEOUT s. Only connects (nothing is created); BlfError naming the URL."""
    import sqlalchemy
    from sqlalchemy.engine import make_url

    try:
        u = make_url(url)
        u.get_dialect()
    except Exception as exc:  # noqa: BLE001 - ArgumentError, NoSuchModuleError, a driver's ImportError
        raise BlfError(
            f"--storage {url!r}: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
        ) from None
    if u.get_backend_name() == "sqlite":
        db = u.database or ""
        if db in ("", ":memory:") or db.startswith("file:"):
            raise BlfError(f"--storage {url!r}: an SQLite study needs a file (sqlite:///path/study.db)")
        path = pathlib.Path(db).resolve()
        if path.exists() and not path.is_file():
            raise BlfError(f"--storage {url!r}: {path} is not a file")
        where = path if path.exists() else path.parent
        if not where.is_dir() and not path.exists():
            what = "is not a folder" if where.exists() else "does not exist"
            raise BlfError(f"--storage {url!r}: the folder {where} {what}")
        try:  # a trial write (removed at once) is the one test that holds for every user, root too
            if path.exists():
                with open(path, "ab"):
                    pass
            else:
                with tempfile.TemporaryFile(dir=where):
                    pass
        except OSError as exc:
            raise BlfError(f"--storage {url!r}: cannot write {where}: {exc.strerror or exc}") from None
        return
    shown = u.render_as_string(hide_password=True)

    def why(exc):
        return f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"

    try:
        engine = sqlalchemy.create_engine(u, connect_args={"connect_timeout": int(STORAGE_TIMEOUT)})
    except Exception as exc:  # noqa: BLE001 - a driver that is not installed, named
        raise BlfError(f"--storage {shown!r}: its database driver cannot be loaded: {why(exc)}") from None
    try:
        with engine.connect():
            pass
    except Exception as exc:  # noqa: BLE001 - whatever the driver raises, named
        raise BlfError(f"--storage {shown!r}: no connection within {STORAGE_TIMEOUT:g} s: {why(exc)}") from None
    finally:
        engine.dispose()


def open_study(settings, create):
    import warnings
    import optuna

    # heartbeats: a trial whose process died (Ctrl-C, a lost machine) is marked failed by the next
    # worker that starts, instead of staying "running" for ever
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        storage = optuna.storages.RDBStorage(
            settings["storage"],
            heartbeat_interval=5,
            grace_period=30,
            engine_kwargs={"connect_args": {"timeout": 60}} if settings["storage"].startswith("sqlite") else {},
        )
    kw = dict(
        study_name=settings["study"], storage=storage, sampler=make_sampler(settings["sampler"], settings["seed"])
    )
    if not create:
        return optuna.load_study(**kw)
    return optuna.create_study(directions=["minimize"] * len(settings["objectives"]), load_if_exists=True, **kw)


def worker(job):
    """One worker of the study (a Dask task): job = (settings, n_trials, share, wid); *share*
    trials at most, and none once the study holds *n_trials* (over every worker and machine)."""
    import optuna
    from optuna.study import MaxTrialsCallback

    settings, n_trials, share, wid = job
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    s = dict(settings)
    s["seed"] = None if settings["seed"] is None else settings["seed"] + wid
    study = open_study(s, create=False)
    study.optimize(
        Objective(s), n_trials=share, callbacks=[MaxTrialsCallback(n_trials, states=FINISHED)], catch=(BlfError,)
    )


def finished(study):
    """Trials of *study* that ended (complete or failed): what --trials counts."""
    return study.get_trials(deepcopy=False, states=FINISHED)


def feasible(t):
    return t.state.name == "COMPLETE" and all(c <= 0 for c in constraints_of(t))


def best_trial(trials, objectives):
    """The feasible trial best in the objectives taken in order (lexicographic), or None."""
    ok = [t for t in trials if feasible(t)]
    return min(ok, key=lambda t: [t.user_attrs["objectives"][k] for k in objectives]) if ok else None


def pareto_front(trials, objectives):
    """The feasible trials no other feasible trial dominates in *objectives*."""
    ok = [t for t in trials if feasible(t)]
    vals = {t.number: [t.user_attrs["objectives"][k] for k in objectives] for t in ok}

    def dominated(a):
        return any(all(x <= y for x, y in zip(vals[b], vals[a])) and vals[b] != vals[a] for b in vals if b != a)

    return [t for t in ok if not dominated(t.number)]


# ------------------------------------------------------------------ outputs
TRIAL_METRICS = (
    "completed",
    "settling_s",
    "steady_state_m",
    "rmse_m",
    "min_margin_fraction",
    "rotor_max_N",
    "rotor_min_N",
    "stop_reason",
    "robust_completed",
    "robust_min_margin_fraction",
    "robust_stop_reason",
)
"""The metrics columns of trials.csv (the robust ones empty for a trial not run under --robust)."""


def write_trials(path, trials, space):
    cols = (
        ["number", "state", "feasible"]
        + list(space)
        + [f"obj_{k}" for k in OBJECTIVES]
        + [f"c_{k}" for k in CONSTRAINTS]
        + list(TRIAL_METRICS)
    )
    f = io.StringIO()
    w = csv.writer(f)
    w.writerow(cols)
    for t in trials:
        obj, met = t.user_attrs.get("objectives", {}), t.user_attrs.get("metrics", {})
        w.writerow(
            [t.number, t.state.name, feasible(t)]
            + [t.params.get(k, "") for k in space]
            + [obj.get(k, "") for k in OBJECTIVES]
            + list(constraints_of(t))
            + [met.get(k, "") for k in TRIAL_METRICS]
        )
    hs.write_text(path, f.getvalue())


def write_best(path, settings, trial, command):
    """The scenario YAML with the trial's gains, each changed value commented (and the topology
    file made absolute, so that the file runs from anywhere)."""
    import yaml
    from blf_core.scenario.config import apply_overrides, read_yaml

    src = pathlib.Path(settings["scenario"]).resolve()
    raw = apply_overrides(read_yaml(src, "scenario"), settings["sets"])
    if isinstance(raw.get("topology"), str) and not pathlib.Path(raw["topology"]).is_absolute():
        raw["topology"] = str(src.parent / raw["topology"])
    old = dict(raw.pop("gains", None) or {})
    gains = dict(old)
    for k, v in trial.params.items():
        gains[k] = float(f"{v:.6g}")
    lines = yaml.safe_dump(raw, sort_keys=False, default_flow_style=None).splitlines() + ["gains:"]
    for k, v in gains.items():
        ln = f"  {k}: {yaml.safe_dump(v, default_flow_style=True).strip().removesuffix('...').strip()}"
        if k in trial.params:
            ln += f"  # blf-tune trial {trial.number}; was {old.get(k, 'unset')}"
        lines.append(ln)
    obj = trial.user_attrs["objectives"]
    met = trial.user_attrs["metrics"]
    head = [
        f"# Tuned by blf-tune: {command}",
        f"# trial {trial.number}: settling time {met.get('settling_s'):.4g} s (nan: not settled), steady-state error "
        f"{met.get('steady_state_m'):.4g} m, torque effort {obj['effort']:.4g} N^2 m^2 s, peak torque "
        f"{obj['peak']:.4g} N m, smallest margin {met.get('min_margin_fraction'):.3g} of its barrier",
        f"# from {src}",
    ]
    if settings["robust"]:
        head.insert(
            2,
            f"# robust: {met.get('robust_completed')} of {settings['robust_seeds']} runs with "
            f"{' '.join(settings['robust'])} completed, smallest margin "
            f"{met.get('robust_min_margin_fraction'):.3g} of its barrier",
        )
    hs.write_text(path, "\n".join(head + lines) + "\n")


def pareto_figure(path, trials, objectives, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = [t for t in trials if t.state.name == "COMPLETE" and "objectives" in t.user_attrs]
    if not done:
        return False
    x_key = objectives[0]
    y_key = objectives[1] if len(objectives) > 1 else ("effort" if x_key != "effort" else "settling")
    front = {t.number for t in pareto_front(done, objectives)}
    labels = {
        "settling": "settling time, s (not settled: horizon (1 + error / tolerance))",
        "effort": "torque effort, N^2 m^2 s",
        "peak": "peak torque, N m",
    }
    not_run = sum(1 for t in done if not all(math.isfinite(v) for v in t.user_attrs["objectives"].values()))
    fig, ax = plt.subplots(figsize=(7.5, 5))
    for group, style in (
        ("infeasible", dict(c="0.7", marker="x", s=18)),
        ("feasible", dict(c="tab:blue", marker="o", s=18)),
        ("Pareto front", dict(c="tab:red", marker="o", s=40)),
    ):
        sel = [
            t
            for t in done
            if (
                not feasible(t)
                if group == "infeasible"
                else (t.number in front) == (group == "Pareto front") and feasible(t)
            )
            and all(math.isfinite(t.user_attrs["objectives"][k]) for k in (x_key, y_key))
        ]
        name = {"Pareto front": f"Pareto front of {', '.join(objectives)}"}.get(group, group)
        if sel:
            ax.scatter(
                [t.user_attrs["objectives"][x_key] for t in sel],
                [t.user_attrs["objectives"][y_key] for t in sel],
                label=f"{name} ({len(sel)})",
                **style,
            )
    if not_run:
        ax.plot([], [], " ", label=f"not run: t = 0 check failed ({not_run})")
    ax.set_xlabel(labels[x_key])
    ax.set_ylabel(labels[y_key])
    ax.set_yscale("log")
    ax.set_title(title)
    ax.legend()
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    hs.save_figure(fig, path)
    return True


# ------------------------------------------------------------------ command line
def _parser():
    ap = ArgumentParser(
        prog="blf-tune",
        description="Search the gains of a scenario with Optuna under the barrier constraints: every trial runs "
        "the scenario offline, and the study (resumable, shareable through a database URL) writes "
        "trials.csv, best.yaml, pareto.png and summary.json into the output directory.",
        epilog="Exit codes: 0 the study ran; 1 interrupted (finished trials are kept); 2 bad input.",
    )
    ap.add_argument("scenario", help="scenario YAML file (see config/)")
    ap.add_argument("--trials", default="50", metavar="N", help="trials the study holds when done (default 50)")
    ap.add_argument(
        "--objectives",
        default=",".join(OBJECTIVES),
        metavar="LIST",
        help=f"comma-separated, in order of priority, from {', '.join(OBJECTIVES)} (default all)",
    )
    ap.add_argument(
        "--sampler",
        choices=["tpe", "nsga2"],
        default="tpe",
        help="Optuna sampler: tpe (default; multivariate, constraint-aware) or nsga2 (multi-objective)",
    )
    ap.add_argument(
        "--range",
        action="append",
        default=[],
        metavar="NAME=LO:HI[:log]",
        help="search gain NAME uniformly (or log-uniformly) in [LO, HI]; repeatable; default k1..k6 "
        f"log-uniform and kb5 in [{KB5_LOW}, max_tilt]",
    )
    ap.add_argument(
        "--safety",
        default="0.05",
        metavar="F",
        help="smallest allowed margin over the run as a fraction of its barrier, in [0, 1) (default 0.05)",
    )
    ap.add_argument(
        "--max-rotor-thrust",
        metavar="N",
        help="per-rotor thrust limit, N (default the scenario's params.max_rotor_thrust: twice hover)",
    )
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario entry for every trial (repeatable), e.g. --set horizon=20",
    )
    ap.add_argument(
        "--robust",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a feasible trial must also hold its barriers with these overrides (repeatable), e.g. "
        "--robust timing.mode=async --robust timing.loss=bernoulli:0.1",
    )
    ap.add_argument(
        "--robust-seeds",
        default="3",
        metavar="N",
        help="runs per trial under --robust, with timing.seed 0..N-1 (default 3)",
    )
    ap.add_argument("--horizon", metavar="S", help="simulated seconds per trial (shortcut for --set horizon=S)")
    ap.add_argument(
        "--storage",
        metavar="URL",
        help="Optuna storage URL (default sqlite:///DIR/study.db); the same URL on several machines runs one study",
    )
    ap.add_argument("--study", metavar="NAME", help="study name in the storage (default: the scenario's name)")
    ap.add_argument("--seed", default=None, metavar="N", help="sampler seed (worker k uses N + k)")
    hs.add_options(
        ap,
        workers_default="1",
        workers_help="Dask worker processes on this machine, sharing the storage (default 1)",
        resume_help="go on with the study in a non-empty --out (its study.db, or the --storage study) until it "
        "holds --trials trials; the same problem only",
        scheduler=False,
    )
    return ap


def offline_scenario(args, runs):
    """(scenario, its --set list with --horizon's entry) of an offline tool's arguments; BlfError
    for a real-time scenario (*runs*: what the tool runs, for the message)."""
    from blf_core.scenario.config import load_scenario
    from blf_core.scenario.timing import refuse_ignored
    from blf_core.tools.cli import horizon_set

    sets = list(args.set) + ([horizon_set(args.horizon)] if args.horizon is not None else [])
    scn = load_scenario(args.scenario, sets)
    refuse_ignored(sets, scn.timing)
    if scn.timing.mode == "realtime":
        raise BlfError(
            f"timing.mode: realtime runs only as ROS processes (blf-launch); {runs} run offline: lockstep or async"
        )
    return scn, sets


def rotor_limit(text, scn):
    """The per-rotor thrust limit of ``--max-rotor-thrust`` *text*, N (None: the smallest of the
    scenario's ``params.max_rotor_thrust``, by default twice the hover thrust m g / 4); BlfError
    unless it holds the hover thrust of the heaviest agent."""
    from blf_core.params import G

    hover = max(p.mass for p in scn.params) * G / 4
    if text is None:
        return min(p.rotor_limit for p in scn.params)
    try:
        max_rotor = float(text)
    except ValueError:
        raise BlfError(f"--max-rotor-thrust: {text!r} is not a number of N") from None
    if not max_rotor > hover:
        raise BlfError(f"--max-rotor-thrust: {max_rotor} N does not hold the hover thrust {hover:.4g} N per rotor")
    return max_rotor


def _settings(args):
    scn, sets = offline_scenario(args, "blf-tune's trials")
    objectives = [o.strip() for o in args.objectives.split(",") if o.strip()]
    bad = [o for o in objectives if o not in OBJECTIVES] or (len(set(objectives)) != len(objectives) and ["twice"])
    if not objectives or bad:
        raise BlfError(
            f"--objectives {args.objectives!r}: a comma-separated list of distinct names from {', '.join(OBJECTIVES)}"
        )
    try:
        safety = float(args.safety)
    except ValueError:
        raise BlfError(f"--safety: {args.safety!r} is not a number") from None
    if not 0 <= safety < 1:
        raise BlfError(f"--safety: {safety} is not in [0, 1)")
    max_rotor = rotor_limit(args.max_rotor_thrust, scn)
    robust, robust_seeds = list(args.robust), parse_int(args.robust_seeds, "--robust-seeds", 1, MAX_ROBUST_SEEDS)
    for entry in robust:
        key = entry.partition("=")[0].strip()
        if "=" not in entry or not key:
            raise BlfError(f"--robust {entry!r}: expected KEY=VALUE (a scenario entry, as --set takes)")
        if key.split(".")[0] == "gains":
            raise BlfError(
                f"--robust {entry!r}: the gains are what the trials search; --robust sets the "
                "conditions they must hold under (timing.*, initial.*, params.*)"
            )
    if not robust:
        robust_seeds = 0
    else:
        from blf_core.scenario.config import load_scenario
        from blf_core.scenario.timing import refuse_ignored

        try:
            rob = load_scenario(args.scenario, sets + robust + ["timing.seed=0"])
        except BlfError as exc:
            raise BlfError(f"--robust {' '.join(robust)}: {exc}") from None
        refuse_ignored(robust, rob.timing, "--robust")
        if rob.timing.mode == "realtime":
            raise BlfError(
                "--robust timing.mode=realtime: realtime runs only as ROS processes (blf-launch); "
                "blf-tune's trials run offline: lockstep or async"
            )
    seed = None if args.seed is None else parse_int(args.seed, "--seed", 0, hs.MAX_SEED)
    out = pathlib.Path(args.out)
    return scn, {
        "scenario": str(pathlib.Path(args.scenario).resolve()),
        "sets": sets,
        "space": search_space(scn.gains, args.range),
        "objectives": objectives,
        "safety": safety,
        "max_rotor": max_rotor,
        "robust": robust,
        "robust_seeds": robust_seeds,
        "sampler": args.sampler,
        "seed": seed,
        "storage": args.storage or f"sqlite:///{(out / 'study.db').resolve()}",
        "study": args.study or scn.name,
    }


def _check_resume(study, settings):
    """A study resumed must search the same problem."""
    same = ("scenario", "sets", "space", "objectives", "safety", "max_rotor", "robust", "robust_seeds")
    held = study.user_attrs.get("settings")
    mine = json.loads(json.dumps({k: settings[k] for k in same}))
    if held is None:
        study.set_user_attr("settings", mine)
        return
    unset = {"robust": [], "robust_seeds": 0}  # a study from before --robust had none
    diff = [k for k in same if held.get(k, unset.get(k)) != mine[k]]
    if diff:
        raise BlfError(
            f"study {settings['study']!r} in {settings['storage']} was started with other "
            f"{', '.join(diff)}: {', '.join(f'{k} = {held.get(k)!r}' for k in diff)} (give another --study "
            "or --out)"
        )


def _prepare(args):
    """Validate the arguments, create the output directory and open (or resume) the study.

    Returns (n_trials, workers, scenario, settings, out, study); BlfError for bad input.
    """
    n_trials = parse_int(args.trials, "--trials", 1, hs.MAX_JOBS)
    workers = hs.workers_of(args)
    scn, settings = _settings(args)
    busy = pathlib.Path(args.out).is_dir() and any(pathlib.Path(args.out).iterdir())
    if args.resume and busy and args.storage is None and not (pathlib.Path(args.out) / "study.db").exists():
        raise BlfError(f"--resume: {args.out} holds no study.db (not a blf-tune study; --force starts afresh)")
    if args.storage is not None:
        check_storage(args.storage)
    out, _ = hs.claim_out(args.out, resume=args.resume, force=args.force, outputs=OUTPUTS, holds="study")
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        study = open_study(settings, create=True)
    except Exception as exc:  # noqa: BLE001 (a bad URL, an unreachable database, other directions)
        raise BlfError(
            f"study {settings['study']!r} in {settings['storage']}: "
            f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
        ) from None
    _check_resume(study, settings)
    return n_trials, workers, scn, settings, out, study


def _run_workers(study, settings, scn, n_trials, workers, no_progress):
    """Run the study on *workers* Dask worker processes (harness.run_jobs) until it holds
    *n_trials* finished trials, with a progress bar on stderr (none with *no_progress*); the
    trials' scratch directory is removed at the end, a Ctrl-C or SIGTERM stops the workers.

    Returns (harness.Ran, perf_counter at the start).
    """
    scratch = tempfile.mkdtemp(prefix="blf-tune-")
    settings["scratch"] = scratch
    have = len(finished(study))
    bar = hs.progress(n_trials, "trial", f"{scn.name} tune", no_progress, initial=min(have, n_trials))
    last = [0.0]

    def tick():
        if time.monotonic() - last[0] >= 0.5:
            last[0] = time.monotonic()
            bar.update(max(0, min(len(finished(study)), n_trials) - bar.n))

    todo = max(0, n_trials - have)
    shares = [todo // workers + (1 if k < todo % workers else 0) for k in range(workers)]
    jobs = [(settings, n_trials, shares[k], k) for k in range(workers) if shares[k]]
    t0 = time.perf_counter()
    try:
        ran = hs.run_jobs(
            worker, jobs, workers=max(1, len(jobs)), on_result=lambda j, r: None, tick=tick, in_process=False
        )
        last[0] = 0.0
        tick()
    finally:
        bar.close()
        shutil.rmtree(scratch, ignore_errors=True)
    return ran, t0


def _write_outputs(out, study, settings, scn, argv, interrupted, t0):
    """Write trials.csv, best.yaml (when a trial is feasible), pareto.png and summary.json into
    *out*; *argv*: the command's arguments, for best.yaml. Returns (summary, best trial or None).
    """
    trials = study.get_trials(deepcopy=False)
    write_trials(out / "trials.csv", trials, settings["space"])
    best = best_trial(trials, settings["objectives"])
    command = " ".join(["blf-tune"] + [a for a in argv])
    if best is not None:
        write_best(out / "best.yaml", settings, best, command)
    pareto_figure(out / "pareto.png", trials, settings["objectives"], f"{scn.name}: {len(trials)} trials")
    front = pareto_front(trials, settings["objectives"])
    summary = {
        "study": settings["study"],
        "storage": settings["storage"],
        "trials": len(trials),
        "complete": sum(t.state.name == "COMPLETE" for t in trials),
        "feasible": sum(feasible(t) for t in trials),
        "objectives": settings["objectives"],
        "space": {k: list(v) for k, v in settings["space"].items()},
        "safety": settings["safety"],
        "max_rotor_thrust_N": settings["max_rotor"],
        "robust": {"overrides": settings["robust"], "seeds": settings["robust_seeds"]},
        "wall_s": time.perf_counter() - t0,
        "best": None
        if best is None
        else {
            "number": best.number,
            "params": best.params,
            "objectives": best.user_attrs["objectives"],
            "metrics": best.user_attrs["metrics"],
        },
        "pareto_front": [
            {"number": t.number, "params": t.params, "objectives": t.user_attrs["objectives"]} for t in front
        ],
        "interrupted": interrupted,
    }
    hs.write_text(out / "summary.json", json.dumps(summary, indent=2, default=float) + "\n")
    return summary, best


def _report(prog, summary, best, settings, out, failed):
    """Print the study's outcome: trials, the best feasible one, the workers that failed (stderr)."""
    print(f"{prog}: {summary['trials']} trials ({summary['feasible']} feasible) in {settings['storage']}")
    if best is None:
        print(f"{prog}: no feasible trial: no best.yaml (the constraints in trials.csv say which failed)")
    else:
        met = best.user_attrs["metrics"]
        st = met["settling_s"]
        settled = f"settling {st:.3g} s" if math.isfinite(st) else "not settled"
        rob = (
            (
                f"; {met['robust_completed']} of {settings['robust_seeds']} --robust runs completed, smallest "
                f"margin {met['robust_min_margin_fraction']:.3g}"
            )
            if settings["robust"]
            else ""
        )
        print(
            f"{prog}: best trial {best.number}: {settled}, steady-state {met['steady_state_m']:.3g} m, smallest "
            f"margin {met['min_margin_fraction']:.3g} of its barrier{rob} -> {out / 'best.yaml'}"
        )
    for _job, exc in failed:
        print(f"{prog}: error: a worker raised {type(exc).__name__}: {exc}", file=sys.stderr)
    if failed:
        print(
            f"{prog}: error: {len(failed)} worker(s) failed (their trials are missing); the files hold the "
            "trials that finished",
            file=sys.stderr,
        )


def main(argv=None):
    """``blf-tune``: validate, run the study, write the outputs; returns the exit code."""
    argv = sys.argv[1:] if argv is None else argv
    args = _parser().parse_args(argv)
    prog = "blf-tune"
    try:
        n_trials, workers, scn, settings, out, study = _prepare(args)
    except BlfError as exc:
        return hs.fail(prog, exc)
    ran, t0 = _run_workers(study, settings, scn, n_trials, workers, args.no_progress)
    interrupted, failed = ran.interrupted, ran.errors
    summary, best = _write_outputs(out, study, settings, scn, argv, interrupted, t0)
    _report(prog, summary, best, settings, out, failed)
    if interrupted:
        print(f"{prog}: interrupted: the finished trials are kept; --resume goes on", file=sys.stderr)
    return EXIT_INTERRUPTED if interrupted or failed else EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
