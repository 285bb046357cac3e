"""The command filter of the robust form's attitude loop (docs/DERIVATIONS.md, "The robust
form", after Farrell, Polycarpou, Sharma and Dong, IEEE TAC 54(6) 2009, eq. (10)): per axis,
the attitude reference x_c and its rate z follow the desired attitude x_d of eq. (41) through

    xdot_c = z,   zdot = 2 zeta wn (S_R(wn / (2 zeta) (x_d - x_c)) - z)

with S_R the clip to +-R (rad/s). Without the clip it is the critically damped (zeta = 1)
second-order low-pass; with it the reference's rate approaches at most R. x_c, z and zdot
are states and their derivatives, not differences: the attitude law that tracks x_c needs
no numerical derivative. Readable twin: :class:`blf_core.control.laws.CommandFilter`.

Between two controls the filter's input x_d is held (the zero-order hold of the agent's
own control) and the filter is advanced in m sub-steps (wn h / m <= 0.5, at most
MAX_SUBSTEPS), each integrated in closed form for the mode (linear, or rate-clipped at +-R)
of its start: exact while the mode does not change, stable for any elapsed time h; where
the clip switches inside a sub-step the error is of the sub-step's order (measured against
an ODE solver: up to 0.13 rad/s in z at wn h = 7.5).
"""

import math

from .jit import kernel

SUBSTEP = 0.5
"""Largest wn h of one sub-step (rad): where the mode of a sub-step is chosen."""
MAX_SUBSTEPS = 1000
"""At most this many sub-steps per control (a long gap takes longer ones: still stable)."""


@kernel
def filter_accel(xc, z, xd, wn, zeta, rate):
    """zdot of one axis (rad/s^2) at the reference xc (rad), its rate z (rad/s), the input xd."""
    v = wn / (2.0 * zeta) * (xd - xc)
    v = min(max(v, -rate), rate)
    return 2.0 * zeta * wn * (v - z)


@kernel
def linear_step(y, z, wn, zeta, h):
    """Exact step h of ydot = z, zdot = -wn^2 y - 2 zeta wn z (y = x_c - x_d): returns (y, z).
    exp(A h) = e^(mu h) (C I + S (A - mu I)), mu = -zeta wn, with C, S = cosh(d h), sinh(d h) / d
    for d^2 = wn^2 (zeta^2 - 1) > 0, cos and sin for d^2 < 0, 1 and h for d = 0."""
    mu = -zeta * wn
    d2 = wn * wn * (zeta * zeta - 1.0)
    if d2 > 1e-24:
        d = math.sqrt(d2)
        c, s = math.cosh(d * h), math.sinh(d * h) / d
    elif d2 < -1e-24:
        d = math.sqrt(-d2)
        c, s = math.cos(d * h), math.sin(d * h) / d
    else:
        c, s = 1.0, h
    e = math.exp(mu * h)
    y1 = e * (c * y + s * (zeta * wn * y + z))
    z1 = e * (c * z + s * (-wn * wn * y - zeta * wn * z))
    return y1, z1


@kernel
def clipped_step(xc, z, sign_rate, wn, zeta, h):
    """Exact step h with the rate command clipped at sign_rate = +-R: zdot = c (sign_rate - z),
    c = 2 zeta wn. Returns (xc, z)."""
    c = 2.0 * zeta * wn
    decay = math.exp(-c * h)
    dz = z - sign_rate
    return xc + sign_rate * h + dz * (1.0 - decay) / c, sign_rate + dz * decay


@kernel
def filter_advance(xc, z, xd, wn, zeta, rate, h):
    """Advance one axis over h s with the input xd held: returns (xc, z) at the end."""
    if not (h > 0.0):
        return xc, z
    m = min(MAX_SUBSTEPS, max(1, int(math.ceil(wn * h / SUBSTEP))))
    hs = h / m
    for _ in range(m):
        v = wn / (2.0 * zeta) * (xd - xc)
        if v > rate:
            xc, z = clipped_step(xc, z, rate, wn, zeta, hs)
        elif v < -rate:
            xc, z = clipped_step(xc, z, -rate, wn, zeta, hs)
        else:
            y, z = linear_step(xc - xd, z, wn, zeta, hs)
            xc = xd + y
    return xc, z
