"""The shared reference as a versioned plan: the formation centre and the offsets over time.

A :class:`Plan` is what every agent tracks: its desired position is the formation centre
c(t) plus its own offset o_i(t), with the velocity and acceleration of both. It starts as the
scenario's trajectory (a :class:`blf_core.model.trajectory.Trajectory`, its path and its
offsets) and changes only forward in time: a command accepted at time t_s replaces what the
plan held from t_s on, and leaves every value before t_s as it was, so an agent that
evaluates the plan at its own time gets the same answer whichever version it holds, as long
as that version is at least the one in force at that time.

Every change joins the old plan without a step: the new segment starts from the old plan's
position and its first four derivatives (velocity, acceleration, jerk, snap) at t_s, each
axis a polynomial of degree 9 matching five derivatives at each end (:func:`hermite`). The
laws use the reference's position, velocity and acceleration (eqs. 35-41); the attitude law
differences the desired attitude x5d twice (eqs. 45, 49), and x5d of eq. (41) moves with the
acceleration's first two derivatives, so the plan is continuous through the snap
(docs/DERIVATIONS.md, "The mission plan").

Pieces of the centre (each holds from its start until the next piece starts)::

    Hold(p)                      at rest at p
    Poly(t0, T, coeffs)          a polynomial in s = (t - t0) / T, coeffs (K, 3), K <= 10
    Path(t0, spec, origin)       the scenario's path form (offset, rate, sines per axis) at
                                 t - t0, moved by *origin* (m)

Offsets blend with the same degree-9 smoothstep over their duration (:func:`smoothstep`).
Yaw is the scenario's and does not change (the attitude law's psi_d is a constant, eq. 41).
Units: m, s, m/s, m/s^2.
"""

import bisect
import math

import numpy as np

ORDER = 4
"""Derivatives matched at every junction of the plan: position through snap (C^4)."""
DEG = 2 * ORDER + 1
"""Degree of a joining polynomial: 2 ORDER + 2 coefficients for ORDER + 1 conditions at each end."""

_FACT = np.array([math.factorial(k) for k in range(DEG + 1)], dtype=float)


def _falling(k, m):
    """k (k - 1) ... (k - m + 1): the factor of the m-th derivative of s^k."""
    out = 1.0
    for j in range(m):
        out *= k - j
    return out


def poly_derivs(coeffs, s, T, order=ORDER):
    """Value and derivatives in t of sum_k coeffs[k] s^k, s = (t - t0) / T: shape (order + 1, 3)."""
    K = coeffs.shape[0]
    out = np.zeros((order + 1, coeffs.shape[1]))
    for m in range(min(order, K - 1) + 1):
        acc = np.zeros(coeffs.shape[1])
        for k in range(K - 1, m - 1, -1):  # Horner on the m-th derivative's coefficients
            acc = acc * s + _falling(k, m) * coeffs[k]
        out[m] = acc / T**m
    return out


def hermite(d0, d1, T):
    """The degree-9 polynomial that leaves derivatives *d0* at s = 0 and arrives with *d1* at s = 1.

    Parameters
    ----------
    d0, d1 : ndarray (ORDER + 1, 3)
        Position and its first ORDER time derivatives at the start and the end (m, m/s, ...).
    T : float
        Duration, s (> 0).

    Returns
    -------
    ndarray (DEG + 1, 3)
        Coefficients in s = (t - t0) / T (for :func:`poly_derivs`); in s the m-th derivative
        is T^m times the one in t, which keeps the system well scaled for any T.
    """
    n = ORDER + 1
    a = np.asarray(d0, dtype=float) * (T ** np.arange(n))[:, None]  # derivatives in s
    b = np.asarray(d1, dtype=float) * (T ** np.arange(n))[:, None]
    c = np.zeros((DEG + 1, a.shape[1]))
    c[:n] = a / _FACT[:n, None]
    # the end conditions on the upper coefficients: sum_k falling(k, m) c_k = b_m - (lower part)
    A = np.array([[_falling(k, m) for k in range(n, DEG + 1)] for m in range(n)])
    rhs = b - np.array([[_falling(k, m) for k in range(n)] for m in range(n)]) @ c[:n]
    c[n:] = np.linalg.solve(A, rhs)
    return c


def smoothstep(s, order=ORDER):
    """The degree-9 rest-to-rest step S(s) (S(0) = 0, S(1) = 1, derivatives 1..4 zero at both
    ends) and its derivatives in s: shape (order + 1,). Outside [0, 1] it holds 0 or 1."""
    if s <= 0.0 or s >= 1.0:
        out = np.zeros(order + 1)
        out[0] = 1.0 if s >= 1.0 else 0.0
        return out
    return poly_derivs(_STEP, s, 1.0, order)[:, 0]


_STEP = hermite(np.zeros((ORDER + 1, 1)), np.eye(ORDER + 1, 1), 1.0)
"""Coefficients of the smoothstep: 126 s^5 - 420 s^6 + 540 s^7 - 315 s^8 + 70 s^9."""

PEAK_RATE = float(poly_derivs(_STEP, 0.5, 1.0, 1)[1, 0])
"""S'(1/2) = 315 / 128: the peak speed of a rest-to-rest segment is PEAK_RATE * distance / T."""


class Hold:
    """The centre at rest at *p* (3,)."""

    def __init__(self, t0, p):
        self.t0, self.p = float(t0), np.asarray(p, dtype=float)

    def derivs(self, t, order=ORDER):
        out = np.zeros((order + 1, 3))
        out[0] = self.p
        return out


class Poly:
    """The centre on a polynomial in s = (t - t0) / T over [t0, t0 + T], coefficients (K, 3)."""

    def __init__(self, t0, T, coeffs):
        self.t0, self.T, self.c = float(t0), float(T), np.asarray(coeffs, dtype=float)

    def derivs(self, t, order=ORDER):
        return poly_derivs(self.c, (t - self.t0) / self.T, self.T, order)


class Path:
    """The centre on the scenario's path form (per axis offset + rate tau + sum of sines, tau =
    t - t0), moved by *origin* (3,). *c*, *v*: offsets and rates (3,); *sines*: per axis a list of
    (amplitude, omega, phase), as :class:`blf_core.model.trajectory.Trajectory` holds them."""

    def __init__(self, t0, c, v, sines, origin=(0.0, 0.0, 0.0)):
        self.t0 = float(t0)
        self.c, self.v = np.asarray(c, dtype=float) + np.asarray(origin, dtype=float), np.asarray(v, dtype=float)
        self.sines = [list(s) for s in sines]

    def derivs(self, t, order=ORDER):
        tau = t - self.t0
        if order == 2:
            return self._pva(tau)
        out = np.zeros((order + 1, 3))
        out[0] = self.c + self.v * tau
        if order >= 1:
            out[1] = self.v
        for k in range(3):
            for amp, w, ph in self.sines[k]:
                sn, cs = math.sin(w * tau + ph), math.cos(w * tau + ph)
                f = amp
                for m in range(order + 1):  # d^m/dt^m sin: sin, cos, -sin, -cos, ... (as Trajectory sums them)
                    if m:
                        f = f * w
                    trig = (sn, cs, -sn, -cs)[m % 4]
                    if m % 4 >= 2:
                        out[m, k] -= f * (-trig)
                    else:
                        out[m, k] += f * trig
        return out

    def _pva(self, tau):
        """Position, velocity, acceleration (3, 3) in Trajectory.shared's order of operations (the
        same bits): what the laws read at every step, without the general loop."""
        out = np.empty((3, 3))
        out[0] = self.c + self.v * tau
        out[1] = self.v
        out[2] = 0.0
        for k in range(3):
            for amp, w, ph in self.sines[k]:
                sn, cs = math.sin(w * tau + ph), math.cos(w * tau + ph)
                out[0, k] += amp * sn
                out[1, k] += amp * w * cs
                out[2, k] -= amp * w * w * sn
        return out


class OffsetBlend:
    """The offsets (N, 3) moving from *o0* to *o1* over [t0, t0 + T] by the smoothstep (T = 0: at once
    at t0, which only the plan's first entry uses)."""

    def __init__(self, t0, T, o0, o1):
        self.t0, self.T = float(t0), float(T)
        self.o0, self.o1 = np.asarray(o0, dtype=float), np.asarray(o1, dtype=float)
        self._rest = {}

    def derivs(self, t, order=2):
        """Offsets and their derivatives at t: shape (order + 1, N, 3) (at rest, before and after
        the blend, one array kept for each order: read it, do not change it)."""
        if self.T <= 0.0 or t >= self.t0 + self.T:
            rest = self._rest.get(order)
            if rest is None:
                rest = self._rest[order] = np.zeros((order + 1,) + self.o1.shape)
                rest[0] = self.o1
            return rest
        S = smoothstep((t - self.t0) / self.T, order) / self.T ** np.arange(order + 1)
        out = S[:, None, None] * (self.o1 - self.o0)[None]
        out[0] += self.o0
        return out


def _at(pieces, t):
    """The piece in force at t: the last whose start is at or before t (the first before them all)."""
    if len(pieces) == 1:
        return pieces[0]
    k = bisect.bisect_right([p.t0 for p in pieces], t) - 1
    return pieces[max(k, 0)]


class Plan:
    """The swarm's shared reference: a versioned, time-stamped plan of the formation centre and
    offsets, with the interface of :class:`blf_core.model.trajectory.Trajectory` (``shared``,
    ``__call__``, ``agent``, ``offsets``, ``yaw``, ``n``), so that every controller and the plant
    side's truth evaluate it as they evaluate a trajectory.

    Parameters
    ----------
    trajectory : blf_core.model.trajectory.Trajectory
        The scenario's: the plan's version 0 (its path from t = 0 and its offsets).
    """

    def __init__(self, trajectory):
        self.n = trajectory.n
        self.yaw = trajectory.yaw
        self.centre = [Path(0.0, trajectory.c, trajectory.v, trajectory.sines)]
        self.blends = [OffsetBlend(0.0, 0.0, trajectory.offsets, trajectory.offsets)]
        self.version = 0
        self.since = 0.0  # the start time of the newest version
        self.history = [(0, 0.0)]  # (version, start time) of every version

    # ------------------------------------------------------------ evaluation
    def centre_derivs(self, t, order=ORDER):
        """The centre's position and first *order* derivatives at t, shape (order + 1, 3)."""
        return _at(self.centre, t).derivs(t, order)

    def offset_derivs(self, t, order=2):
        """The offsets and their first *order* derivatives at t, shape (order + 1, N, 3)."""
        return _at(self.blends, t).derivs(t, order)

    @property
    def offsets(self):
        """The offsets (N, 3) the newest version ends on (what a new command starts from)."""
        return self.blends[-1].o1

    def shared(self, t):
        """The centre at t: (position, velocity, acceleration), each shape (3,)."""
        d = self.centre_derivs(t, 2)
        return d[0].copy(), d[1].copy(), d[2].copy()

    def _moving(self, t):
        """The offset blend in force at t, and whether it moves the offsets then."""
        b = _at(self.blends, t)
        return b, b.T > 0.0 and b.t0 <= t < b.t0 + b.T

    def __call__(self, t):
        """Desired (pos, vel, acc) of all agents at t, each shape (N, 3). With the offsets at rest
        the velocity and acceleration are the centre's, as Trajectory gives them (the same bits:
        nothing is added)."""
        d = self.centre_derivs(t, 2)
        b, moving = self._moving(t)
        if moving:
            o = b.derivs(t, 2)
            return d[0] + o[0], d[1] + o[1], d[2] + o[2]
        vd, ad = np.empty((self.n, 3)), np.empty((self.n, 3))
        vd[:] = d[1]
        ad[:] = d[2]
        return d[0] + b.o1, vd, ad

    def agent(self, i, t):
        """Desired (pos, vel, acc) of agent index i at t, each shape (3,)."""
        d = self.centre_derivs(t, 2)
        b, moving = self._moving(t)
        if moving:
            o = b.derivs(t, 2)
            return d[0] + o[0, i], d[1] + o[1, i], d[2] + o[2, i]
        return d[0] + b.o1[i], d[1], d[2]

    # ------------------------------------------------------------ change
    def replace(self, ts, centre=None, blend=None):
        """A new version from *ts* on: the centre pieces *centre* (a list, the first starting at
        ts) and/or the offset blend *blend* (starting at ts) replace what the plan held from ts
        on; what is not given continues as it was. Returns the new version's number."""
        if ts < self.since:
            raise ValueError(f"a plan changes forward only: {ts} s is before the newest version's start {self.since} s")
        if centre:
            self.centre = [p for p in self.centre if p.t0 < ts] + list(centre)
        if blend is not None:
            self.blends = [b for b in self.blends if b.t0 < ts] + [blend]
        self.version += 1
        self.since = float(ts)
        self.history.append((self.version, self.since))
        return self.version

    def copy(self):
        """An independent copy (the candidate a prediction flies)."""
        out = Plan.__new__(Plan)
        out.__dict__.update(self.__dict__)
        out.centre, out.blends, out.history = list(self.centre), list(self.blends), list(self.history)
        return out
