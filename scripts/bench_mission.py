#!/usr/bin/env python3
"""Benchmark (not a test): how long admission by prediction takes against N.

For each N, N agents at rest on the ground in a line (scenario.generated.ground_line) fly a
mission offline (blf-run's engine): take off, go to a point 3 m away, widen the formation.
Each command is admitted by a twin flight of the swarm to its end plus 3 s (engine.mission);
the table gives each prediction's wall time and its speed in simulated seconds per wall
second.

    python scripts/bench_mission.py [--n 3 10] [--repeat 3]
"""

import argparse
import json
import tempfile
from pathlib import Path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[3, 10])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    from blf_core.engine import run
    from blf_core.scenario.config import Scenario
    from blf_core.scenario.generated import ground_line
    from blf_core.scenario.mission import parse

    print(f"{'N':>4} {'command':<10} {'predicted s':>11} {'wall ms (min/median)':>21} {'x real time':>12}")
    for n in args.n:
        scn = Scenario(ground_line(n, 20.0))
        cmds = [
            {"at": 0.5, "command": "takeoff", "height": 1.5, "duration": 4.0},
            {"at": 6.0, "command": "go_to", "centre": [3.0, 0.0, 1.5], "duration": 4.0},
            {
                "at": 11.0,
                "command": "formation",
                "duration": 4.0,
                "offsets": [[1.3 * o[0], 0.0, 0.0] for o in scn.trajectory.offsets],
            },
        ]
        walls = {}
        for _ in range(args.repeat):
            with tempfile.TemporaryDirectory() as d:
                run(scn, Path(d) / "run", progress=False, log=lambda s: None, mission=parse({"commands": cmds}, n))
                for line in (Path(d) / "run" / "commands.jsonl").read_text().splitlines():
                    e = json.loads(line)
                    if e["kind"] == "command" and "prediction" in e:
                        span = e["prediction"]["until_s"] - e["t"]
                        walls.setdefault(e["command"], (span, []))[1].append(e["prediction"]["wall_s"])
        for name, (span, w) in walls.items():
            w = sorted(w)
            med = w[len(w) // 2]
            print(f"{n:>4} {name:<10} {span:>11.1f} {1e3 * w[0]:>10.0f} / {1e3 * med:<9.0f} {span / med:>12.1f}")


if __name__ == "__main__":
    main()
