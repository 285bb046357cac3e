#!/usr/bin/env python3
"""Regenerate docs/figures/diagnosis.png: which signal leaves first, per failure class of the
paper form (docs/DERIVATIONS.md, "Why large graphs oscillate" and "The robust form").

    source scripts/env.sh && python scripts/figure_diagnosis.py

Rows: (1) large graphs with small errors: blf-sweep sample 2 (seed 0, N = 30, dt lambda_max =
0.149), the desired roll of the agent that crosses a_b5, its spectrum against omega_f =
sqrt(lambda_max / ke3^2), and blf-check's growth rate against the outcome for samples 0-23;
(2) large initial errors: sample 0 at 45 % of the tightest barrier, the desired and actual
roll over the first 40 ms and the rotor thrusts the law asks for; delay, loss and jitter:
the shipped tuned gains under 10 % loss, 12 ms delay and 2 ms jitter (seed 2), x5d and the
torque before the crossing. About a minute on two cores.
"""

import json
import math
import pathlib
import sys
import tempfile

import numpy as np
import yaml

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src" / "blf_core"))

from blf_core.control.sampled import formation_mode  # noqa: E402
from blf_core.engine import run  # noqa: E402
from blf_core.scenario.config import Scenario, apply_overrides, load_scenario  # noqa: E402
from blf_core.studies.sweep import _base_dir, draw_sample  # noqa: E402
from blf_core.tools.report import pyplot  # noqa: E402

TUNED = ROOT / "config" / "s1_distributed_tuned.yaml"


def sample(k, fill):
    """Scenario mapping of blf-sweep sample k (seed 0, N in 3..30, edge probability 0.2)."""
    base = load_scenario(TUNED, ["horizon=10"])
    raw = yaml.safe_load(TUNED.read_text())
    raw["horizon"] = 10.0
    raw, desc = draw_sample(raw, base, k, 0, (3, 30), fill, 0.2, [])
    return raw, desc, _base_dir(base)


def fly(scn, tmp, name):
    """Run offline; (metrics, columns index, rows)."""
    out = pathlib.Path(tmp) / name
    m = run(scn, out, progress=False, log=lambda s: None)
    cols = {c: i for i, c in enumerate(json.loads((out / "columns.json").read_text()))}
    return m, cols, np.genfromtxt(out / "timeseries.csv", delimiter=",", skip_header=1)


def agent_of(m):
    """The agent id in a stop reason ('agent 9: barrier ...'), or '1'."""
    r = m.get("stop_reason") or ""
    return r.split(":")[0].split()[-1] if r.startswith("agent") else "1"


def large_graph_row(axes, tmp):
    raw, desc, bd = sample(2, (0.001, 0.01))
    scn = Scenario(raw, base_dir=bd)
    m, c, T = fly(scn, tmp, "lg_paper")
    a = agent_of(m)
    mr, cr, Tr = fly(Scenario(apply_overrides(raw, ["control.form=robust"]), base_dir=bd), tmp, "lg_robust")
    ax = axes[0]
    ax.plot(Tr[:, cr["t"]], Tr[:, cr[f"phid_{a}"]], lw=0.8, color="tab:green", label="robust form (formation damping)")
    ax.plot(
        T[:, c["t"]],
        T[:, c[f"phid_{a}"]],
        lw=0.8,
        color="tab:red",
        label=f"paper form: a_b5 crossed at {T[-1, c['t']]:.2f} s",
    )
    ax.set(
        xlabel="t (s)",
        ylabel=f"phi_d of agent {a} (rad)",
        title=f"0.1 % errors, N = 30, dt lambda_max = {desc['dt_lambda_max']:.3f}",
    )
    ax.legend(fontsize=7)
    v = T[-120:, c[f"phid_{a}"]]
    f = np.fft.rfftfreq(len(v), scn.dt) * 2 * math.pi
    P = np.abs(np.fft.rfft(v - v.mean()))
    omega = math.sqrt(scn.graph.lambda_max / scn.gains.ke3**2)
    ax = axes[1]
    ax.plot(f, P / P.max(), color="tab:red")
    ax.axvline(omega, color="k", ls="--", lw=0.8, label=f"omega_f = sqrt(lambda_max / ke3^2) = {omega:.1f} rad/s")
    ax.set(xlabel="rad/s", ylabel="|FFT| of phi_d, last 1.2 s", title="the oscillation is the fastest formation mode")
    ax.legend(fontsize=7)
    ax = axes[2]
    for k in range(24):
        raw_k, desc_k, bd_k = sample(k, (0.001, 0.01))
        scn_k = Scenario(raw_k, base_dir=bd_k)
        g = formation_mode(scn_k).growth
        mk, _, _ = fly(scn_k, tmp, f"s{k}")
        held = mk["completed"]
        ax.scatter(desc_k["dt_lambda_max"], g, color="tab:green" if held else "tab:red", s=18)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set(
        xlabel="dt lambda_max(L)",
        ylabel="blf-check growth rate (1/s)",
        title="green: held 10 s; red: crossed a barrier",
    )


def large_error_row(axes, tmp):
    raw, desc, bd = sample(0, (0.1, 0.9))
    m, c, T = fly(Scenario(raw, base_dir=bd), tmp, "le_paper")
    a = agent_of(m)
    t = T[:, c["t"]]
    ax = axes[0]
    ax.plot(t, T[:, c[f"phid_{a}"]], "o-", label="phi_d (eq. 41)")
    ax.plot(t, T[:, c[f"phi_{a}"]], "s-", label="phi")
    ax.plot(t, T[:, c[f"thetad_{a}"]], "o--", label="theta_d")
    ax.plot(t, T[:, c[f"theta_{a}"]], "s--", label="theta")
    ax.set(
        xlabel="t (s)",
        ylabel="rad",
        title=f"errors at {100 * desc['fill']:.0f} % of the barrier: a_b5 at {t[-1]:.2f} s",
    )
    ax.legend(fontsize=7)
    ax = axes[1]
    ax.plot(t, T[:, c[f"rotor_max_{a}"]], "o-", label="largest rotor thrust asked")
    ax.plot(t, T[:, c[f"rotor_min_{a}"]], "s-", label="smallest")
    lim = float(m["rotors"]["limit_N"][a])
    ax.axhspan(0.0, lim, color="tab:green", alpha=0.15, label=f"what the rotors give: [0, {lim:.2f}] N")
    ax.set(
        xlabel="t (s)",
        ylabel="N",
        title=f"agent {a}: the tilt moves at up to {np.max(np.abs(np.diff(T[:, c[f'phid_{a}']]))) / 0.01:.0f} rad/s",
    )
    ax.legend(fontsize=7)
    faults = [
        "horizon=20",
        "timing.mode=async",
        "timing.loss=bernoulli:0.1",
        "timing.delay=fixed:0.012",
        "timing.jitter=0.002",
        "timing.seed=2",
    ]
    m, c, T = fly(load_scenario(TUNED, faults), tmp, "faults")
    a = agent_of(m)
    t = T[:, c["t"]]
    ax = axes[2]
    ax.plot(t, T[:, c[f"phid_{a}"]], label="phi_d")
    ax.plot(t, T[:, c[f"tau_phi_{a}"]], label="tau_phi (N m)")
    ax.set(xlabel="t (s)", ylabel="rad, N m", title=f"10 % loss, 12 ms, 2 ms jitter: a_b5 at {t[-1]:.2f} s")
    ax.legend(fontsize=7)


def main():
    fig, axes = pyplot().subplots(2, 3, figsize=(16, 8.5))
    with tempfile.TemporaryDirectory() as tmp:
        large_graph_row(axes[0], tmp)
        large_error_row(axes[1], tmp)
    fig.tight_layout()
    out = ROOT / "docs" / "figures" / "diagnosis.png"
    fig.savefig(out, dpi=90)
    print(out)


if __name__ == "__main__":
    main()
