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
    from blf_core.control import checker
    from blf_core.scenario.config import load_scenario

    conds = checker.check(load_scenario(CFG / f"{name}.yaml"))
    fail = checker.first_failure(conds)
    return "feasible" if fail is None else "INFEASIBLE: " + fail


def run(name, out, sets=()):
    from blf_core.scenario.config import load_scenario
    from blf_core.engine import run as run_
    from blf_core.tools.report import make_report

    d = out / name
    m = run_(load_scenario(CFG / f"{name}.yaml", list(sets)), d, progress=True)
    make_report(d)
    return d, m


def window(r, name, t0, t1=None):
    t = r.t
    mask = (t >= t0) & (t <= (t1 if t1 is not None else t[-1]))
    return r.agent(name)[mask]


TUNED = ["gains.kb5=0.45", "gains.k1=1.0e-2", "gains.k3=1.0e-2", "gains.k2=5.0"]
"""Gains of scenario 1 (distributed) that converge in about 10 s with room in every barrier (by hand;
blf-tune is to find such gains): the maps below use them, the file's own gains start barely inside."""
HOST_NOISE = [
    "timing.state_delay=normal:0.002,0.001",
    "timing.control_delay=normal:0.002,0.001",
    "timing.jitter=0.0006",
]
"""The timing noise of the real-time ROS swarm on one host (docs/PERFORMANCE.md: delivery about
2-4 ms, tick lateness about 1 ms)."""


def robustness(out, name, extra):
    """blf-robustness on scenario 1 (distributed, TUNED, 30 s); its summary.json."""
    d = out / name
    if d.exists():
        import shutil

        shutil.rmtree(d)
    cmd = [
        sys.executable,
        "-m",
        "blf_core.studies.robustness",
        str(CFG / "s1_distributed.yaml"),
        "--out",
        str(d),
        "--horizon",
        "30",
        "--seeds",
        "3",
        "--no-progress",
    ]
    for x in TUNED + extra:
        cmd += ["--set", x]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return json.loads((d / "summary.json").read_text())


def robustness_lines(ideal, noisy):
    """REPRODUCTION.md's section on delay and loss: what the guarantees cover, and the two maps."""

    def cell(row):
        held = row["completed"] == row["runs"]
        return f"{row['completed']}/{row['runs']}" + ("" if held else " ✗")

    def table(summary):
        rows = summary["table"]
        delays = sorted({r["delay_ms"] for r in rows})
        losses = sorted({r["loss_pct"] for r in rows})
        at = {(r["delay_ms"], r["loss_pct"]): r for r in rows}
        out = ["| delay \\ loss | " + " | ".join(f"{l:g} %" for l in losses) + " |", "|---|" + "---|" * len(losses)]
        for d in delays:
            out.append(f"| {d:g} ms | " + " | ".join(cell(at[(d, l)]) for l in losses) + " |")
        largest = summary["largest_delay_all_barriers_held"]
        out += [
            "",
            "Largest delay at which every run held every barrier: "
            + "; ".join(
                f"loss {r['loss_pct']:g} %: "
                + ("none" if r["largest_delay_ms"] is None else f"{r['largest_delay_ms']:g} ms")
                for r in largest
            )
            + ".",
        ]
        return out

    lines = [
        "## Under delay and loss (beyond Section VI)",
        "",
        "What the paper proves: Theorems 1-2 and Section V bound the errors inside the barriers for the "
        "continuous-time closed loop, with every agent's consensus states exchanged instantly and "
        "exactly. Nothing in them covers a sampled law on separate clocks, a delayed or lost message, or "
        "the high-pass filters' invariant (the sum of the q states stays 0 only when both ends of an "
        "edge exchange the same values at the same time; docs/DERIVATIONS.md, \"Asynchronous timing\"). "
        "So the barrier guarantee is an empirical question once the links are real: the maps below "
        "answer it for scenario 1 (distributed), agents on their own clocks (`blf-run --timing async`, "
        "random phases, 1 ms physics step), every consensus link delayed by a fixed one-way delay and "
        "losing messages independently, 3 seeds per cell, 30 s; a cell counts the runs that held every "
        "barrier to the end (✗: at least one crossed). The gains are "
        + ", ".join(f"`{x}`" for x in TUNED)
        + " (the shipped file's gains start barely inside the attitude barrier and cross it at the first "
        "fault).",
        "",
        "**Ideal host** (no other timing noise):",
        "",
    ]
    lines += table(ideal)
    lines += [
        "",
        "**With the timing noise of the ROS real-time swarm on this host** (state and control links "
        "normal(2 ms, 1 ms), tick lateness 0.6 ms: " + ", ".join(f"`{x}`" for x in HOST_NOISE) + "):",
        "",
    ]
    lines += table(noisy)
    lines += [
        "",
        "What crosses: with pure delay from 100 ms on the formation barrier a_e3 (its true margin "
        "starts at ke3^2, the tightest of the run) or the attitude barrier a_b5; with loss and with host "
        "noise the attitude barrier. The law's (45) and (49) differentiate the desired attitude twice "
        "(backward differences), so a jump in the neighbours' data becomes a torque spike: a command "
        "filter there is the known remedy, not implemented. A few points of the map are confirmed on "
        "the ROS real-time swarm with the faults injected by the relay (test_realtime.py and "
        "docs/PERFORMANCE.md): the noisy map is the one it follows.",
        "",
        "Figures: `runs/reproduction/robustness_ideal/figures/`, `runs/reproduction/robustness_noise/"
        "figures/` (regenerated, not committed).",
        "",
    ]
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "runs" / "reproduction"))
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--md", default=str(ROOT / "REPRODUCTION.md"))
    args = ap.parse_args(argv)
    from blf_core.record.store import Record

    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    long_h = 200.0 if args.quick else 1000.0

    checks = {
        n: check(n)
        for n in (
            "s1_printed_centralized",
            "s1_printed_distributed",
            "s2_printed_centralized",
            "s2_printed_distributed",
            "s1_centralized",
            "s1_distributed",
            "s2_centralized",
            "s2_distributed",
        )
    }
    d1c, m1c = run("s1_centralized", out)
    d1d, m1d = run("s1_distributed", out, [f"horizon={long_h}"])
    d2c, m2c = run("s2_centralized", out)
    d2d, m2d = run("s2_distributed", out)
    subprocess.run(
        [
            sys.executable,
            "-m",
            "blf_core.tools.compare",
            "--out",
            str(out / "comparison"),
            "--horizon",
            "30",
            "--config-dir",
            str(CFG),
        ],
        check=True,
    )
    comp = json.loads((out / "comparison" / "comparison.json").read_text())
    ideal = robustness(out, "robustness_ideal", [])
    noisy = robustness(out, "robustness_noise", HOST_NOISE)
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
    est_err = max(
        abs(r1d.col(f"{k}_est_{a}")[-1] - r1d.col(k)[-1]) / abs(r1d.col(k)[-1])
        for k in ("ab1", "ae1", "ab3", "ae3")
        for a in ids
    )
    c_bl, f_bl, d_bl = cm["centralized BLF"], cm["finite-time leader-follower"], cm["distributed BLF"]
    ratio = (f_bl["settling_time_s"] or float("nan")) / (c_bl["settling_time_s"] or float("nan"))

    def pf(ok):
        return "PASS" if ok else "FAIL"

    claims = [
        (
            "Printed parameters run as printed (Section VI)",
            "FAIL",
            "blf-check: every printed config starts outside a barrier (table below); the shipped variants "
            "change the fewest values that pass (config/*.yaml comments, docs/DERIVATIONS.md).",
        ),
        (
            "Centralized: tracking errors vanish within a few seconds (Figs. 5-6)",
            pf(m1c["settling_time_s"]["max"] is not None and m1c["settling_time_s"]["max"] < 10),
            f"settling time (|e| < 0.05 m) {m1c['settling_time_s']['max']:.2f} s; steady-state error "
            f"{m1c['steady_state_error_m']['mean']:.2g} m; RMSE {m1c['rmse_position_m']['mean']:.4f} m",
        ),
        (
            "Centralized: u1 < 15 N after the transient, u2..u4 -> 0 (Fig. 9)",
            pf(u1_after < 15.0 and tau_end < 0.05),
            f"max u1 for t > 5 s: {u1_after:.2f} N; max |tau| over the last 5 s: {tau_end:.3g} N m",
        ),
        (
            "Distributed: z errors still visible at 100 s (Fig. 11), gone by 1000 s (Fig. 12)",
            pf(ez100 > 0.05 and ez_end < 0.05) if not args.quick else "n/a (--quick)",
            f"max |e_z| at 100 s: {ez100:.3f} m; at {r1d.t[-1]:.0f} s: {ez_end:.4f} m; settling time (3-D, 0.05 m) "
            + ", ".join(f"agent {a}: {st1d.get(str(a))}" for a in ids),
        ),
        (
            "Distributed: u1 < 15 N after the transient, u2..u4 -> 0 (Fig. 16)",
            pf(u1_after_d < 15.0 and tau_end_d < 0.05),
            f"max u1 for 10 s < t < 100 s: {u1_after_d:.2f} N; max |tau| in 95..100 s: {tau_end_d:.3g} N m",
        ),
        (
            "Agent 2 (two neighbours) converges faster than agents 1 and 3 (Section VI-A.2)",
            pf(all(e[1] < min(e[0], e[2]) for e in at.values())),
            "|e_z| per agent "
            + "; ".join(f"at {tt:.0f} s: " + ", ".join(f"{v:.3f}" for v in e) + " m" for tt, e in at.items())
            + " (the relative errors settle in ~20 s, then all three share one slow common mode)",
        ),
        (
            "No collisions (Fig. 17)",
            pf(mind > 0.1),
            f"minimum inter-agent distance over all four runs: {mind:.3f} m "
            "(at t = 0: agents 1 and 3 start 0.2 m apart)",
        ),
        (
            "Distributed estimates converge to the centralized values (Section IV)",
            pf(est_err < 1e-3),
            f"largest relative error of a_b1, a_e1, a_b3, a_e3 estimates at the end: {est_err:.2g}; alpha_2 keeps "
            "a small bias in the printed form, removed by `consensus.row_inputs: sum_preserving` (docs/DERIVATIONS.md, "
            "'A bias of Table 1')",
        ),
        (
            "Centralized has the lowest RMSE of the compared methods (Table 2)",
            pf(c_bl["rmse_position_m"] == min(r["rmse_position_m"] for r in comp)),
            ", ".join(f"{r['method']}: {r['rmse_position_m']:.4f} m" for r in comp),
        ),
        (
            "Centralized settles about 3x faster than the finite-time method of [20] (Section VI-A.3)",
            pf(ratio > 2.5),
            f"settling {c_bl['settling_time_s']:.2f} s vs {f_bl['settling_time_s']:.2f} s "
            f"(ratio {ratio:.2f}); our finite-time tuning is ours, the paper gives none",
        ),
        (
            "Distributed needs less torque than [20] (Section VI-A.3, Figs. 16, 21)",
            pf(d_bl["torque_rms_N_m"] < f_bl["torque_rms_N_m"]),
            f"torque RMS {d_bl['torque_rms_N_m']:.4f} vs {f_bl['torque_rms_N_m']:.4f} N m; peak "
            f"{d_bl['torque_peak_N_m']:.3f} vs {f_bl['torque_peak_N_m']:.3f} N m",
        ),
        (
            "[20] has large under- and overshoots (Fig. 19)",
            "see figure",
            "runs/reproduction/comparison/comparison.png and finite_time/figures/position_errors.png",
        ),
        (
            "Scenario 2 (S-shape, triangle) is tracked in both modes (Figs. 22-25)",
            pf(m2c["completed"] and m2d["completed"] and m2c["settling_time_s"]["max"] is not None),
            f"centralized: settling {m2c['settling_time_s']['max']}, RMSE {m2c['rmse_position_m']['mean']:.4f} m; "
            f"distributed (100 s): RMSE {m2d['rmse_position_m']['mean']:.4f} m, steady-state error "
            f"{m2d['steady_state_error_m']['mean']:.3f} m",
        ),
    ]
    wall = m1d.get("wall_time_s")
    lines = [
        "# Reproduction of the paper's Section VI",
        "",
        f"Generated by `python scripts/reproduce.py` on {datetime.date.today()} (offline engine, shipped configs). "
        "Run records with figures and report.md: `runs/reproduction/<config>/`.",
        "",
        "## Claims",
        "",
        "| claim | verdict | measured |",
        "|---|---|---|",
    ]
    esc = lambda x: x.replace("|", "\\|")  # noqa: E731  (a pipe inside a table cell)
    lines += [f"| {esc(c)} | {v} | {esc(m)} |" for c, v, m in claims]
    lines += ["", "## The printed parameters (blf-check at t = 0)", "", "| config | verdict |", "|---|---|"]
    lines += [f"| `config/{n}.yaml` | {v} |" for n, v in checks.items()]
    lines += [
        "",
        "What the shipped variants change, and why: the comments in each `config/s*_*.yaml` and the "
        "table at the end of `docs/DERIVATIONS.md`.",
        "",
        "## Table 2: comparison (scenario 1, t = 0..30 s)",
        "",
    ]
    lines += (out / "comparison" / "comparison.md").read_text().splitlines()[2:-2]
    lines += [
        "",
        "The finite-time method is ours in the structure of Nguyen et al., Drones 6(7):172, 2022 "
        "(blf_core/control/baselines.py); Table 2's printed numbers did not survive the paper's extraction, so "
        "only the orderings the text states can be checked.",
        "",
        f"## The decentralized {r1d.t[-1]:.0f} s run (Figs. 11-13)",
        "",
        f"`runs/reproduction/s1_distributed/`: wall time {wall:.1f} s "
        f"({m1d.get('real_time_factor'):.1f}x real time); position RMSE {m1d['rmse_position_m']['mean']:.4f} m; "
        f"steady-state error (last 5 s) {m1d['steady_state_error_m']['mean']:.4f} m.",
        "",
        "![errors](runs/reproduction/s1_distributed/figures/position_errors.png)",
        "",
        "(figures are regenerated, not committed)",
        "",
    ]
    lines += robustness_lines(ideal, noisy)
    lines += [
        "## Regenerate",
        "",
        "```bash",
        "source scripts/env.sh",
        "python scripts/reproduce.py            # everything above, about 5 minutes",
        "blf-check config/s1_printed_centralized.yaml",
        "blf-run config/s1_distributed.yaml --set horizon=1000 --out runs/s1d",
        "blf-compare --out runs/comparison",
        "```",
        "",
    ]
    pathlib.Path(args.md).write_text("\n".join(lines))
    (out / "claims.json").write_text(
        json.dumps([{"claim": c, "verdict": v, "measured": m} for c, v, m in claims], indent=1)
    )
    print(f"wrote {args.md}")
    for c, v, _ in claims:
        print(f"  {v:<10} {c}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
