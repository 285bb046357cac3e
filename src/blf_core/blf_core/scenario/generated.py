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
