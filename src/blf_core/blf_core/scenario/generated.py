"""Scenarios generated in code, for any number of agents."""

import math


def helix_line(n, dt, steps):
    """A raw scenario (for :class:`config.Scenario`): N agents on a helix in a vertical
    line formation over a path graph, inside every barrier at t = 0, *steps* steps of *dt* s.

    Used by the benchmarks (``blf-bench``, scripts/bench_offline.py) and the tests to
    scale N without a config file per size.
    """
    return {
        "name": f"bench_helix_n{n}",
        "mode": "distributed",
        "dt": dt,
        "horizon": dt * steps,
        "topology": {"agent_ids": list(range(1, n + 1)), "edges": [v for i in range(1, n) for v in (i, i + 1)]},
        "trajectory": {
            "path": {
                "x": {"sines": [[4.0, 0.5, 0.0]]},
                "y": {"sines": [[4.0, 0.5, math.pi / 2]]},
                "z": {"offset": 0.5, "rate": -0.1},
            },
            "offsets": [[0.0, 0.0, 0.5 * i] for i in range(n)],
            "yaw": 0.1,
        },
        "initial": {
            "X1": [0.5 * i + 0.5 + (0.02 if i % 2 else -0.02) for i in range(n)],
            "X2": [-0.1] * n,
            "X3": [v for i in range(n) for v in (0.01 * (i % 3), 3.95)],
            "X4": [2.0, 0.0] * n,
            "x5": [0.0, 0.0, 0.1],
        },
        "gains": {
            "kb1": 10.0,
            "ke1": 1.0,
            "kb3": 12.0,
            "ke3": 1.0,
            "kb5": 0.4,
            "k1": 1e-5,
            "k2": 10.0,
            "k3": 2.2e-5,
            "k4": 1.0,
            "k5": 10.0,
            "k6": 10.0,
        },
    }


def ground_line(n, horizon, spacing=1.0):
    """A raw scenario of N agents at rest on the ground plane z = 0 in a line along x, *spacing*
    m apart about the origin, over a path graph, in the robust form with the gains of
    config/mission_demo.yaml: the plan's version 0 holds them there, for missions of any size
    (scripts/bench_mission.py)."""
    xs = [spacing * (i - (n - 1) / 2) for i in range(n)]
    demo_gains = {"kb1": 10.0, "ke1": 1.0, "kb3": 12.0, "ke3": 0.14, "kb5": 0.470931, "k1": 4.0848e-06}
    demo_gains.update({"k2": 0.837606, "k3": 0.00990039, "k4": 1.79736, "k5": 20.1675, "k6": 3.66137})
    return {
        "name": f"ground_line_n{n}",
        "mode": "distributed",
        "dt": 0.01,
        "horizon": horizon,
        "ground": {"height": 0.0},
        "topology": {"agent_ids": list(range(1, n + 1)), "edges": [v for i in range(1, n) for v in (i, i + 1)]},
        "trajectory": {"path": {}, "offsets": [[x, 0.0, 0.0] for x in xs], "yaw": 0.1},
        "initial": {"X1": [0.0] * n, "X3": [v for x in xs for v in (x, 0.0)], "x5": [0.0, 0.0, 0.1]},
        "control": {"form": "robust"},
        "gains": demo_gains,
    }
