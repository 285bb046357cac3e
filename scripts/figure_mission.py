#!/usr/bin/env python3
"""Regenerate docs/figures/mission_demo.png: the demo mission (config/mission_demo.yaml flying
examples/mission_demo.yaml: take-off, formation change, upward helix, go_to, landing) offline:
the agents' paths in 3-D, their heights against time with each command's start, and each
agent's distance from the plan.

    source scripts/env.sh && python scripts/figure_mission.py
"""

import json
import pathlib
import tempfile

import numpy as np


ROOT = pathlib.Path(__file__).resolve().parents[1]


def main():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from blf_core.engine import run
    from blf_core.record.store import Record
    from blf_core.scenario.config import load_scenario
    from blf_core.scenario.mission import load_mission

    scn = load_scenario(ROOT / "config" / "mission_demo.yaml")
    with tempfile.TemporaryDirectory() as tmp:
        out = pathlib.Path(tmp) / "run"
        m = run(
            scn,
            out,
            progress=False,
            log=lambda s: None,
            mission=load_mission(ROOT / "examples" / "mission_demo.yaml", scn),
        )
        rec = Record(out)
        cmds = [json.loads(x) for x in (out / "commands.jsonl").read_text().splitlines()]
    t, x, y, z = rec.t, rec.agent("x"), rec.agent("y"), rec.agent("z")
    fig = plt.figure(figsize=(13, 4.2))
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    for i, a in enumerate(rec.ids):
        ax.plot(x[:, i], y[:, i], z[:, i], lw=1, label=f"agent {a}")
    ax.set_xlabel("x (m)"), ax.set_ylabel("y (m)"), ax.set_zlabel("z (m)")
    ax.set_title("paths (ground plane z = 0)")
    ax.legend(fontsize=7)
    ax2 = fig.add_subplot(1, 3, 2)
    for i, a in enumerate(rec.ids):
        ax2.plot(t, z[:, i], lw=1)
    for c in (c for c in cmds if c["kind"] == "command" and c["verdict"] == "accepted"):
        ax2.axvline(c["t_start"], color="0.6", lw=0.8, ls="--")
        ax2.text(c["t_start"] + 0.3, 0.05, c["command"], rotation=90, fontsize=7, va="bottom")
    ax2.set_xlabel("t (s)"), ax2.set_ylabel("z (m)"), ax2.set_title("heights and the commands' starts")
    ax3 = fig.add_subplot(1, 3, 3)
    for i, a in enumerate(rec.ids):
        e = np.sqrt(sum((rec.agent(v)[:, i] - rec.agent(v + "d")[:, i]) ** 2 for v in "xyz"))
        ax3.semilogy(t, np.maximum(e, 1e-7), lw=1, label=f"agent {a}")
    ax3.set_xlabel("t (s)"), ax3.set_ylabel("|p - p_d| (m)"), ax3.set_title("distance from the plan")
    ax3.legend(fontsize=7)
    fig.tight_layout()
    dest = ROOT / "docs" / "figures" / "mission_demo.png"
    fig.savefig(dest, dpi=110)
    print(f"{dest} ({m['mission']['accepted']} commands accepted)")


if __name__ == "__main__":
    main()
