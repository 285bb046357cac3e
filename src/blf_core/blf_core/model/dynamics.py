"""Quadcopter dynamics, paper eqs. (6)-(8), for N agents; fixed-step RK4 (the compiled
:mod:`blf_core.kernels.plant`; the numpy form of eqs. (6)-(8) is in :mod:`blf_core.control.reference`).

State of agent i (one row of an (N, 12) array)::

    0:3   position  [x, y, z]            m, world frame (z up)
    3:6   velocity  [xdot, ydot, zdot]   m/s
    6:9   Euler     [phi, theta, psi]    rad (Z-Y-X)
    9:12  rates     [p, q, r]            rad/s, body frame

Input of agent i (one row of an (N, 4) array): ``[u1, tau_phi, tau_theta, tau_psi]``,
thrust in N and body torques in N m (docs/DERIVATIONS.md, "Input convention").
Inputs are held constant over a step (zero-order hold). The plant applies what the rotors
can make of them: each rotor thrust in [0, ``max_rotor_thrust``] (:func:`saturate_rotors`).

Departures from the printed equations (docs/DERIVATIONS.md):

- eq. (7), second row: the paper prints ``theta_dot = cos(theta) q - sin(phi) r``;
  the Z-Y-X kinematics is ``theta_dot = cos(phi) q - sin(phi) r``. We use the latter
  (test: the Euler rates integrate to the same attitude as R_dot = R [omega]x).
- eq. (6): Omega_r = w1 - w2 + w3 - w4 needs rotor speeds; they are recovered from
  the inputs with the mixer below and the configurable ``lift_coefficient`` and
  ``drag_coefficient`` (0 turns the gyroscopic term off).
"""

import numpy as np

from blf_core import kernels
from blf_core.errors import NumericalFault

COS_THETA_MIN = 1e-3
"""|cos(theta)| below this is treated as the singular attitude theta = +-pi/2 (eq. 7)."""


class ParamArrays:
    """Per-agent physical parameters as arrays of shape (N,), for vectorised maths."""

    def __init__(self, params):
        self.params = list(params)
        get = lambda name: np.array([getattr(p, name) for p in self.params], dtype=float)  # noqa: E731
        self.m = get("mass")
        self.Ixx, self.Iyy, self.Izz = get("Ixx"), get("Iyy"), get("Izz")
        self.Ir, self.arm = get("Ir"), get("arm")
        self.kf, self.kd = get("lift_coefficient"), get("drag_coefficient")
        self.a1 = (self.Iyy - self.Izz) / self.Ixx
        self.a2 = self.Ir / self.Ixx
        self.a3 = (self.Izz - self.Ixx) / self.Iyy
        self.a4 = self.Ir / self.Iyy
        self.a5 = (self.Ixx - self.Iyy) / self.Izz
        self.b = np.stack([1.0 / self.Ixx, 1.0 / self.Iyy, 1.0 / self.Izz], axis=1)  # (N, 3)
        self.mixer = (self.kf > 0) & (self.kd > 0)  # agents whose Omega_r comes from the mixer
        self.fmax = np.array([p.rotor_limit for p in self.params])  # N per rotor, may be inf
        self.mixer_all = bool(self.mixer.all())

    def __len__(self):
        return len(self.params)


def rotor_thrusts(u, kf, kd, arm):
    """The four rotor thrusts f_i = kf w_i^2, N, shape (T, 4), that give the inputs u (T, 4)
    [u1, tau_phi, tau_theta, tau_psi] through the mixer of :func:`relative_rotor_speed` (one
    agent's kf, kd, arm), not clipped: a negative one is an input no rotor set can make. With
    kf or kd = 0 (no mixer) the yaw torque's split is unknown and taken as none.

        f1 + f3 - f2 - f4 = tau_psi kf / kd,   f3 - f1 = tau_theta / l,   f4 - f2 = tau_phi / l
    """
    u = np.atleast_2d(np.asarray(u, dtype=float))
    u1, tp, tt, ty = u[:, 0], u[:, 1], u[:, 2], u[:, 3]
    yaw = ty * (kf / kd) if kf > 0 and kd > 0 else np.zeros_like(ty)
    f13, f24 = 0.5 * (u1 + yaw), 0.5 * (u1 - yaw)
    return np.stack(
        [0.5 * (f13 - tt / arm), 0.5 * (f24 - tp / arm), 0.5 * (f13 + tt / arm), 0.5 * (f24 + tp / arm)], axis=1
    )


def saturate_rotors(u, pa):
    """What the rotors make of the commands u (N, 4): every rotor thrust of
    :func:`rotor_thrusts` clipped to [0, ``pa.fmax``] and mixed back. Returns the applied
    inputs (N, 4) and the number of rotors clipped per agent (N,). Without a mixer (kf or kd
    = 0) the yaw torque passes unchanged. The numpy form of the plant kernel's
    :func:`blf_core.kernels.plant.rotor_clip`.

    Clipping each rotor on its own is the simplest allocation: a saturated command loses
    thrust and torque together, and yaw is not given up first (docs/DERIVATIONS.md,
    "Rotor limits").
    """
    u = np.atleast_2d(np.asarray(u, dtype=float))
    out = u.copy()
    n = np.zeros(u.shape[0], dtype=int)
    for i in range(u.shape[0]):
        f = rotor_thrusts(u[i : i + 1], pa.kf[i], pa.kd[i], pa.arm[i])[0]
        g = np.clip(f, 0.0, pa.fmax[i])
        n[i] = int(np.sum(g != f))
        if n[i]:
            l = pa.arm[i]
            yaw = (g[0] - g[1] + g[2] - g[3]) * pa.kd[i] / pa.kf[i] if pa.mixer[i] else u[i, 3]
            out[i] = [g.sum(), l * (g[3] - g[1]), l * (g[2] - g[0]), yaw]
    return out, n


def relative_rotor_speed(u, pa):
    """Omega_r = w1 - w2 + w3 - w4 (eq. 6) from the inputs, rad/s, shape (N,).

    Mixer (rotors 1, 3 on the body x axis, 2, 4 on the y axis; 1 and 3 spin
    opposite to 2 and 4)::

        u1        = kf (w1^2 + w2^2 + w3^2 + w4^2)
        tau_phi   = l kf (w4^2 - w2^2)
        tau_theta = l kf (w3^2 - w1^2)
        tau_psi   = kd (w1^2 - w2^2 + w3^2 - w4^2)

    Squared speeds below zero (inputs no rotor set can make) are clipped at 0.
    Agents with kf = 0 or kd = 0 get Omega_r = 0.
    """
    u = np.asarray(u, dtype=float)
    if pa.mixer_all:  # every agent has a mixer: no masks (the common case)
        kf, kd, l = pa.kf, pa.kd, pa.arm
        u1, tp, tt, ty = u[:, 0], u[:, 1], u[:, 2], u[:, 3]
        return _omega_r(u1, tp, tt, ty, kf, kd, l)
    out = np.zeros(u.shape[0])
    ok = pa.mixer
    if not np.any(ok):
        return out
    kf, kd, l = pa.kf[ok], pa.kd[ok], pa.arm[ok]
    out[ok] = _omega_r(u[ok, 0], u[ok, 1], u[ok, 2], u[ok, 3], kf, kd, l)
    return out


def _omega_r(u1, tp, tt, ty, kf, kd, l):
    """Omega_r from thrust u1, torques (tp, tt, ty) and mixer constants (arrays of one shape)."""
    s = u1 / kf  # sum of w^2
    d13 = ty / kd  # (w1^2 + w3^2) - (w2^2 + w4^2)
    w13 = 0.5 * (s + d13)  # w1^2 + w3^2
    w24 = 0.5 * (s - d13)  # w2^2 + w4^2
    d31 = tt / (l * kf)  # w3^2 - w1^2
    d42 = tp / (l * kf)  # w4^2 - w2^2
    w1s, w3s = 0.5 * (w13 - d31), 0.5 * (w13 + d31)
    w2s, w4s = 0.5 * (w24 - d42), 0.5 * (w24 + d42)
    sq = lambda x: np.sqrt(np.maximum(x, 0.0))  # noqa: E731
    return sq(w1s) - sq(w2s) + sq(w3s) - sq(w4s)


def rate_drift(x6, omega_r, pa):
    """f(x6) of eq. (6): the body-rate accelerations without input, shape (N, 3), rad/s^2.

    ``[a1 q r - a2 Omega_r q,  a3 p r + a4 Omega_r p,  a5 p q]`` for x6 = [p, q, r];
    the dynamics adds B6 u, the attitude law (49) cancels it.
    """
    p, q, r = x6[:, 0], x6[:, 1], x6[:, 2]
    f = np.empty_like(x6)
    f[:, 0] = pa.a1 * q * r - pa.a2 * omega_r * q
    f[:, 1] = pa.a3 * p * r + pa.a4 * omega_r * p
    f[:, 2] = pa.a5 * p * q
    return f


def check_state(x, step=None, t=None, agent_ids=None):
    """Raise :class:`NumericalFault` on a non-finite state or a singular attitude.

    The test itself is the compiled :func:`kernels.state_fault`; the message is built
    only when it fails.
    """
    x = np.ascontiguousarray(x, dtype=float)
    code, i = kernels.state_fault(x, COS_THETA_MIN)
    if code == 0:
        return
    ids = agent_ids or list(range(1, x.shape[0] + 1))
    if code == 1:
        raise NumericalFault(f"non-finite state of agent {ids[i]} at step {step} (t = {t}): {x[i].tolist()}", step, t)
    ct = np.abs(np.cos(x[:, 7]))
    i = int(np.argmin(ct))  # the most singular agent
    raise NumericalFault(
        f"singular attitude of agent {ids[i]} at step {step} (t = {t}): "
        f"theta = {x[i, 7]:.6g} rad, |cos(theta)| = {ct[i]:.3g} < {COS_THETA_MIN}",
        step,
        t,
    )


LIFTOFF_HEIGHT = 0.01
"""m: how far above the ground plane an agent on it must be to have lifted off (Plant.contact)."""


class Plant:
    """N quadcopters integrated with fixed-step RK4 and zero-order-hold inputs.

    The step runs in the compiled kernel :func:`blf_core.kernels.rk4_step`; its numpy
    form is :func:`blf_core.control.reference.plant_step` with :func:`blf_core.control.reference.derivative`
    (test_kernels.py compares the two).

    Parameters
    ----------
    x0 : array_like, shape (N, 12)
        Initial state (layout in the module docstring).
    params : sequence of QuadParams
        One per agent.
    ground : float, optional
        Height z (m) of a ground plane (None: free space, the paper's). See :meth:`contact`.
    """

    def __init__(self, x0, params, ground=None):
        self.x = np.array(x0, dtype=float)
        self.pa = ParamArrays(params)
        if self.x.shape != (len(self.pa), 12):
            raise ValueError(f"x0 must have shape ({len(self.pa)}, 12), got {self.x.shape}")
        self.pp = np.stack([kernels.plant_params(self.pa, i) for i in range(len(self.pa))])
        self.ground = None if ground is None else float(ground)
        self.t = 0.0
        self.events = []  # (agent index, "touchdown" | "liftoff", t, vertical speed m/s)
        n = len(self.pa)
        self.on_ground = np.zeros(n, bool) if ground is None else self.x[:, 2] <= self.ground + LIFTOFF_HEIGHT
        self.rest = np.zeros(n, bool)  # whose reference rests on the ground (set by StepSequence.begin)

    def rotor_stats(self, u):
        """Per agent of the commands u (N, 4): rotors clipped (0..4), largest and smallest
        commanded rotor thrust (N), shape (N, 3) (kernels.rotor_stats)."""
        out = np.empty((len(self.pa), 3))
        kernels.rotor_stats(np.ascontiguousarray(u, dtype=float), self.pp, out)
        return out

    def step(self, u, dt):
        """Advance by dt seconds with the commands u (N, 4) held constant, each rotor clipped
        to [0, its limit] (:func:`saturate_rotors`); returns the new state."""
        u = np.ascontiguousarray(u, dtype=float)
        if self.ground is not None and np.any(self.rest & self.on_ground):
            u = u.copy()
            u[self.rest & self.on_ground] = 0.0  # on the ground with its reference there: rotors idle
        out = np.empty_like(self.x)
        kernels.rk4_step(self.x, u, self.pp, float(dt), out)
        self.x = out
        self.t += float(dt)
        if self.ground is not None:
            self.contact()
        return out

    def contact(self):
        """The ground plane as a unilateral constraint, after each step (docs/DERIVATIONS.md,
        "The ground plane"): an agent below it is put back on it at rest and level (z = ground,
        velocity 0, roll and pitch 0, body rates 0; yaw kept): its legs carry what the rotors do
        not, and nothing bounces. It leaves the ground by the rotors' thrust alone. Touchdown (the
        first contact after flight, with the vertical speed it hit at) and liftoff (its height
        more than LIFTOFF_HEIGHT above the plane) are kept in :attr:`events`. An agent whose reference
        rests on the plane and that is within LIFTOFF_HEIGHT above it, not rising, settles onto it
        the same way (its legs reach the ground). An agent on the
        ground whose reference rests there too (at most LIFTOFF_HEIGHT above it and not rising:
        :attr:`rest`, set by the step sequence) idles its rotors (:meth:`step`): it stays down
        before its take-off and after its landing instead of hovering a hair above the plane."""
        x, h = self.x, self.ground
        # below the plane; or settling onto it: within LIFTOFF_HEIGHT above it, not rising, with its
        # reference resting there (the legs reach the ground; without this an agent whose law holds it
        # a millimetre up hovers there and never lands)
        below = (x[:, 2] < h) | (self.rest & (x[:, 2] < h + LIFTOFF_HEIGHT) & (x[:, 5] <= 0.0))
        for i in np.flatnonzero(below):
            if not self.on_ground[i]:
                self.events.append((int(i), "touchdown", self.t, float(x[i, 5])))
                self.on_ground[i] = True
            x[i, 2] = h
            x[i, 3:6] = 0.0
            x[i, 6:8] = 0.0
            x[i, 9:12] = 0.0
        up = self.on_ground & (x[:, 2] > h + LIFTOFF_HEIGHT)
        for i in np.flatnonzero(up):
            self.events.append((int(i), "liftoff", self.t, float(x[i, 5])))
            self.on_ground[i] = False

    def ground_summary(self, ids):
        """The ground's part of metrics.json (None without a ground plane): its height, every
        touchdown and liftoff by agent id, and who is on the ground at the end."""
        if self.ground is None:
            return None
        ev = [{"agent": ids[i], "event": e, "t": round(t, 9), "vz_mps": v} for i, e, t, v in self.events]
        return {
            "height": self.ground,
            "events": ev,
            "on_ground_at_end": [ids[i] for i in np.flatnonzero(self.on_ground)],
        }
