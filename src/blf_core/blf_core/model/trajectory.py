"""Desired trajectories: a shared path plus per-agent offsets.

Each axis of the shared path is ``c + v t + sum_k A_k sin(w_k t + phase_k)``,
which covers the paper's helix (50) and S-shape (51) and lets a YAML file
describe new N-agent formations without code::

    trajectory:
      path:
        x: {sines: [[4.0, 0.5, 0.0]]}                  # 4 sin(0.5 t)
        y: {sines: [[4.0, 0.5, 1.5707963267948966]]}   # 4 cos(0.5 t)
        z: {offset: 0.0, rate: -0.1}                   # -0.1 t
      offsets: [[0, 0, 0.5], [0, 0, 1.0], [0, 0, 0.0]] # per agent, m
      yaw: 0.1                                         # psi_d, rad (scalar or per agent)

Positions in m, velocities in m/s, accelerations in m/s^2; derivatives are analytic.
"""

import math

import numpy as np

from blf_core.errors import ConfigError, short_repr
from blf_core.limits import magnitude_problem

AXES = ("x", "y", "z")
AXIS_KEYS = {"offset", "rate", "sines"}


def helix():
    """Eq. (50): x = 4 sin(0.5 t), y = 4 cos(0.5 t), z = -0.1 t + c_i, c = (0.5, 1, 0); psi_d = 0.1."""
    return {
        "path": {"x": {"sines": [[4.0, 0.5, 0.0]]}, "y": {"sines": [[4.0, 0.5, math.pi / 2]]}, "z": {"rate": -0.1}},
        "offsets": [[0.0, 0.0, 0.5], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]],
        "yaw": 0.1,
    }


def s_shape():
    """Eq. (51): x = 0.1 t + a_i, y = 4 cos(0.5 t), z = 0.1 t + b_i, a = (0, .5, 1), b = (0, 1, 0); psi_d = 0.1."""
    return {
        "path": {"x": {"rate": 0.1}, "y": {"sines": [[4.0, 0.5, math.pi / 2]]}, "z": {"rate": 0.1}},
        "offsets": [[0.0, 0.0, 0.0], [0.5, 0.0, 1.0], [1.0, 0.0, 0.0]],
        "yaw": 0.1,
    }


def _num(v, where):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{where}: expected a finite number, got {short_repr(v)}")
    try:
        f = float(v)
    except OverflowError:  # an integer with hundreds of digits
        raise ConfigError(f"{where}: must be a finite float64, got {short_repr(v)}") from None
    if not math.isfinite(f):
        raise ConfigError(f"{where}: expected a finite number, got {f}")
    bad = magnitude_problem(f)
    if bad:
        raise ConfigError(f"{where}: {bad}")
    return f


class Trajectory:
    """Desired positions, velocities, accelerations and yaw of N agents.

    Parameters
    ----------
    spec : dict
        ``{"path": {...}, "offsets": [[dx, dy, dz], ...], "yaw": float or list}``.
    n : int
        Number of agents.
    """

    def __init__(self, spec, n, where="trajectory"):
        if not isinstance(spec, dict):
            raise ConfigError(f"{where}: expected a mapping, got {spec!r}")
        unknown = set(spec) - {"path", "offsets", "yaw"}
        if unknown:
            raise ConfigError(f"{where}: unknown key(s) {sorted(unknown)}; allowed: ['offsets', 'path', 'yaw']")
        path = spec.get("path", {})
        if not isinstance(path, dict):
            raise ConfigError(f"{where}.path: expected a mapping of axes x, y, z, got {path!r}")
        bad_axes = set(path) - set(AXES)
        if bad_axes:
            raise ConfigError(f"{where}.path: unknown axis {sorted(bad_axes)}; allowed: x, y, z")
        self.c = np.zeros(3)
        self.v = np.zeros(3)
        self.sines = [[] for _ in AXES]
        for k, ax in enumerate(AXES):
            a = path.get(ax, {})
            w = f"{where}.path.{ax}"
            if not isinstance(a, dict):
                raise ConfigError(f"{w}: expected a mapping with offset/rate/sines, got {a!r}")
            unknown = set(a) - AXIS_KEYS
            if unknown:
                raise ConfigError(f"{w}: unknown key(s) {sorted(unknown)}; allowed: {sorted(AXIS_KEYS)}")
            self.c[k] = _num(a.get("offset", 0.0), f"{w}.offset")
            self.v[k] = _num(a.get("rate", 0.0), f"{w}.rate")
            sines = a.get("sines", [])
            if not isinstance(sines, list):
                raise ConfigError(f"{w}.sines: expected a list of [amplitude, omega, phase], got {sines!r}")
            for s_i, s in enumerate(sines):
                if not isinstance(s, (list, tuple)) or len(s) != 3:
                    raise ConfigError(f"{w}.sines[{s_i}]: expected [amplitude, omega, phase], got {s!r}")
                self.sines[k].append(tuple(_num(x, f"{w}.sines[{s_i}]") for x in s))
        off = spec.get("offsets", [[0.0, 0.0, 0.0]] * n)
        if not isinstance(off, list) or len(off) != n:
            raise ConfigError(f"{where}.offsets: expected {n} [dx, dy, dz] rows (one per agent), got {off!r}")
        rows = []
        for i, row in enumerate(off):
            if not isinstance(row, (list, tuple)) or len(row) != 3:
                raise ConfigError(f"{where}.offsets[{i}]: expected [dx, dy, dz], got {row!r}")
            rows.append([_num(x, f"{where}.offsets[{i}]") for x in row])
        self.offsets = np.array(rows)
        yaw = spec.get("yaw", 0.0)
        if isinstance(yaw, list):
            if len(yaw) != n:
                raise ConfigError(f"{where}.yaw: expected a number or {n} numbers, got {yaw!r}")
            self.yaw = np.array([_num(y, f"{where}.yaw") for y in yaw])
        else:
            self.yaw = np.full(n, _num(yaw, f"{where}.yaw"))
        self.n = n

    def shared(self, t):
        """Shared path at time t: (position, velocity, acceleration), each shape (3,)."""
        pos = self.c + self.v * t
        vel = self.v.copy()
        acc = np.zeros(3)
        for k in range(3):
            for amp, w, ph in self.sines[k]:
                s, c = math.sin(w * t + ph), math.cos(w * t + ph)
                pos[k] += amp * s
                vel[k] += amp * w * c
                acc[k] -= amp * w * w * s
        return pos, vel, acc

    def __call__(self, t):
        """Desired (pos, vel, acc) of all agents at t, each shape (N, 3)."""
        pos, vel, acc = self.shared(t)
        vd, ad = np.empty((self.n, 3)), np.empty((self.n, 3))
        vd[:] = vel
        ad[:] = acc
        return pos + self.offsets, vd, ad

    def agent(self, i, t):
        """Desired (pos, vel, acc) of agent index i at t, each shape (3,)."""
        pos, vel, acc = self.shared(t)
        return pos + self.offsets[i], vel, acc
