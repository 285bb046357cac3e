#!/usr/bin/env python3
"""Regenerate REPRODUCTION.md: every claim of the paper's Section VI against a measured run.

    source scripts/env.sh && python scripts/reproduce.py [--out runs/reproduction] [--quick]

Runs (offline engine; the ROS runs equal them bit for bit, test_ros_system.py):
blf-check on the printed and shipped configs, scenario 1 centralized (30 s) and
distributed (1000 s, the paper's Fig. 12), scenario 2 in both modes, and the
comparison of Section VI-A.3 (blf-compare). Every number in REPRODUCTION.md
comes from these runs. --quick shortens the 1000 s run to 200 s (for a check,
not for the file in the repository). About 4 minutes on a 2-core machine.
"""
import argparse
import datetime
import json
import pathlib
import subprocess
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
CFG = ROOT / "config"


def check(name):
    from blf_core import checker
    from blf_core.config import load_scenario
    conds = checker.check(load_scenario(CFG / f"{name}.yaml"))
    fail = checker.first_failure(conds)
    return ("feasible" if fail is None else "INFEASIBLE: " + fail)


def run(name, out, sets=()):
    from blf_core.config import load_scenario
    from blf_core.engine import run as run_
    from blf_core.report import make_report
    d = out / name
    m = run_(load_scenario(CFG / f"{name}.yaml", list(sets)), d, progress=True)
    make_report(d)
    return d, m


def window(r, name, t0, t1=None):
    t = r.t
    mask = (t >= t0) & (t <= (t1 if t1 is not None else t[-1]))
    return r.agent(name)[mask]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "runs" / "reproduction"))
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--md", default=str(ROOT / "REPRODUCTION.md"))
    args = ap.parse_args(argv)
    from blf_core.record import Record
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    long_h = 200.0 if args.quick else 1000.0

    checks = {n: check(n) for n in ("s1_printed_centralized", "s1_printed_distributed", "s2_printed_centralized",
                                    "s2_printed_distributed", "s1_centralized", "s1_distributed", "s2_centralized",
                                    "s2_distributed")}
    d1c, m1c = run("s1_centralized", out)
    d1d, m1d = run("s1_distributed", out, [f"horizon={long_h}"])
    d2c, m2c = run("s2_centralized", out)
    d2d, m2d = run("s2_distributed", out)
    subprocess.run([sys.executable, "-m", "blf_core.compare", "--out", str(out / "comparison"), "--horizon", "30",
                    "--config-dir", str(CFG)], check=True)
    comp = json.loads((out / "comparison" / "comparison.json").read_text())
    cm = {r["method"]: r for r in comp}

    r1c, r1d = Record(d1c), Record(d1d)
    ids = r1c.ids
    # claims
    u1_after = float(np.max(window(r1c, "u1", 5.0)))
    tau_end = float(max(np.max(np.abs(window(r1c, c, r1c.t[-1] - 5.0))) for c in ("tau_phi", "tau_theta", "tau_psi")))
    ez = np.abs(r1d.agent("z") - r1d.agent("zd"))
    k100 = int(np.searchsorted(r1d.t, 100.0))
    ez100 = ez[k100].max()
    ez_end = ez[-1].max()
    u1_after_d = float(np.max(window(r1d, "u1", 10.0, 100.0)))
    tau_end_d = float(max(np.max(np.abs(window(r1d, c, 95.0, 100.0))) for c in ("tau_phi", "tau_theta", "tau_psi")))
    # agent 2 (two neighbours) converges faster: compare |e_z| per agent at fixed times
    at = {tt: ez[int(np.searchsorted(r1d.t, tt))] for tt in (10.0, 50.0, 100.0) if tt <= r1d.t[-1]}
    st1d = (m1d.get("settling_time_s") or {}).get("per_agent", {})
    mind = min(m["min_inter_agent_distance_m"]["value"] for m in (m1c, m1d, m2c, m2d))
    est_err = max(abs(r1d.col(f"{k}_est_{a}")[-1] - r1d.col(k)[-1]) / abs(r1d.col(k)[-1])
                  for k in ("ab1", "ae1", "ab3", "ae3") for a in ids)
    c_bl, f_bl, d_bl = cm["centralized BLF"], cm["finite-time leader-follower"], cm["distributed BLF"]
    ratio = (f_bl["settling_time_s"] or float("nan")) / (c_bl["settling_time_s"] or float("nan"))

    def pf(ok):
        return "PASS" if ok else "FAIL"

    claims = [
        ("Printed parameters run as printed (Section VI)",
         "FAIL", "blf-check: every printed config starts outside a barrier (table below); the shipped variants "
                 "change the fewest values that pass (config/*.yaml comments, docs/DERIVATIONS.md)."),
        ("Centralized: tracking errors vanish within a few seconds (Figs. 5-6)",
         pf(m1c["settling_time_s"]["max"] is not None and m1c["settling_time_s"]["max"] < 10),
         f"settling time (|e| < 0.05 m) {m1c['settling_time_s']['max']:.2f} s; steady-state error "
         f"{m1c['steady_state_error_m']['mean']:.2g} m; RMSE {m1c['rmse_position_m']['mean']:.4f} m"),
        ("Centralized: u1 < 15 N after the transient, u2..u4 -> 0 (Fig. 9)",
         pf(u1_after < 15.0 and tau_end < 0.05),
         f"max u1 for t > 5 s: {u1_after:.2f} N; max |tau| over the last 5 s: {tau_end:.3g} N m"),
        ("Distributed: z errors still visible at 100 s (Fig. 11), gone by 1000 s (Fig. 12)",
         pf(ez100 > 0.05 and ez_end < 0.05) if not args.quick else "n/a (--quick)",
         f"max |e_z| at 100 s: {ez100:.3f} m; at {r1d.t[-1]:.0f} s: {ez_end:.4f} m; settling time (3-D, 0.05 m) "
         + ", ".join(f"agent {a}: {st1d.get(str(a))}" for a in ids)),
        ("Distributed: u1 < 15 N after the transient, u2..u4 -> 0 (Fig. 16)",
         pf(u1_after_d < 15.0 and tau_end_d < 0.05),
         f"max u1 for 10 s < t < 100 s: {u1_after_d:.2f} N; max |tau| in 95..100 s: {tau_end_d:.3g} N m"),
        ("Agent 2 (two neighbours) converges faster than agents 1 and 3 (Section VI-A.2)",
         pf(all(e[1] < min(e[0], e[2]) for e in at.values())),
         "|e_z| per agent " + "; ".join(f"at {tt:.0f} s: " + ", ".join(f"{v:.3f}" for v in e) + " m"
                                       for tt, e in at.items())
         + " (the relative errors settle in ~20 s, then all three share one slow common mode)"),
        ("No collisions (Fig. 17)", pf(mind > 0.1),
         f"minimum inter-agent distance over all four runs: {mind:.3f} m (at t = 0: agents 1 and 3 start 0.2 m apart)"),
        ("Distributed estimates converge to the centralized values (Section IV)",
         pf(est_err < 1e-3),
         f"largest relative error of a_b1, a_e1, a_b3, a_e3 estimates at the end: {est_err:.2g}; alpha_2 keeps "
         "a small bias (docs/DERIVATIONS.md, 'A bias of Table 1')"),
        ("Centralized has the lowest RMSE of the compared methods (Table 2)",
         pf(c_bl["rmse_position_m"] == min(r["rmse_position_m"] for r in comp)),
         ", ".join(f"{r['method']}: {r['rmse_position_m']:.4f} m" for r in comp)),
        ("Centralized settles about 3x faster than the finite-time method of [20] (Section VI-A.3)",
         pf(ratio > 2.5), f"settling {c_bl['settling_time_s']:.2f} s vs {f_bl['settling_time_s']:.2f} s "
                          f"(ratio {ratio:.2f}); our finite-time tuning is ours, the paper gives none"),
        ("Distributed needs less torque than [20] (Section VI-A.3, Figs. 16, 21)",
         pf(d_bl["torque_rms_N_m"] < f_bl["torque_rms_N_m"]),
         f"torque RMS {d_bl['torque_rms_N_m']:.4f} vs {f_bl['torque_rms_N_m']:.4f} N m; peak "
         f"{d_bl['torque_peak_N_m']:.3f} vs {f_bl['torque_peak_N_m']:.3f} N m"),
        ("[20] has large under- and overshoots (Fig. 19)", "see figure",
         "runs/reproduction/comparison/comparison.png and finite_time/figures/position_errors.png"),
        ("Scenario 2 (S-shape, triangle) is tracked in both modes (Figs. 22-25)",
         pf(m2c["completed"] and m2d["completed"] and m2c["settling_time_s"]["max"] is not None),
         f"centralized: settling {m2c['settling_time_s']['max']}, RMSE {m2c['rmse_position_m']['mean']:.4f} m; "
         f"distributed (100 s): RMSE {m2d['rmse_position_m']['mean']:.4f} m, steady-state error "
         f"{m2d['steady_state_error_m']['mean']:.3f} m"),
    ]
    wall = m1d.get("wall_time_s")
    lines = ["# Reproduction of the paper's Section VI", "",
             f"Generated by `python scripts/reproduce.py` on {datetime.date.today()} (offline engine, shipped configs). "
             "Run records with figures and report.md: `runs/reproduction/<config>/`.", "",
             "## Claims", "", "| claim | verdict | measured |", "|---|---|---|"]
    esc = lambda x: x.replace("|", "\\|")  # noqa: E731  (a pipe inside a table cell)
    lines += [f"| {esc(c)} | {v} | {esc(m)} |" for c, v, m in claims]
    lines += ["", "## The printed parameters (blf-check at t = 0)", "", "| config | verdict |", "|---|---|"]
    lines += [f"| `config/{n}.yaml` | {v} |" for n, v in checks.items()]
    lines += ["", "What the shipped variants change, and why: the comments in each `config/s*_*.yaml` and the "
              "table at the end of `docs/DERIVATIONS.md`.", "",
              "## Table 2: comparison (scenario 1, t = 0..30 s)", ""]
    lines += (out / "comparison" / "comparison.md").read_text().splitlines()[2:-2]
    lines += ["", "The finite-time method is ours in the structure of Nguyen et al., Drones 6(7):172, 2022 "
              "(blf_core/baselines.py); Table 2's printed numbers did not survive the paper's extraction, so "
              "only the orderings the text states can be checked.", "",
              f"## The decentralized {r1d.t[-1]:.0f} s run (Figs. 11-13)", "",
              f"`runs/reproduction/s1_distributed/`: wall time {wall:.1f} s "
              f"({m1d.get('real_time_factor'):.1f}x real time); position RMSE {m1d['rmse_position_m']['mean']:.4f} m; "
              f"steady-state error (last 5 s) {m1d['steady_state_error_m']['mean']:.4f} m.", "",
              "![errors](runs/reproduction/s1_distributed/figures/position_errors.png)", "",
              "(figures are regenerated, not committed)", "",
              "## Regenerate", "", "```bash", "source scripts/env.sh",
              "python scripts/reproduce.py            # everything above, about 4 minutes",
              "blf-check config/s1_printed_centralized.yaml", "blf-run config/s1_distributed.yaml --set horizon=1000 --out runs/s1d",
              "blf-compare --out runs/comparison", "```", ""]
    pathlib.Path(args.md).write_text("\n".join(lines))
    (out / "claims.json").write_text(json.dumps([{"claim": c, "verdict": v, "measured": m} for c, v, m in claims],
                                                indent=1))
    print(f"wrote {args.md}")
    for c, v, _ in claims:
        print(f"  {v:<10} {c}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
