"""Attitude control of agent i, Section V, eqs. (42)-(49) corrected (eq. 45 with xdot_5d,
eq. 49 with g(x5)^T; docs/DERIVATIONS.md). Readable twin: :class:`blf_core.control.laws.AttitudeController`.

x5 = [phi, theta, psi] (rad) and x6 = [p, q, r] (rad/s) are x[6:9] and x[9:12] of the
state row; xdot_5d and Adot_6 are backward differences from the samples kept in the agent
state (S_X5D1, S_X5D2, S_A61, S_A62, S_COUNT) over the elapsed times h1 (since the previous
sample) and h2 (between the two before); the lockstep has h1 = h2 = dt. At the first sample
xdot_5d is unknown (0), so the first A6 lacks its feedforward g^-1 xdot_5d; at the second
that sample is re-evaluated with the xdot_5d then known (from the attitude kept in S_X50),
so that Adot_6 carries no jump of size g^-1 xdot_5d / dt (docs/DERIVATIONS.md, "Time
derivatives").
"""

import math

import numpy as np

from .command_filter import filter_accel, filter_advance
from .jit import kernel
from .layout import PP_B, S_A61, S_A62, S_COUNT, S_PREV_U, S_X50, S_X5D1, S_X5D2
from .plant import omega_r, rate_drift


@kernel
def backward_difference(v, prev, prev2, count, h1, h2, out):
    """d/dt of a 3-vector v from its *count* previous samples prev (h1 s before v) and prev2
    (h2 s before prev) (laws.BackwardDifference: second order once two exist, first order
    with one, 0 at the first sample).

    Equal steps h1 = h2 = h: (3 v - 4 prev + prev2) / (2 h). Unequal steps (an asynchronous
    agent's ticks): the second-order formula of the parabola through the three samples,
    ``(2 h1 + h2) / (h1 (h1 + h2)) v - (h1 + h2) / (h1 h2) prev + h1 / (h2 (h1 + h2)) prev2``,
    which is the equal-step one for h1 = h2 (docs/DERIVATIONS.md, "Elapsed time")."""
    uniform = h1 == h2
    c0 = (2.0 * h1 + h2) / (h1 * (h1 + h2))
    c1 = (h1 + h2) / (h1 * h2)
    c2 = h1 / (h2 * (h1 + h2))
    for c in range(3):
        if count >= 2.0:
            if uniform:
                out[c] = (3.0 * v[c] - 4.0 * prev[c] + prev2[c]) / (2.0 * h1)
            else:
                out[c] = c0 * v[c] - c1 * prev[c] + c2 * prev2[c]
        elif count == 1.0:
            out[c] = (v[c] - prev[c]) / h1
        else:
            out[c] = 0.0


@kernel
def attitude_margin(x, x5d, kb5, e5):
    """e5 = x5 - x5d into e5 (3,) and a_b5 = kb5^2 - |e5|^2 (eq. 43), rad^2."""
    for c in range(3):
        e5[c] = x[6 + c] - x5d[c]
    return kb5 * kb5 - (e5[0] * e5[0] + e5[1] * e5[1] + e5[2] * e5[2])


@kernel
def g_inverse(phi, theta, b0, b1, b2, out):
    """g(x5)^-1 b into out (3,) for the attitude (phi, theta):
    g^-1 = [[1, 0, -sin th], [0, cos phi, sin phi cos th], [0, -sin phi, cos phi cos th]]."""
    sp, cp = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    out[0] = b0 - st * b2
    out[1] = cp * b1 + sp * ct * b2
    out[2] = -sp * b1 + cp * ct * b2


@kernel
def virtual_rates(x, x5d_dot, e5, k5w, out):
    """A6 = g(x5)^-1 (xdot_5d - k5 a_b5 e5) of eq. (45) into out (3,), rad/s; k5w = k5 a_b5."""
    g_inverse(x[6], x[7], x5d_dot[0] - k5w * e5[0], x5d_dot[1] - k5w * e5[1], x5d_dot[2] - k5w * e5[2], out)


@kernel
def torques(x, e5, ab5, A6, A6_dot, om, k6, pp, out):
    """[tau_phi, tau_theta, tau_psi] of eq. (49) into out (3,), N m:
    ``B6^-1 (-f(x6) + Adot6 - g(x5)^T e5 / a_b5 - k6 (x6 - A6))``."""
    sp, cp = math.sin(x[6]), math.cos(x[6])
    st, ct = math.sin(x[7]), math.cos(x[7])
    p, q, r = x[9], x[10], x[11]
    f0, f1, f2 = rate_drift(x, om, pp)
    tt = st / ct
    g0 = e5[0]  # g(x5)^T e5
    g1 = sp * tt * e5[0] + cp * e5[1] + sp / ct * e5[2]
    g2 = cp * tt * e5[0] - sp * e5[1] + cp / ct * e5[2]
    out[0] = (-f0 + A6_dot[0] - g0 / ab5 - k6 * (p - A6[0])) / pp[PP_B]
    out[1] = (-f1 + A6_dot[1] - g1 / ab5 - k6 * (q - A6[1])) / pp[PP_B + 1]
    out[2] = (-f2 + A6_dot[2] - g2 / ab5 - k6 * (r - A6[2])) / pp[PP_B + 2]


@kernel
def attitude_control(x, x5d, e5, ab5, k5, k6, pp, h1, h2, S, A6, out):
    """Torques (3,) of eqs. (45)-(49) into *out* for the desired attitude x5d (3,), given
    e5 and a_b5 > 0 (attitude_margin); A6 (3,) receives eq. (45)'s value. Omega_r comes
    from the previous input in S, the backward differences from S's samples over the elapsed
    times h1, h2 s (backward_difference). S is written only at the start-up (module
    docstring): the first sample's attitude, then its A6 re-evaluated."""
    x5d_dot = np.empty(3)
    cnt = S[S_COUNT]
    backward_difference(x5d, S[S_X5D1 : S_X5D1 + 3], S[S_X5D2 : S_X5D2 + 3], cnt, h1, h2, x5d_dot)
    virtual_rates(x, x5d_dot, e5, k5 * ab5, A6)
    if cnt == 0.0:
        for c in range(3):
            S[S_X50 + c] = x[6 + c]
    elif cnt == 1.0:
        ff = np.empty(3)
        g_inverse(S[S_X50], S[S_X50 + 1], x5d_dot[0], x5d_dot[1], x5d_dot[2], ff)
        for c in range(3):
            S[S_A61 + c] += ff[c]
    A6_dot = np.empty(3)
    backward_difference(A6, S[S_A61 : S_A61 + 3], S[S_A62 : S_A62 + 3], cnt, h1, h2, A6_dot)
    om = omega_r(S[S_PREV_U : S_PREV_U + 4], pp)
    torques(x, e5, ab5, A6, A6_dot, om, k6, pp, out)


@kernel
def advance_attitude(S, x5d, A6, u):
    """Shift the backward-difference samples of x5d and A6 and store the input u (4,) of step k."""
    for c in range(3):
        S[S_X5D2 + c] = S[S_X5D1 + c]
        S[S_X5D1 + c] = x5d[c]
        S[S_A62 + c] = S[S_A61 + c]
        S[S_A61 + c] = A6[c]
    for c in range(4):
        S[S_PREV_U + c] = u[c]
    S[S_COUNT] = S[S_COUNT] + 1.0


# ---------------------------------------------------------------- the robust form's attitude loop
@kernel
def filtered_reference(x, x5d, wn, zeta, rate, h1, S, c0, xr, zr, zr_dot):
    """The command filter's reference xr (rad), its rate zr and acceleration zr_dot (3,) at this
    control (kernels.command_filter): at the first control the measured attitude at rest, later
    the filter state kept at S[c0:c0 + 6] advanced over h1 s with the previous x5d (S_X5D1)
    held. zr_dot is the filter's rate with this control's x5d. S is not written."""
    first = S[S_COUNT] == 0.0
    for c in range(3):
        if first:
            xr[c], zr[c] = x[6 + c], 0.0
        else:
            xr[c], zr[c] = filter_advance(S[c0 + c], S[c0 + 3 + c], S[S_X5D1 + c], wn, zeta, rate, h1)
        zr_dot[c] = filter_accel(xr[c], zr[c], x5d[c], wn, zeta, rate)


@kernel
def exact_virtual_rates(x, zr, zr_dot, e5, ab5, k5, A6, A6_dot):
    """A6 = g(x5)^-1 b, b = zr - k5 a_b5 e5 (eq. 45 with the filtered reference), and its exact
    time derivative into A6, A6_dot (3,): with x5dot = g(x5) x6, edot5 = x5dot - zr,
    adot_b5 = -2 e5 . edot5, bdot = zr_dot - k5 (adot_b5 e5 + a_b5 edot5) and
    d/dt g^-1 = dg^-1/dphi phidot + dg^-1/dtheta thetadot (docs/DERIVATIONS.md, "The robust form")."""
    sp, cp = math.sin(x[6]), math.cos(x[6])
    st, ct = math.sin(x[7]), math.cos(x[7])
    p, q, r = x[9], x[10], x[11]
    x5dot0 = p + sp * st / ct * q + cp * st / ct * r  # g(x5) x6, eq. (42)
    x5dot1 = cp * q - sp * r
    x5dot2 = sp / ct * q + cp / ct * r
    ed0, ed1, ed2 = x5dot0 - zr[0], x5dot1 - zr[1], x5dot2 - zr[2]
    abd = -2.0 * (e5[0] * ed0 + e5[1] * ed1 + e5[2] * ed2)
    kw = k5 * ab5
    b0, b1, b2 = zr[0] - kw * e5[0], zr[1] - kw * e5[1], zr[2] - kw * e5[2]
    bd0 = zr_dot[0] - k5 * (abd * e5[0] + ab5 * ed0)
    bd1 = zr_dot[1] - k5 * (abd * e5[1] + ab5 * ed1)
    bd2 = zr_dot[2] - k5 * (abd * e5[2] + ab5 * ed2)
    g_inverse(x[6], x[7], b0, b1, b2, A6)
    g_inverse(x[6], x[7], bd0, bd1, bd2, A6_dot)
    # + (d/dt g^-1) b: g^-1 = [[1, 0, -s_th], [0, c_phi, s_phi c_th], [0, -s_phi, c_phi c_th]]
    A6_dot[0] += -ct * x5dot1 * b2
    A6_dot[1] += (-sp * b1 + cp * ct * b2) * x5dot0 - sp * st * x5dot1 * b2
    A6_dot[2] += (-cp * b1 - sp * ct * b2) * x5dot0 - cp * st * x5dot1 * b2


@kernel
def filtered_attitude_control(x, xr, zr, zr_dot, e5, ab5, k5, k6, pp, S, A6, out):
    """Torques (3,) of eq. (49) into *out* for the filtered reference xr (filtered_reference),
    given e5 = x5 - xr and a_b5 > 0 (attitude_margin against xr); A6 (3,) receives eq. (45)'s
    value. Adot6 is exact (exact_virtual_rates): no backward difference. S is not written."""
    A6_dot = np.empty(3)
    exact_virtual_rates(x, zr, zr_dot, e5, ab5, k5, A6, A6_dot)
    om = omega_r(S[S_PREV_U : S_PREV_U + 4], pp)
    torques(x, e5, ab5, A6, A6_dot, om, k6, pp, out)


@kernel
def advance_filtered_reference(S, c0, xr, zr):
    """Keep the command filter's state of this control at S[c0:c0 + 6] (advanced at the next)."""
    for c in range(3):
        S[c0 + c] = xr[c]
        S[c0 + 3 + c] = zr[c]
