"""The quadcopter plant, eqs. (6)-(8): rotor saturation, relative rotor speed, state
derivative, RK4 step, state test. Readable twin: :mod:`blf_core.control.reference` (``derivative``, ``plant_step``).

State rows x (12,) and inputs u (4,) as in :mod:`blf_core.model.dynamics`; plant parameters
pp (PLANT_LEN,) as in :mod:`.layout`.
"""

import math

import numpy as np

from blf_core.params import G
from .jit import kernel
from .layout import PP_A1, PP_ARM, PP_B, PP_FMAX, PP_KD, PP_KF, PP_MASS, PP_MIXER


@kernel
def rotor_forces(u, pp, f):
    """The four rotor thrusts (N) that make the input u (4,) through the mixer, into f (4,)
    (dynamics.rotor_thrusts; without a mixer the yaw torque's split is taken as none)."""
    yaw = u[3] * (pp[PP_KF] / pp[PP_KD]) if pp[PP_MIXER] != 0.0 else 0.0
    f13, f24 = 0.5 * (u[0] + yaw), 0.5 * (u[0] - yaw)
    tt, tp = u[2] / pp[PP_ARM], u[1] / pp[PP_ARM]
    f[0], f[1], f[2], f[3] = 0.5 * (f13 - tt), 0.5 * (f24 - tp), 0.5 * (f13 + tt), 0.5 * (f24 + tp)


@kernel
def rotor_clip(u, pp, f, ua):
    """The input the rotors make from the command u (4,): each rotor thrust clipped to
    [0, PP_FMAX], mixed back into ua (4,) (dynamics.saturate_rotors). f (4,) is scratch space
    (left holding the commanded thrusts). Returns the number of rotors clipped (0..4)."""
    rotor_forces(u, pp, f)
    fmax = pp[PP_FMAX]
    n = 0
    for j in range(4):
        if not 0.0 <= f[j] <= fmax:  # a NaN counts as clipped, as in saturate_rotors
            n += 1
    if n == 0:
        for c in range(4):
            ua[c] = u[c]
        return 0
    g0 = min(max(f[0], 0.0), fmax)
    g1 = min(max(f[1], 0.0), fmax)
    g2 = min(max(f[2], 0.0), fmax)
    g3 = min(max(f[3], 0.0), fmax)
    ua[0] = g0 + g1 + g2 + g3
    ua[1] = pp[PP_ARM] * (g3 - g1)
    ua[2] = pp[PP_ARM] * (g2 - g0)
    ua[3] = (g0 - g1 + g2 - g3) * (pp[PP_KD] / pp[PP_KF]) if pp[PP_MIXER] != 0.0 else u[3]
    return n


@kernel
def rotor_stats(U, PP, out):
    """Per agent of the commands U (N, 4): rotors clipped (0..4), largest and smallest commanded
    rotor thrust (N), into out (N, 3)."""
    f = np.empty(4)
    ua = np.empty(4)
    for i in range(U.shape[0]):
        out[i, 0] = rotor_clip(U[i], PP[i], f, ua)
        out[i, 1] = max(max(f[0], f[1]), max(f[2], f[3]))
        out[i, 2] = min(min(f[0], f[1]), min(f[2], f[3]))


@kernel
def omega_r(u, pp):
    """Omega_r = w1 - w2 + w3 - w4 of eq. (6), rad/s, from the input u (4,) through the mixer;
    0 without one (dynamics.relative_rotor_speed, the same operations)."""
    if pp[PP_MIXER] == 0.0:
        return 0.0
    kf, kd, arm = pp[PP_KF], pp[PP_KD], pp[PP_ARM]
    s = u[0] / kf
    d13 = u[3] / kd
    w13 = 0.5 * (s + d13)
    w24 = 0.5 * (s - d13)
    d31 = u[2] / (arm * kf)
    d42 = u[1] / (arm * kf)
    w1s, w3s = 0.5 * (w13 - d31), 0.5 * (w13 + d31)
    w2s, w4s = 0.5 * (w24 - d42), 0.5 * (w24 + d42)
    return (
        math.sqrt(w1s if w1s > 0.0 else 0.0)
        - math.sqrt(w2s if w2s > 0.0 else 0.0)
        + math.sqrt(w3s if w3s > 0.0 else 0.0)
        - math.sqrt(w4s if w4s > 0.0 else 0.0)
    )


@kernel
def rate_drift(x, om, pp):
    """f(x6) of eq. (6) for the state x (12,): the body-rate accelerations without input,
    rad/s^2, as a 3-tuple (dynamics.rate_drift)."""
    p, q, r = x[9], x[10], x[11]
    a1, a2, a3, a4, a5 = pp[PP_A1], pp[PP_A1 + 1], pp[PP_A1 + 2], pp[PP_A1 + 3], pp[PP_A1 + 4]
    return a1 * q * r - a2 * om * q, a3 * p * r + a4 * om * p, a5 * p * q


@kernel
def derivative(x, u, om, pp, out):
    """xdot (12,) of one agent into *out*, eqs. (6)-(8) (reference.derivative, the same operations)."""
    sphi, cphi = math.sin(x[6]), math.cos(x[6])
    sth, cth = math.sin(x[7]), math.cos(x[7])
    spsi, cpsi = math.sin(x[8]), math.cos(x[8])
    p, q, r = x[9], x[10], x[11]
    out[0], out[1], out[2] = x[3], x[4], x[5]
    f = u[0] / pp[PP_MASS]
    out[3] = f * (cpsi * sth * cphi + spsi * sphi)  # eq. (8)
    out[4] = f * (spsi * sth * cphi - cpsi * sphi)
    out[5] = -G + f * cphi * cth
    tth = sth / cth
    out[6] = p + sphi * tth * q + cphi * tth * r  # eq. (7)
    out[7] = cphi * q - sphi * r
    out[8] = (sphi * q + cphi * r) / cth
    f0, f1, f2 = rate_drift(x, om, pp)  # eq. (6): f(x6) + B6 u
    out[9] = f0 + pp[PP_B] * u[1]
    out[10] = f1 + pp[PP_B + 1] * u[2]
    out[11] = f2 + pp[PP_B + 2] * u[3]


@kernel
def rk4_stage(x, h, k_prev, u, om, pp, y, k_out):
    """One RK4 stage: k_out = xdot at y = x + h k_prev (y is scratch space)."""
    for c in range(12):
        y[c] = x[c] + h * k_prev[c]
    derivative(y, u, om, pp, k_out)


@kernel
def rk4_step(X, U, PP, dt, out):
    """One RK4 step of dt seconds of N agents: X (N, 12), commands U (N, 4) held (each agent's
    rotors clipped, rotor_clip), PP (N, PLANT_LEN) -> out (N, 12)."""
    n = X.shape[0]
    k1 = np.empty(12)
    k2 = np.empty(12)
    k3 = np.empty(12)
    k4 = np.empty(12)
    y = np.empty(12)
    f = np.empty(4)
    u = np.empty(4)
    h = 0.5 * dt
    for i in range(n):
        x, pp = X[i], PP[i]
        rotor_clip(U[i], pp, f, u)  # what the rotors make of the command
        om = omega_r(u, pp)
        derivative(x, u, om, pp, k1)
        rk4_stage(x, h, k1, u, om, pp, y, k2)
        rk4_stage(x, h, k2, u, om, pp, y, k3)
        rk4_stage(x, dt, k3, u, om, pp, y, k4)
        s = dt / 6.0
        for c in range(12):
            out[i, c] = x[c] + s * (k1[c] + 2.0 * k2[c] + 2.0 * k3[c] + k4[c])


@kernel
def state_fault(X, cos_min):
    """(code, agent index): 0 if every state of X (N, 12) is finite with |cos(theta)| >= cos_min,
    1 for a non-finite state, 2 for a singular attitude (dynamics.check_state)."""
    for i in range(X.shape[0]):
        for c in range(12):
            if not math.isfinite(X[i, c]):
                return 1, i
    for i in range(X.shape[0]):
        if abs(math.cos(X[i, 7])) < cos_min:
            return 2, i
    return 0, -1
