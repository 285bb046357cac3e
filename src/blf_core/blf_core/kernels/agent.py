"""The distributed agent's step (Table 1 and Sections IV-V) as a composition of the named
kernels of :mod:`.consensus_filters`, :mod:`.altitude`, :mod:`.translation` and
:mod:`.attitude`; and the offline engine's one-call step of N agents.
Readable twin: :class:`blf_core.control.reference.ReferenceAgent`, step for step.
"""

import math

import numpy as np

from .altitude import stabilizing_function, thrust
from .attitude import (
    advance_attitude,
    advance_filtered_reference,
    attitude_control,
    attitude_margin,
    filtered_attitude_control,
    filtered_reference,
)
from .consensus_filters import (
    advance_filters,
    alpha2_filter_rates,
    alpha4_filter_rates,
    filter_output,
    formation_margin,
    laplacian_row,
    neighbour_weight,
    own_resolvent,
    tracking_margin,
)
from .jit import kernel
from .layout import (
    BAD_AB1,
    BAD_AB3,
    BAD_AB5,
    BAD_AE1,
    BAD_AE3,
    D_AB1,
    D_AB3,
    D_AB5,
    D_AE1,
    D_AE3,
    D_ALPHA2,
    D_ALPHA4,
    D_SAT,
    D_X5D,
    GAIN_K1,
    GAIN_K2,
    GAIN_K3,
    GAIN_K4,
    GAIN_K5,
    GAIN_K6,
    GAIN_KB1,
    GAIN_KB3,
    GAIN_KB5,
    GAIN_KE1,
    GAIN_KE3,
    GAIN_TILT,
    GAINS_LEN,
    M_E1,
    M_E1D,
    M_E3,
    M_E3D,
    M_ID,
    M_QA2,
    M_QAB1,
    M_QAB3,
    M_QAE1,
    M_QAE3,
    M_RAE1,
    M_RAE3,
    M_STEP,
    OK,
    P_CF,
    P_CF_RATE,
    P_CF_WN,
    P_CF_ZETA,
    P_DT,
    P_AGE,
    P_FD,
    P_GAINS,
    P_H1,
    P_H2,
    P_N,
    P_NF,
    P_ROWS,
    P_YAW,
    PLANT_LEN,
    PLANT_P,
    PP_MASS,
    S_QA2,
    S_QAB1,
    S_QAB3,
    S_QAE1,
    S_QAE3,
    S_RAE1,
    S_RAE3,
    THRUST_NOT_POSITIVE,
)
from .translation import desired_angles, virtual_input_axis


@kernel
def agent_publish(step, agent_id, x, pd, vd, S, out):
    """Message row of step k into *out* (msg_len,) from the own state x (12,), the desired
    pd (m), vd (m/s) (3,) and the agent state S: errors, their rates, the filter states."""
    n = (out.shape[0] - M_QA2) // 6  # msg_len(N) = 14 + 6 N
    out[M_STEP] = step
    out[M_ID] = agent_id
    out[M_E1] = x[2] - pd[2]
    out[M_E3] = x[0] - pd[0]
    out[M_E3 + 1] = x[1] - pd[1]
    out[M_E1D] = x[5] - vd[2]
    out[M_E3D] = x[3] - vd[0]
    out[M_E3D + 1] = x[4] - vd[1]
    out[M_QAB1] = S[S_QAB1]
    out[M_QAE1] = S[S_QAE1]
    out[M_RAE1] = S[S_RAE1]
    out[M_QAB3] = S[S_QAB3]
    out[M_QAE3] = S[S_QAE3]
    out[M_RAE3] = S[S_RAE3]
    for r in range(6 * n):  # q_alpha2, q_alpha4, then the row inputs of step - 1
        out[M_QA2 + r] = S[S_QA2 + r]


@kernel
def estimates_fault(ab1, ae1, ab3, ae3):
    """(OK, 0.0), or the status of the first estimate that is not finite and positive, with its value."""
    if not (0.0 < ab1 < math.inf):
        return BAD_AB1, ab1
    if not (0.0 < ae1 < math.inf):
        return BAD_AE1, ae1
    if not (0.0 < ab3 < math.inf):
        return BAD_AB3, ab3
    if not (0.0 < ae3 < math.inf):
        return BAD_AE3, ae3
    return OK, 0.0


@kernel
def margin_estimates(w, wf, me, nb, S, K, nf, R):
    """Table 1 steps 1-2 (a_b1, a_e1) and Section IV-B.1 (a_b3, a_e3) from the own and the
    neighbours' rows, the weights a_ij (w) and the filters' (wf); their filters' rates into R.

    Returns (code, value, ab1, ae1, ab3, ae3, ab1d, ae1d, ab3d, ae3d, r_ae1, r_ae3): code OK and
    value 0.0, or the first estimate that is not finite and positive (estimates_fault); R is
    written only on OK.
    """
    ab1, ab1d, dq_ab1 = tracking_margin(wf, me, nb, M_E1, M_E1D, 1, M_QAB1, S[S_QAB1], K[GAIN_KB1], nf)
    ae1, ae1d, dq_ae1, r_ae1 = formation_margin(
        w, wf, me, nb, M_E1, M_E1D, 1, M_QAE1, M_RAE1, S[S_QAE1], S[S_RAE1], K[GAIN_KE1], nf
    )
    ab3, ab3d, dq_ab3 = tracking_margin(wf, me, nb, M_E3, M_E3D, 2, M_QAB3, S[S_QAB3], K[GAIN_KB3], nf)
    ae3, ae3d, dq_ae3, r_ae3 = formation_margin(
        w, wf, me, nb, M_E3, M_E3D, 2, M_QAE3, M_RAE3, S[S_QAE3], S[S_RAE3], K[GAIN_KE3], nf
    )
    code, value = estimates_fault(ab1, ae1, ab3, ae3)
    if code == OK:
        R[S_QAB1], R[S_QAE1], R[S_QAB3], R[S_QAE3] = dq_ab1, dq_ae1, dq_ab3, dq_ae3
    return code, value, ab1, ae1, ab3, ae3, ab1d, ae1d, ab3d, ae3d, r_ae1, r_ae3


@kernel
def alpha2_filters(i, w, me, nb, wsum, V, lam, cols, ae1, ab1, ae1d, ab1d, q, dq, rows, r_prev, r_now):
    """Table 1 steps 3 and 5 for alpha_2: the columns of the agent's own M_i (own_resolvent),
    the rates of the per-row filters into dq (N,) and the own inputs into r_now (N,)
    (alpha2_filter_rates).

    q (N,): the filter states; r_prev (N,): the own row inputs of step k - 1.
    Returns (l_i, d/dt l_i) of the own row (filter_output), the l of eq. (37).
    """
    n = q.shape[0]
    e1, e1d = me[M_E1], me[M_E1D]
    M1 = np.empty((n, cols.shape[0]))
    M1ii_dot = own_resolvent(i, V, lam, cols, ae1, ab1, ae1d, ab1d, M1)
    alpha2_filter_rates(w, nb, wsum, M1, e1, q, dq, rows, r_prev, r_now)
    return filter_output(q[i], dq[i], M1[i, 0], M1ii_dot, e1, e1d)


@kernel
def alpha4_filters(i, w, me, nb, wsum, V, lam, cols, ae3, ab3, ae3d, ab3d, q, dq, rows, r_prev, r_now):
    """Table 1 steps 3 and 5 for alpha_4 (Section IV-B.2): as :func:`alpha2_filters` with the
    2-vector rows [x, y] (q, dq, r_prev, r_now of shape (2N,)) and M_i kron I2.

    Returns (l_ix, d/dt l_ix, l_iy, d/dt l_iy) of the own row, the l of eq. (40).
    """
    n = q.shape[0] // 2
    e3x, e3y = me[M_E3], me[M_E3 + 1]
    M3 = np.empty((n, cols.shape[0]))
    M3ii_dot = own_resolvent(i, V, lam, cols, ae3, ab3, ae3d, ab3d, M3)
    alpha4_filter_rates(w, nb, wsum, M3, e3x, e3y, q, dq, rows, r_prev, r_now)
    l4x, l4x_dot = filter_output(q[2 * i], dq[2 * i], M3[i, 0], M3ii_dot, e3x, me[M_E3D])
    l4y, l4y_dot = filter_output(q[2 * i + 1], dq[2 * i + 1], M3[i, 0], M3ii_dot, e3y, me[M_E3D + 1])
    return l4x, l4x_dot, l4y, l4y_dot


@kernel
def altitude_control(x, vd, ad, me, nb, w, wsum, nf, K, pp, ab1, ae1, ab1d, ae1d, l2, l2_dot):
    """Table 1 step 4: alpha_2 of eq. (37) and the thrust u1 of eq. (35), N.

    x (12,): the own state; vd, ad (3,): the desired velocity and acceleration; me, nb, w,
    wsum: the own and the neighbours' message rows, their weights and its sum; K, pp: the
    gains and the plant parameters; the estimates and the alpha_2 filter's output l2, l2_dot.
    Returns (OK, u1, alpha2), or (code, value, alpha2) of the failed check: thrust's, or
    THRUST_NOT_POSITIVE with u1.
    """
    e1 = me[M_E1]
    alpha2, alpha2_dot = stabilizing_function(vd[2], ad[2], nf, K[GAIN_K1], ab1, ae1, ab1d, ae1d, l2, l2_dot)
    code, u1 = thrust(
        alpha2_dot,
        e1,
        x[5] - alpha2,
        ab1,
        ae1,
        laplacian_row(w, nb, M_E1, e1, wsum),
        K[GAIN_K2],
        pp[PP_MASS],
        x[6],
        x[7],
    )
    if code != OK:
        return code, u1, alpha2
    if not (u1 > 0.0):
        return THRUST_NOT_POSITIVE, u1, alpha2
    return OK, u1, alpha2


DELAY_DAMPING_MAX = 4.0
"""The delay damping is capped at this many omega (1/s per rad/s): beyond, no velocity gain
holds the mode (docs/DERIVATIONS.md, "Rows with their age")."""


@kernel
def delay_damping(omega, age):
    """1/s: the least velocity gain k that keeps e'' + k e' + omega^2 (e + age e')(t - age) = 0
    stable: a coupling of stiffness omega^2 (rad/s) formed from rows *age* s old and carried to
    now by their rates (the first-order hold), all of it delayed (the worst case). At the
    crossing s = i W: W^2 = omega^2 sqrt(1 + (age W)^2) cos(p), k = W tan(p), p = W age -
    atan(age W) (docs/DERIVATIONS.md, "Rows with their age"); W by bisection on [omega, W_hi],
    W_hi^2 = omega^2 (1 + age W_hi). 0 for age 0; about omega (omega age)^3 / 3 for small
    ages; at most DELAY_DAMPING_MAX omega."""
    if not (age > 0.0):
        return 0.0
    K = omega * omega
    cap = DELAY_DAMPING_MAX * omega
    x = omega * age
    if not (math.cos(x) + x * math.sin(x) > 1.0):  # f(omega) <= 0 (omega age beyond about 2.3)
        return cap
    lo = omega
    hi = 0.5 * (K * age + math.sqrt(K * K * age * age + 4.0 * K))
    for _ in range(60):  # f(W) = K sqrt(1 + (age W)^2) cos(p) - W^2: > 0 at omega, <= 0 at hi
        w = 0.5 * (lo + hi)
        y = age * w
        if K * math.sqrt(1.0 + y * y) * math.cos(y - math.atan(y)) - w * w > 0.0:
            lo = w
        else:
            hi = w
    w = 0.5 * (lo + hi)
    p = age * w - math.atan(age * w)
    if p >= 0.5 * math.pi:
        return cap
    return min(cap, w * math.tan(p))


@kernel
def formation_damping(k4, zeta_f, lam, ae3, age):
    """The velocity gain of eq. (38): k4, or in the robust form (zeta_f > 0 or age > 0) at least
    2 zeta_f omega_f with omega_f = sqrt(lambda_max(L) / a_e3), the frequency of the fastest
    formation mode (docs/DERIVATIONS.md, "Why large graphs oscillate"), plus what rows of *age*
    s take from it (:func:`delay_damping`); a_e3 > 0 is the own estimate."""
    if not (zeta_f > 0.0) and not (age > 0.0):
        return k4
    lam_max = 0.0
    for k in range(lam.shape[0]):
        lam_max = max(lam_max, lam[k])
    omega = math.sqrt(lam_max / ae3)
    return max(k4, 2.0 * zeta_f * omega + delay_damping(omega, age))


@kernel
def translational_control(
    x, vd, ad, me, nb, w, wsum, nf, K, pp, u1, ab3, ae3, ab3d, ae3d, l4x, l4x_dot, l4y, l4y_dot, k4
):
    """Eqs. (40), (38), (41): alpha_4 per axis, the virtual input u_v with mu = m / u1 (u1 > 0)
    and the desired roll and pitch it asks for.

    Arguments as :func:`altitude_control`'s, with the translational estimates, the alpha_4
    filter's outputs and the velocity gain k4 (formation_damping). Returns (alpha4x, alpha4y,
    phi_d, theta_d, saturated).
    """
    e3x, e3y = me[M_E3], me[M_E3 + 1]
    alpha4x, alpha4x_dot = stabilizing_function(vd[0], ad[0], nf, K[GAIN_K3], ab3, ae3, ab3d, ae3d, l4x, l4x_dot)
    alpha4y, alpha4y_dot = stabilizing_function(vd[1], ad[1], nf, K[GAIN_K3], ab3, ae3, ab3d, ae3d, l4y, l4y_dot)
    mu = pp[PP_MASS] / u1
    ux = virtual_input_axis(mu, alpha4x_dot, e3x, x[3] - alpha4x, ab3, ae3, laplacian_row(w, nb, M_E3, e3x, wsum), k4)
    uy = virtual_input_axis(
        mu, alpha4y_dot, e3y, x[4] - alpha4y, ab3, ae3, laplacian_row(w, nb, M_E3 + 1, e3y, wsum), k4
    )
    phi_d, theta_d, sat = desired_angles(ux, uy, x[8], K[GAIN_TILT])
    return alpha4x, alpha4y, phi_d, theta_d, sat


@kernel
def attitude_stage(n, x, x5d, K, pp, P, S, A6, xr, zr, tau):
    """Section V, eqs. (42)-(49): the torques into tau (3,) and A6 (3,), tracking x5d (the
    paper) or its command-filtered reference (the robust form, P_CF; kernels.command_filter),
    which xr (3,) and its rate zr (3,) receive (xr = x5d in the paper form).
    Returns a_b5; tau is written only when a_b5 > 0. S is not written."""
    zr_dot = np.zeros(3)
    if P[P_CF] > 0.0:
        c0 = S_QA2 + 6 * n  # layout.s_filter(N)
        filtered_reference(x, x5d, P[P_CF_WN], P[P_CF_ZETA], P[P_CF_RATE], P[P_H1], S, c0, xr, zr, zr_dot)
    else:
        for c in range(3):
            xr[c] = x5d[c]
    e5 = np.empty(3)
    ab5 = attitude_margin(x, xr, K[GAIN_KB5], e5)
    if not (0.0 < ab5 < math.inf):
        return ab5
    if P[P_CF] > 0.0:
        filtered_attitude_control(x, xr, zr, zr_dot, e5, ab5, K[GAIN_K5], K[GAIN_K6], pp, S, A6, tau)
    else:
        attitude_control(x, x5d, e5, ab5, K[GAIN_K5], K[GAIN_K6], pp, P[P_H1], P[P_H2], S, A6, tau)
    return ab5


@kernel
def agent_control(i, x, vd, ad, me, nb, w, wf, lam, V, cols, P, S, u_out, D, R):
    """Control of agent index i at step k; advances its state S to k + 1.

    Parameters
    ----------
    i : int
        The agent's index in the graph.
    x : (12,)          own state of step k
    vd, ad : (3,)      own desired velocity (m/s) and acceleration (m/s^2) of step k
    me : (msg_len,)    own message row of step k (agent_publish)
    nb : (deg, msg_len) the neighbours' message rows of step k, in the order of *w*
    w : (deg,)         weights a_ij
    wf : (deg,)        the consensus filters' weights (control.distributed.consensus_weights)
    lam, V : (N,), (N, N)  eigen-decomposition L = V diag(lam) V^T
    cols : (1 + deg,)  [i, neighbour indices]: the columns of M this agent needs
    P : (P_LEN,)       parameters (layout.agent_params);  S : (state_len,) state, updated on success
    u_out : (4,)       [u1, tau_phi, tau_theta, tau_psi], N and N m
    D : (D_LEN,)       diagnostics
    R : (state_len,)   receives the filter rates qdot(k) in S's layout (S advanced by P[P_DT] R)

    Returns
    -------
    (code, value): OK and 0.0, or the failed check and the offending value (S, u_out, D untouched).
    """
    n, nf, dt = int(P[P_N]), P[P_NF], P[P_DT]
    K = P[P_GAINS : P_GAINS + GAINS_LEN]
    pp = P[PLANT_P : PLANT_P + PLANT_LEN]
    # ---- Table 1 steps 1-2 (a_b1, a_e1) and Section IV-B.1 (a_b3, a_e3)
    est = margin_estimates(w, wf, me, nb, S, K, nf, R)
    code, value, ab1, ae1, ab3, ae3, ab1d, ae1d, ab3d, ae3d, r_ae1, r_ae3 = est
    if code != OK:
        return code, value
    # ---- Table 1 steps 3, 5: per-row alpha filters with the agent's own M_i (kron I2 for alpha_4);
    #      the neighbours' inputs formed with M_i (paper) or as they published them (sum-preserving)
    wsum, wfsum = neighbour_weight(w), neighbour_weight(wf)
    q2, dq2 = S[S_QA2 : S_QA2 + n], R[S_QA2 : S_QA2 + n]
    q4, dq4 = S[S_QA2 + n : S_QA2 + 3 * n], R[S_QA2 + n : S_QA2 + 3 * n]
    rows = int(P[P_ROWS])
    r_prev = S[S_QA2 + 3 * n : S_QA2 + 6 * n]  # the own row inputs of step k - 1
    r_now = np.empty(3 * n)
    l2, l2_dot = alpha2_filters(
        i, wf, me, nb, wfsum, V, lam, cols, ae1, ab1, ae1d, ab1d, q2, dq2, rows, r_prev[:n], r_now[:n]
    )
    l4x, l4x_dot, l4y, l4y_dot = alpha4_filters(
        i, wf, me, nb, wfsum, V, lam, cols, ae3, ab3, ae3d, ab3d, q4, dq4, rows, r_prev[n:], r_now[n:]
    )
    # ---- Table 1 step 4: eqs. (37), (35), altitude
    code, u1, alpha2 = altitude_control(x, vd, ad, me, nb, w, wsum, nf, K, pp, ab1, ae1, ab1d, ae1d, l2, l2_dot)
    if code != OK:
        return code, u1
    # ---- eqs. (40), (38), (41): translational, then the desired attitude
    k4 = formation_damping(K[GAIN_K4], P[P_FD], lam, ae3, P[P_AGE])
    alpha4x, alpha4y, phi_d, theta_d, sat = translational_control(
        x, vd, ad, me, nb, w, wsum, nf, K, pp, u1, ab3, ae3, ab3d, ae3d, l4x, l4x_dot, l4y, l4y_dot, k4
    )
    # ---- Section V, eqs. (42)-(49): attitude
    x5d = np.array([phi_d, theta_d, P[P_YAW]])
    A6, xr, zr = np.empty(3), np.empty(3), np.zeros(3)
    ab5 = attitude_stage(n, x, x5d, K, pp, P, S, A6, xr, zr, u_out[1:])
    if not (0.0 < ab5 < math.inf):
        return BAD_AB5, ab5
    u_out[0] = u1
    # ---- diagnostics (x5d: eq. (41)'s; a_b5: against the reference tracked), then advance to k + 1
    D[D_AB1], D[D_AE1], D[D_AB3], D[D_AE3] = ab1, ae1, ab3, ae3
    D[D_ALPHA2], D[D_ALPHA4], D[D_ALPHA4 + 1] = alpha2, alpha4x, alpha4y
    D[D_X5D], D[D_X5D + 1], D[D_X5D + 2] = phi_d, theta_d, P[P_YAW]
    D[D_AB5] = ab5
    D[D_SAT] = 1.0 if sat else 0.0
    advance_filters(S, R, dt, r_ae1, r_ae3, r_now)
    if P[P_CF] > 0.0:
        advance_filtered_reference(S, S_QA2 + 6 * n, xr, zr)  # at layout.s_filter(N)
    advance_attitude(S, x5d, A6, u_out)
    return OK, 0.0


@kernel
def swarm_control(step, ids, X, PD, VD, AD, MSG, S, ptr, nbr, W, WF, lam, V, P, U, D):
    """Step k of N distributed agents in one call (the offline engine): each agent publishes
    its message row into MSG[i], then each computes its control from its neighbours' rows only.

    ptr, nbr, W, WF: neighbours of agent i are nbr[ptr[i]:ptr[i + 1]] with weights W[ptr[i]:ptr[i + 1]]
    and the filters' weights WF[ptr[i]:ptr[i + 1]].
    The per-agent arithmetic is agent_publish / agent_control, the functions the ROS agent node
    calls. Returns (code, agent index, value): OK, -1, 0.0 or the first agent's failed check.
    """
    n = X.shape[0]
    R = np.empty(S.shape[1])
    for i in range(n):
        agent_publish(step, ids[i], X[i], PD[i], VD[i], S[i], MSG[i])
    for i in range(n):
        a, b = ptr[i], ptr[i + 1]
        nb = np.empty((b - a, MSG.shape[1]))
        cols = np.empty(b - a + 1, dtype=np.int64)
        cols[0] = i
        for j in range(b - a):
            nb[j] = MSG[nbr[a + j]]
            cols[j + 1] = nbr[a + j]
        code, value = agent_control(
            i, X[i], VD[i], AD[i], MSG[i], nb, W[a:b], WF[a:b], lam, V, cols, P[i], S[i], U[i], D[i], R
        )
        if code != OK:
            return code, i, value
    return OK, -1, 0.0
