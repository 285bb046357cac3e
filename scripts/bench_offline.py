#!/usr/bin/env python3
"""Benchmark (not a test): offline engine steps/s and real-time factor vs N.

Builds an N-agent helix scenario (path graph, line formation along z, small
initial errors inside every barrier), runs it for a fixed number of steps in
each mode and prints a table; --json writes the figures.

    python scripts/bench_offline.py [--n 3 10 30] [--steps 500] [--json out.json]
"""

import argparse
import json
import sys
import tempfile
import time


def scenario_dict(n, dt, steps):
    """The N-agent helix of blf-bench (one definition for both benchmarks)."""
    from blf_core.scenario.generated import helix_line

    return helix_line(n, dt, steps)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[3, 10, 30])
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--dt", type=float, default=0.01)
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    from blf_core.scenario.config import Scenario
    from blf_core.engine import run

    rows = []
    print(f"{'N':>4} {'mode':<12} {'steps/s':>10} {'real-time x':>12} {'completed':>9}")
    for n in args.n:
        for mode in ("centralized", "distributed"):
            scn = Scenario(scenario_dict(n, args.dt, args.steps), mode=mode)
            with tempfile.TemporaryDirectory() as d:
                t0 = time.perf_counter()
                m = run(scn, d, progress=False)
                wall = time.perf_counter() - t0
            sps = m["steps"] / wall
            rows.append(
                {
                    "n": n,
                    "mode": mode,
                    "steps": m["steps"],
                    "wall_s": wall,
                    "steps_per_s": sps,
                    "real_time_factor": sps * args.dt,
                    "completed": m["completed"],
                    "stop_reason": m["stop_reason"],
                }
            )
            print(f"{n:>4} {mode:<12} {sps:>10.0f} {sps * args.dt:>12.2f} {str(m['completed']):>9}", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"dt": args.dt, "rows": rows}, f, indent=1)
    return 0 if all(r["completed"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
