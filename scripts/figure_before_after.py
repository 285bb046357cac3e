#!/usr/bin/env python3
"""Regenerate docs/figures/before_after.png: the main job's position errors with the
paper-feasible gains (config/s1_distributed.yaml) and with the tuned ones
(config/s1_distributed_tuned.yaml), offline, t = 0..60 s (the span of scripts/run.sh).

    source scripts/env.sh && python scripts/figure_before_after.py
"""

import pathlib
import sys
import tempfile

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]


def errors(config, out):
    from blf_core.scenario.config import load_scenario
    from blf_core.engine import run

    scn = load_scenario(ROOT / "config" / config, ["horizon=60"])
    m = run(scn, out, progress=False, log=lambda s: None)
    d = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
    e = {a: np.sqrt(sum((d[f"{v}_{a}"] - d[f"{v}d_{a}"]) ** 2 for v in "xyz")) for a in scn.graph.agent_ids}
    return d["t"], e, m


def main():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    with tempfile.TemporaryDirectory() as tmp:
        for ax, (config, title) in zip(
            axes,
            (
                ("s1_distributed.yaml", "paper-feasible gains (--gains paper)"),
                ("s1_distributed_tuned.yaml", "tuned gains (blf-tune; default)"),
            ),
        ):
            t, e, m = errors(config, pathlib.Path(tmp) / config)
            for a, v in e.items():
                ax.semilogy(t, np.maximum(v, 1e-5), label=f"agent {a}")
            ax.axhline(m["settling_time_s"]["tolerance_m"], color="k", ls="--", lw=0.8, label="5 cm")
            st = m["settling_time_s"]["max"]
            sse = m["steady_state_error_m"]["mean"]
            ax.set_title(
                f"{title}\nsettled: {'%.2f s' % st if st is not None else 'no'}; steady-state {sse * 1000:.3g} mm"
            )
            ax.set_xlabel("t, s")
            ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("position error |p - p_d|, m")
    axes[0].legend()
    fig.suptitle("Scenario 1, distributed controller, 60 s (offline; the ROS run equals it)")
    fig.tight_layout()
    out = ROOT / "docs" / "figures" / "before_after.png"
    fig.savefig(out, dpi=90)
    print(out)


if __name__ == "__main__":
    sys.exit(main())
