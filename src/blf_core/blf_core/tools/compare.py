"""``blf-compare``: the comparison of Section VI-A.3 on scenario 1, plus a backstepping baseline.

Runs, from the same initial conditions and over the same horizon:

- centralized BLF  (config/s1_centralized.yaml)
- distributed BLF  (config/s1_distributed.yaml, the paper's distributed gains)
- finite-time leader-follower (blf_core/control/baselines.py, agent 1 leader; attitude gains of s1_centralized)
- backstepping without barriers (the same structure and gains as s1_centralized)

and writes OUT/<method>/ (run records with figures), OUT/comparison.md,
OUT/comparison.json and OUT/comparison.png.
"""

import json
import pathlib
import sys

import numpy as np

from blf_core.errors import ArgumentParser, BlfError

METHODS = [
    ("centralized BLF", "s1_centralized.yaml", "centralized"),
    ("distributed BLF", "s1_distributed.yaml", "distributed"),
    ("finite-time leader-follower", "s1_centralized.yaml", "finite_time"),
    ("backstepping (no barriers)", "s1_centralized.yaml", "backstepping"),
]


def row_of(name, m):
    c = m.get("controls") or {}

    def g(*keys):
        d = m
        for k in keys:
            d = (d or {}).get(k)
        return d

    return {
        "method": name,
        "completed": m["completed"],
        "t_final_s": m["t_final"],
        "rmse_position_m": g("rmse_position_m", "mean"),
        "steady_state_error_m": g("steady_state_error_m", "mean"),
        "settling_time_s": g("settling_time_s", "max"),
        "thrust_steady_N": g("controls", "u1", "steady", "mean"),
        "thrust_peak_N": g("controls", "u1", "peak", "mean"),
        "torque_rms_N_m": g("torque_norm_N_m", "rms", "mean"),
        "torque_peak_N_m": g("torque_norm_N_m", "peak", "mean"),
        "torque_effort_N2m2s": sum(
            (c.get(k, {}).get("effort", {}).get("mean") or 0.0) for k in ("tau_phi", "tau_theta", "tau_psi")
        ),
        "min_distance_m": g("min_inter_agent_distance_m", "value"),
    }


def fmt(v):
    if v is None:
        return "not settled"
    if isinstance(v, bool):
        return "yes" if v else "NO"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _parser():
    ap = ArgumentParser(
        prog="blf-compare",
        description="The comparison of Section VI-A.3 on scenario 1: centralized BLF, distributed BLF, "
        "finite-time leader-follower and backstepping without barriers, run offline from the same "
        "initial conditions over the same horizon.",
        epilog="Writes OUT/<method>/ (run records with figures), OUT/comparison.md, OUT/comparison.json and "
        "OUT/comparison.png. Exit codes: 0 comparison written; 2 bad input (a missing or bad "
        "scenario file).",
    )
    ap.add_argument(
        "--out",
        default="runs/comparison",
        metavar="DIR",
        help="output directory: one run record per method and the comparison files (a previous "
        "comparison there is overwritten; default runs/comparison)",
    )
    ap.add_argument(
        "--horizon",
        type=float,
        default=30.0,
        metavar="S",
        help="simulated seconds, the same for every method (default 30)",
    )
    ap.add_argument(
        "--config-dir",
        default=None,
        metavar="DIR",
        help="where the s1_*.yaml live (default: the repo's config/, from BLF_SWARM_ROOT, else ./config)",
    )
    return ap


def _write_tables(rows, horizon, out):
    """OUT/comparison.md (one row per method, means over the agents) and OUT/comparison.json."""
    cols = [
        ("method", "method"),
        ("completed", "completed"),
        ("rmse_position_m", "RMSE [m]"),
        ("steady_state_error_m", "steady-state error [m]"),
        ("settling_time_s", "settling time [s]"),
        ("thrust_steady_N", "thrust steady [N]"),
        ("thrust_peak_N", "thrust peak [N]"),
        ("torque_rms_N_m", "torque RMS [N m]"),
        ("torque_peak_N_m", "torque peak [N m]"),
        ("torque_effort_N2m2s", "torque effort [N^2 m^2 s]"),
        ("min_distance_m", "min distance [m]"),
    ]
    lines = [
        f"# Comparison on scenario 1 (t = 0..{horizon} s, same initial conditions)",
        "",
        "Means over the agents. Steady state: last 5 s; settling: abs(e) < 0.05 m for good; torque: "
        "norm of (tau_phi, tau_theta, tau_psi).",
        "",
        "| " + " | ".join(c[1] for c in cols) + " |",
        "|" + "---|" * len(cols),
    ]
    for r in rows:
        lines.append("| " + " | ".join(fmt(r[k]) for k, _ in cols) + " |")
    lines += ["", "![comparison](comparison.png)", ""]
    (out / "comparison.md").write_text("\n".join(lines) + "\n")
    (out / "comparison.json").write_text(json.dumps(rows, indent=1))


def main(argv=None):
    args = _parser().parse_args(argv)
    from blf_core.scenario.config import load_scenario
    from blf_core.engine import run
    from blf_core.record.store import Record
    from blf_core.tools.report import make_report

    if args.config_dir:
        cdir = pathlib.Path(args.config_dir)
    else:  # the repository's config/ (scripts/env.sh sets BLF_SWARM_ROOT), else ./config
        import os

        root = os.environ.get("BLF_SWARM_ROOT")
        cdir = pathlib.Path(root) / "config" if root else pathlib.Path("config")
    out = pathlib.Path(args.out)
    rows, recs = [], {}
    try:
        for name, cfg, mode in METHODS:
            scn = load_scenario(cdir / cfg, [f"horizon={args.horizon}"], mode)
            d = out / mode
            m = run(scn, d, progress=False)
            make_report(d)
            rows.append(row_of(name, m))
            recs[name] = Record(d)
            print(
                f"{name:<30} RMSE {fmt(rows[-1]['rmse_position_m'])} m, settling {fmt(rows[-1]['settling_time_s'])} s",
                flush=True,
            )
    except BlfError as exc:
        print(f"blf-compare: error: {exc}", file=sys.stderr)
        return 2
    _write_tables(rows, args.horizon, out)
    _figure(recs, out / "comparison.png")
    print(f"comparison: {out / 'comparison.md'}")
    return 0


def _figure(recs, path):
    from blf_core.tools.report import pyplot

    plt = pyplot()
    fig, axs = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    for name, r in recs.items():
        e = np.stack([np.sqrt(sum((r.col(f"{c}_{a}") - r.col(f"{c}d_{a}")) ** 2 for c in "xyz")) for a in r.ids])
        tau = np.stack(
            [np.sqrt(sum(r.col(f"{c}_{a}") ** 2 for c in ("tau_phi", "tau_theta", "tau_psi"))) for a in r.ids]
        )
        axs[0].plot(r.t, e.mean(axis=0), lw=1.3, label=name)
        axs[1].plot(r.t, tau.mean(axis=0), lw=1.0, label=name)
    axs[0].set_ylabel("mean |p - p_d| [m]")
    axs[0].set_yscale("log")
    axs[0].grid(alpha=0.3)
    axs[0].legend(fontsize=8)
    axs[0].set_title("position error and torque, scenario 1")
    axs[1].set_ylabel("mean |tau| [N m]")
    axs[1].set_yscale("log")
    axs[1].grid(alpha=0.3)
    axs[1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
