"""Compiled per-step kernels: the distributed agent's control law, the plant's RK4
step and the true margins, as scalar loops that numba compiles.

Why: at N = 3 a step of the numpy form is ~60 small numpy calls per agent (1-3 us
of call overhead each, ~0.2 ms per agent-step); the same arithmetic as compiled
loops costs a few microseconds. The numpy forms stay the readable reference
(:class:`blf_core.distributed.ReferenceAgent`, :func:`blf_core.dynamics.derivative`,
:func:`blf_core.centralized.position_terms`); test_kernels.py checks the agent
kernels against ReferenceAgent along whole runs and the plant and truth kernels
against the numpy forms on random states.

One source, two ways to run it: with numba installed (and ``BLF_JIT`` not ``0``)
every function here is ``numba.njit(cache=True)``-compiled; otherwise the very
same functions run as plain Python (slow, but the same numbers). The kernels use
only + - * /, comparisons and ``math`` functions on float64 scalars, in a fixed
order, with no reductions handed to BLAS and no fast-math, so the compiled and the
interpreted run give bit-identical results (test_kernels.py checks that too; with
error_model="numpy" a division by zero would give inf/nan compiled but raise
interpreted: every divisor is checked non-zero first), and the ROS
agent nodes, which call the same compiled kernel through :class:`Agent`, give the
offline engine's numbers bit for bit.

Flat layouts (indices below are module constants):

- message row (``msg_len(n) = 14 + 3 n`` floats): what ``ConsensusState`` carries;
- agent state (``state_len(n) = 23 + 3 n``): filter states q (eq. 1), the a_e
  inputs of the previous step, the attitude law's backward-difference samples and
  the previous input (for Omega_r);
- agent parameters (``P_LEN``): gains, physical constants, dt, N;
- diagnostics (``D_LEN``): the estimates, alpha values, x5d, a_b5, saturation flag.

Errors are returned as a status code (``OK``, ``BAD_AB1`` ...) with the offending
value; :class:`blf_core.distributed.Agent` turns them into the usual exceptions.
"""
import math
import os

import numpy as np

from .params import G

B2_MIN = 1e-6
"""|cos(phi) cos(theta)| below this makes B2 of eq. (18) singular (laws.thrust too)."""

JIT = False
if os.environ.get("BLF_JIT", "1") != "0":
    try:
        import numba
        JIT = True
    except ImportError:          # plain Python, the same numbers (module docstring)
        pass


def kernel(fn):
    """numba.njit(cache=True) when numba is on, else the function itself."""
    if JIT:
        return numba.njit(cache=True, nogil=True, error_model="numpy")(fn)
    return fn


# ---------------------------------------------------------------- layouts
M_STEP, M_ID, M_E1, M_E3, M_E1D, M_E3D = 0, 1, 2, 3, 5, 6
M_QAB1, M_QAE1, M_RAE1, M_QAB3, M_QAE3, M_RAE3, M_QA2 = 8, 9, 10, 11, 12, 13, 14


def msg_len(n):
    """Length of a message row: 14 scalars, q_alpha2 (N), q_alpha4 (2N, rows [x, y])."""
    return 14 + 3 * n


S_QAB1, S_QAE1, S_QAB3, S_QAE3, S_RAE1, S_RAE3, S_COUNT = 0, 1, 2, 3, 4, 5, 6
S_PREV_U, S_X5D1, S_X5D2, S_A61, S_A62, S_QA2 = 7, 11, 14, 17, 20, 23


def state_len(n):
    """Length of an agent's state vector: 23 scalars, q_alpha2 (N), q_alpha4 (2N)."""
    return 23 + 3 * n


(P_N, P_DT, P_KB1, P_KE1, P_K1, P_K2, P_KB3, P_KE3, P_K3, P_K4, P_KB5, P_K5, P_K6, P_TILT,
 P_YAW) = range(15)
PLANT_P = 15            # the plant's parameters are the slice P[PLANT_P:], in this order:
PP_MASS, PP_A1, PP_B, PP_KF, PP_KD, PP_ARM, PP_MIXER = 0, 1, 6, 9, 10, 11, 12   # a1..a5, b (3)
PLANT_LEN = 13
P_LEN = PLANT_P + PLANT_LEN

D_AB1, D_AE1, D_AB3, D_AE3, D_ALPHA2, D_ALPHA4, D_X5D, D_AB5, D_SAT = 0, 1, 2, 3, 4, 5, 7, 10, 11
D_LEN = 12

OK, BAD_AB1, BAD_AE1, BAD_AB3, BAD_AE3, B2_SINGULAR, THRUST_NOT_POSITIVE, BAD_AB5 = range(8)


def plant_params(pa, i):
    """Row i of ParamArrays *pa* as the kernel's physical-parameter block (PLANT_LEN,)."""
    return np.array([pa.m[i], pa.a1[i], pa.a2[i], pa.a3[i], pa.a4[i], pa.a5[i],
                     pa.b[i, 0], pa.b[i, 1], pa.b[i, 2], pa.kf[i], pa.kd[i], pa.arm[i],
                     1.0 if pa.mixer[i] else 0.0])


def agent_params(n, dt, gains, yaw_d, pa, i):
    """Parameter vector (P_LEN,) of agent index i."""
    g = gains
    head = [n, dt, g.kb1, g.ke1, g.k1, g.k2, g.kb3, g.ke3, g.k3, g.k4, g.kb5, g.k5, g.k6, g.max_tilt, yaw_d]
    return np.concatenate([np.array(head, dtype=float), plant_params(pa, i)])


# ---------------------------------------------------------------- plant (eqs. 6-8)
@kernel
def omega_r(u, pp):
    """Omega_r = w1 - w2 + w3 - w4 (eq. 6) from input u (4,) and plant params pp; 0 without a mixer
    (dynamics.relative_rotor_speed, the same operations)."""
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
    return (math.sqrt(w1s if w1s > 0.0 else 0.0) - math.sqrt(w2s if w2s > 0.0 else 0.0)
            + math.sqrt(w3s if w3s > 0.0 else 0.0) - math.sqrt(w4s if w4s > 0.0 else 0.0))


@kernel
def derivative(x, u, om, pp, out):
    """xdot (12,) of one agent into *out*, eqs. (6)-(8) (dynamics.derivative, the same operations)."""
    sphi, cphi = math.sin(x[6]), math.cos(x[6])
    sth, cth = math.sin(x[7]), math.cos(x[7])
    spsi, cpsi = math.sin(x[8]), math.cos(x[8])
    p, q, r = x[9], x[10], x[11]
    out[0], out[1], out[2] = x[3], x[4], x[5]
    f = u[0] / pp[PP_MASS]
    out[3] = f * (cpsi * sth * cphi + spsi * sphi)                 # eq. (8)
    out[4] = f * (spsi * sth * cphi - cpsi * sphi)
    out[5] = -G + f * cphi * cth
    tth = sth / cth
    out[6] = p + sphi * tth * q + cphi * tth * r                   # eq. (7)
    out[7] = cphi * q - sphi * r
    out[8] = (sphi * q + cphi * r) / cth
    a1, a2, a3, a4, a5 = pp[PP_A1], pp[PP_A1 + 1], pp[PP_A1 + 2], pp[PP_A1 + 3], pp[PP_A1 + 4]
    out[9] = (a1 * q * r - a2 * om * q) + pp[PP_B] * u[1]            # eq. (6): f(x6) + B6 u
    out[10] = (a3 * p * r + a4 * om * p) + pp[PP_B + 1] * u[2]
    out[11] = a5 * p * q + pp[PP_B + 2] * u[3]


@kernel
def _stage(x, h, k_prev, u, om, pp, y, k_out):
    """One RK4 stage: k_out = xdot at y = x + h k_prev (y is scratch space)."""
    for c in range(12):
        y[c] = x[c] + h * k_prev[c]
    derivative(y, u, om, pp, k_out)


@kernel
def rk4_step(X, U, PP, dt, out):
    """One RK4 step of N agents: X (N, 12), U (N, 4) held, PP (N, PLANT_LEN) -> out (N, 12)."""
    n = X.shape[0]
    k1 = np.empty(12)
    k2 = np.empty(12)
    k3 = np.empty(12)
    k4 = np.empty(12)
    y = np.empty(12)
    h = 0.5 * dt
    for i in range(n):
        x, u, pp = X[i], U[i], PP[i]
        om = omega_r(u, pp)
        derivative(x, u, om, pp, k1)
        _stage(x, h, k1, u, om, pp, y, k2)
        _stage(x, h, k2, u, om, pp, y, k3)
        _stage(x, dt, k3, u, om, pp, y, k4)
        s = dt / 6.0
        for c in range(12):
            out[i, c] = x[c] + s * (k1[c] + 2.0 * k2[c] + 2.0 * k3[c] + k4[c])


@kernel
def state_fault(X, cos_min):
    """(code, agent index): 0 if every state is finite with |cos(theta)| >= cos_min,
    1 for a non-finite state, 2 for a singular attitude (dynamics.check_state)."""
    for i in range(X.shape[0]):
        for c in range(12):
            if not math.isfinite(X[i, c]):
                return 1, i
    for i in range(X.shape[0]):
        if abs(math.cos(X[i, 7])) < cos_min:
            return 2, i
    return 0, -1


# ---------------------------------------------------------------- true margins (eqs. 23, 34)
@kernel
def truth(X, PD, VD, L, lam, V, kb1, ke1, k1, kb3, ke3, k3, alpha2, alpha4):
    """True margins (ab1, ae1, ab3, ae3) of the full state X (N, 12) against PD; where all four
    are positive also alpha2 (N,) and alpha4 (N, 2) of eqs. (19)/(31) (filled in place)
    and True as the fifth value (engine.truth_terms)."""
    n = X.shape[0]
    E = np.empty((n, 3))                    # columns: E1 (altitude), E3 (x, y)
    for i in range(n):
        E[i, 0] = X[i, 2] - PD[i, 2]
        E[i, 1] = X[i, 0] - PD[i, 0]
        E[i, 2] = X[i, 1] - PD[i, 1]
    LE = np.empty((n, 3))
    _product(L, E, False, LE)
    s1 = 0.0
    s3 = 0.0
    l1 = 0.0
    l3 = 0.0
    for i in range(n):
        s1 += E[i, 0] * E[i, 0]
        s3 += E[i, 1] * E[i, 1] + E[i, 2] * E[i, 2]
        l1 += E[i, 0] * LE[i, 0]
        l3 += E[i, 1] * LE[i, 1] + E[i, 2] * LE[i, 2]
    ab1, ae1 = kb1 * kb1 - s1, ke1 * ke1 - l1
    ab3, ae3 = kb3 * kb3 - s3, ke3 * ke3 - l3
    if not (ab1 > 0.0 and ae1 > 0.0 and ab3 > 0.0 and ae3 > 0.0):
        return ab1, ae1, ab3, ae3, False
    # M E = V ((V^T E) / (a_e + a_b lambda)), the resolvent applied without forming it
    Y = np.empty((n, 3))
    _product(V, E, True, Y)
    for k in range(n):
        d1 = ae1 + ab1 * lam[k]
        d3 = ae3 + ab3 * lam[k]
        Y[k, 0] = Y[k, 0] / d1
        Y[k, 1] = Y[k, 1] / d3
        Y[k, 2] = Y[k, 2] / d3
    ME = np.empty((n, 3))
    _product(V, Y, False, ME)
    for i in range(n):
        alpha2[i] = VD[i, 2] - k1 * ab1 * ae1 * ME[i, 0]
        alpha4[i, 0] = VD[i, 0] - k3 * ab3 * ae3 * ME[i, 1]
        alpha4[i, 1] = VD[i, 1] - k3 * ab3 * ae3 * ME[i, 2]
    return ab1, ae1, ab3, ae3, True


@kernel
def _product(A, B, transpose, out):
    """out = A B (A^T B if *transpose*) for square A (N, N) and B (N, m), each sum in index order."""
    n, m = B.shape
    for i in range(n):
        for c in range(m):
            s = 0.0
            for j in range(n):
                s += (A[j, i] if transpose else A[i, j]) * B[j, c]
            out[i, c] = s


# ---------------------------------------------------------------- distributed agent (Table 1, Sections IV-V)
@kernel
def resolvent_columns(V, d, cols, out):
    """Columns *cols* of M = (a_e I + a_b L)^-1 = V diag(1/d) V^T into out (N, len(cols)),
    d = a_e + a_b lambda: O(N^2 len(cols)) instead of the printed O(N^3) inversion (eqs. 37, 40)."""
    n, m = V.shape[0], cols.shape[0]
    Wc = np.empty((m, n))                   # Wc[c, k] = V[cols[c], k] / d[k]
    for c in range(m):
        for k in range(n):
            Wc[c, k] = V[cols[c], k] / d[k]
    n4 = n - n % 4
    for r in range(n):                      # out[r, c] = sum_k V[r, k] Wc[c, k], rows read in order
        for c in range(m):
            # four partial sums: independent additions, not one chain of N dependent ones
            s0 = s1 = s2 = s3 = 0.0
            for k in range(0, n4, 4):
                s0 += V[r, k] * Wc[c, k]
                s1 += V[r, k + 1] * Wc[c, k + 1]
                s2 += V[r, k + 2] * Wc[c, k + 2]
                s3 += V[r, k + 3] * Wc[c, k + 3]
            for k in range(n4, n):
                s0 += V[r, k] * Wc[c, k]
            out[r, c] = (s0 + s1) + (s2 + s3)


@kernel
def agent_publish(step, agent_id, x, pd, vd, S, out):
    """Message row of step k into *out* from the own state x (12,), desired pd, vd (3,) and state S."""
    n = (S.shape[0] - 23) // 3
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
    for r in range(3 * n):
        out[M_QA2 + r] = S[S_QA2 + r]


@kernel
def _backward_difference(v, prev, prev2, count, dt, out):
    """d/dt of a 3-vector v from its *count* previous samples prev, prev2 (laws.BackwardDifference:
    second order once two exist, first order with one, 0 at the first sample)."""
    for c in range(3):
        if count >= 2.0:
            out[c] = (3.0 * v[c] - 4.0 * prev[c] + prev2[c]) / (2.0 * dt)
        elif count == 1.0:
            out[c] = (v[c] - prev[c]) / dt
        else:
            out[c] = 0.0


@kernel
def agent_control(i, x, vd, ad, me, nb, w, lam, V, cols, P, S, u_out, D):
    """Control of agent index i at step k; advances its state S to k + 1.

    Parameters
    ----------
    i : int
        The agent's index in the graph.
    x : (12,)          own state of step k
    vd, ad : (3,)      own desired velocity and acceleration of step k
    me : (msg_len,)    own message row of step k (agent_publish)
    nb : (deg, msg_len) the neighbours' message rows of step k, in the order of *w*
    w : (deg,)         weights a_ij
    lam, V : (N,), (N, N)  eigen-decomposition L = V diag(lam) V^T
    cols : (1 + deg,)  [i, neighbour indices]: the columns of M this agent needs
    P : (P_LEN,)       parameters;  S : (state_len,) state, updated on success
    u_out : (4,)       [u1, tau_phi, tau_theta, tau_psi], N and N m
    D : (D_LEN,)       diagnostics

    Returns
    -------
    (code, value): OK and 0.0, or the failed check and the offending value (S untouched).

    The arithmetic is ReferenceAgent.control's (distributed.py, with the equation numbers),
    written as scalar loops.
    """
    n = int(P[P_N])
    nf = P[P_N]
    dt = P[P_DT]
    deg = nb.shape[0]
    e1, e3x, e3y = me[M_E1], me[M_E3], me[M_E3 + 1]
    e1d, e3dx, e3dy = me[M_E1D], me[M_E3D], me[M_E3D + 1]
    q_ab1, q_ae1, q_ab3, q_ae3 = S[S_QAB1], S[S_QAE1], S[S_QAB3], S[S_QAE3]
    e3sq = e3x * e3x + e3y * e3y
    # ---- one pass over the neighbours: Table 1 steps 1-2 and the same for the translational
    # part (Section IV-B.1), the sums of the estimates' derivatives and of (L E)_i
    W = 0.0                     # sum_j a_ij
    dq_ab1 = 0.0
    dq_ae1 = 0.0
    dq_ab3 = 0.0
    dq_ae3 = 0.0
    r_ae1 = 0.0
    r_ae3 = 0.0
    s1 = 0.0                    # sum_j a_ij (e1 - e1j)(e1d - e1dj)
    s3 = 0.0
    se1 = 0.0                   # sum_j a_ij e1j
    se3x = 0.0
    se3y = 0.0
    for j in range(deg):
        a = w[j]
        m = nb[j]
        e1j, e3jx, e3jy = m[M_E1], m[M_E3], m[M_E3 + 1]
        W += a
        s1 += a * ((e1 - e1j) * (e1d - m[M_E1D]))
        s3 += a * ((e3x - e3jx) * (e3dx - m[M_E3D]) + (e3y - e3jy) * (e3dy - m[M_E3D + 1]))
        se1 += a * e1j
        se3x += a * e3jx
        se3y += a * e3jy
        dq_ab1 += a * (m[M_QAB1] - q_ab1) + a * (e1j * e1j - e1 * e1)
        dq_ae1 += a * (m[M_QAE1] - q_ae1) + a * (m[M_RAE1] - S[S_RAE1])
        dq_ab3 += a * (m[M_QAB3] - q_ab3) + a * ((e3jx * e3jx + e3jy * e3jy) - e3sq)
        dq_ae3 += a * (m[M_QAE3] - q_ae3) + a * (m[M_RAE3] - S[S_RAE3])
        r_ae1 += a * ((e1 - e1j) * (e1 - e1j))
        dx, dy = e3x - e3jx, e3y - e3jy
        r_ae3 += a * (dx * dx + dy * dy)
    ab1 = P[P_KB1] * P[P_KB1] - nf * (q_ab1 + e1 * e1)
    ae1 = P[P_KE1] * P[P_KE1] - 0.5 * nf * (q_ae1 + r_ae1)
    ab3 = P[P_KB3] * P[P_KB3] - nf * (q_ab3 + e3sq)
    ae3 = P[P_KE3] * P[P_KE3] - 0.5 * nf * (q_ae3 + r_ae3)
    if not (0.0 < ab1 < math.inf):
        return BAD_AB1, ab1
    if not (0.0 < ae1 < math.inf):
        return BAD_AE1, ae1
    if not (0.0 < ab3 < math.inf):
        return BAD_AB3, ab3
    if not (0.0 < ae3 < math.inf):
        return BAD_AE3, ae3

    # ---- exact time derivatives of the estimates (docs/DERIVATIONS.md, "Time derivatives")
    ab1d = -nf * (dq_ab1 + 2.0 * e1 * e1d)
    ae1d = -0.5 * nf * (dq_ae1 + 2.0 * s1)
    ab3d = -nf * (dq_ab3 + 2.0 * (e3x * e3dx + e3y * e3dy))
    ae3d = -0.5 * nf * (dq_ae3 + 2.0 * s3)

    # ---- Table 1 steps 3/5: per-row alpha filters with the agent's own M = (a_e I + a_b L)^-1,
    # of which only the columns [i, nbrs] are needed (M kron I2 for the translational part)
    c = cols.shape[0]
    d1 = np.empty(n)
    d3 = np.empty(n)
    M1ii_dot = 0.0
    M3ii_dot = 0.0
    for k in range(n):
        d1[k] = ae1 + ab1 * lam[k]
        d3[k] = ae3 + ab3 * lam[k]
        vik = V[i, k] * V[i, k]
        M1ii_dot += vik * ((ae1d + ab1d * lam[k]) / (d1[k] * d1[k]))   # [M (aed I + abd L) M]_ii
        M3ii_dot += vik * ((ae3d + ab3d * lam[k]) / (d3[k] * d3[k]))
    M1ii_dot = -M1ii_dot
    M3ii_dot = -M3ii_dot
    M1 = np.empty((n, c))
    M3 = np.empty((n, c))
    resolvent_columns(V, d1, cols, M1)
    resolvent_columns(V, d3, cols, M3)
    M1ii, M3ii = M1[i, 0], M3[i, 0]
    q2 = S[S_QA2:S_QA2 + n]
    q4 = S[S_QA2 + n:S_QA2 + 3 * n]
    dq2 = np.empty(n)
    dq4 = np.empty(2 * n)
    for r in range(n):
        a2 = -W * q2[r] - (W * e1) * M1[r, 0]
        a4x = -W * q4[2 * r] - W * M3[r, 0] * e3x
        a4y = -W * q4[2 * r + 1] - W * M3[r, 0] * e3y
        for j in range(deg):
            m = nb[j]
            a = w[j]
            a2 += a * m[M_QA2 + r] + M1[r, j + 1] * (a * m[M_E1])
            a4x += a * m[M_QA2 + n + 2 * r] + M3[r, j + 1] * (a * m[M_E3])
            a4y += a * m[M_QA2 + n + 2 * r + 1] + M3[r, j + 1] * (a * m[M_E3 + 1])
        dq2[r] = a2
        dq4[2 * r] = a4x
        dq4[2 * r + 1] = a4y
    l_a2 = q2[i] + M1ii * e1
    l_a4x = q4[2 * i] + M3ii * e3x
    l_a4y = q4[2 * i + 1] + M3ii * e3y
    l_a2d = dq2[i] + M1ii_dot * e1 + M1ii * e1d
    l_a4xd = dq4[2 * i] + M3ii_dot * e3x + M3ii * e3dx
    l_a4yd = dq4[2 * i + 1] + M3ii_dot * e3y + M3ii * e3dy

    # ---- eqs. (37), (35): altitude
    k1, k3 = P[P_K1], P[P_K3]
    alpha2 = vd[2] - nf * k1 * ab1 * ae1 * l_a2
    alpha2_dot = ad[2] - nf * k1 * ((ab1d * ae1 + ab1 * ae1d) * l_a2 + ab1 * ae1 * l_a2d)
    e2 = x[5] - alpha2
    phi, theta, psi = x[6], x[7], x[8]
    cc = math.cos(phi) * math.cos(theta)
    if abs(cc) < B2_MIN:
        return B2_SINGULAR, cc
    mass = P[PLANT_P + PP_MASS]
    u1 = mass / cc * (alpha2_dot - e1 / ab1 - (W * e1 - se1) / ae1 - P[P_K2] * e2 + G)
    # ---- eqs. (40), (38): translational
    c4 = nf * k3 * ab3 * ae3
    c4d = ab3d * ae3 + ab3 * ae3d
    alpha4x = vd[0] - c4 * l_a4x
    alpha4y = vd[1] - c4 * l_a4y
    alpha4xd = ad[0] - nf * k3 * (c4d * l_a4x + ab3 * ae3 * l_a4xd)
    alpha4yd = ad[1] - nf * k3 * (c4d * l_a4y + ab3 * ae3 * l_a4yd)
    if not (u1 > 0.0):
        return THRUST_NOT_POSITIVE, u1
    k4 = P[P_K4]
    mu = mass / u1
    ux = mu * (alpha4xd - e3x / ab3 - (W * e3x - se3x) / ae3 - k4 * (x[3] - alpha4x))
    uy = mu * (alpha4yd - e3y / ab3 - (W * e3y - se3y) / ae3 - k4 * (x[4] - alpha4y))
    # ---- eq. (41) corrected (laws.desired_angles)
    sps, cps = math.sin(psi), math.cos(psi)
    smax = math.sin(P[P_TILT])
    s_phi = ux * sps - uy * cps
    sat = abs(s_phi) > smax
    s_phi = min(max(s_phi, -smax), smax)
    phi_d = math.asin(s_phi)
    s_th = (ux * cps + uy * sps) / math.cos(phi_d)
    sat = sat or abs(s_th) > smax
    theta_d = math.asin(min(max(s_th, -smax), smax))
    psi_d = P[P_YAW]
    # ---- Section V: attitude, eqs. (42)-(49) corrected (laws.AttitudeController)
    e50, e51, e52 = phi - phi_d, theta - theta_d, psi - psi_d
    ab5 = P[P_KB5] * P[P_KB5] - (e50 * e50 + e51 * e51 + e52 * e52)
    if not (0.0 < ab5 < math.inf):
        return BAD_AB5, ab5
    pp = P[PLANT_P:]
    om = omega_r(S[S_PREV_U:S_PREV_U + 4], pp)
    sp, cp = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    cnt = S[S_COUNT]
    x5d = np.array([phi_d, theta_d, psi_d])
    xd_dot = np.empty(3)
    _backward_difference(x5d, S[S_X5D1:S_X5D1 + 3], S[S_X5D2:S_X5D2 + 3], cnt, dt, xd_dot)
    k5w = P[P_K5] * ab5
    b0 = xd_dot[0] - k5w * e50                          # g A6 = xdot_5d - k5 a_b5 e5, eq. (45)
    b1 = xd_dot[1] - k5w * e51
    b2 = xd_dot[2] - k5w * e52
    A6 = np.array([b0 - st * b2, cp * b1 + sp * ct * b2, -sp * b1 + cp * ct * b2])
    A6_dot = np.empty(3)
    _backward_difference(A6, S[S_A61:S_A61 + 3], S[S_A62:S_A62 + 3], cnt, dt, A6_dot)
    p, q, r = x[9], x[10], x[11]
    a1, a2, a3, a4, a5 = pp[PP_A1], pp[PP_A1 + 1], pp[PP_A1 + 2], pp[PP_A1 + 3], pp[PP_A1 + 4]
    f0 = a1 * q * r - a2 * om * q                    # f(x6) of eq. (6) (dynamics.rate_drift)
    f1 = a3 * p * r + a4 * om * p
    f2 = a5 * p * q
    tt = st / ct
    g0 = e50                                          # g(x5)^T e5, eq. (49)
    g1 = sp * tt * e50 + cp * e51 + sp / ct * e52
    g2 = cp * tt * e50 - sp * e51 + cp / ct * e52
    k6 = P[P_K6]
    tau0 = (-f0 + A6_dot[0] - g0 / ab5 - k6 * (p - A6[0])) / pp[PP_B]
    tau1 = (-f1 + A6_dot[1] - g1 / ab5 - k6 * (q - A6[1])) / pp[PP_B + 1]
    tau2 = (-f2 + A6_dot[2] - g2 / ab5 - k6 * (r - A6[2])) / pp[PP_B + 2]

    # ---- outputs, then advance the state to k + 1
    u_out[0], u_out[1], u_out[2], u_out[3] = u1, tau0, tau1, tau2
    D[D_AB1], D[D_AE1], D[D_AB3], D[D_AE3] = ab1, ae1, ab3, ae3
    D[D_ALPHA2], D[D_ALPHA4], D[D_ALPHA4 + 1] = alpha2, alpha4x, alpha4y
    D[D_X5D], D[D_X5D + 1], D[D_X5D + 2] = phi_d, theta_d, psi_d
    D[D_AB5] = ab5
    D[D_SAT] = 1.0 if sat else 0.0
    S[S_QAB1] = q_ab1 + dt * dq_ab1
    S[S_QAE1] = q_ae1 + dt * dq_ae1
    S[S_QAB3] = q_ab3 + dt * dq_ab3
    S[S_QAE3] = q_ae3 + dt * dq_ae3
    for r in range(n):
        q2[r] = q2[r] + dt * dq2[r]
    for r in range(2 * n):
        q4[r] = q4[r] + dt * dq4[r]
    S[S_RAE1], S[S_RAE3] = r_ae1, r_ae3
    for c in range(3):
        S[S_X5D2 + c] = S[S_X5D1 + c]
        S[S_X5D1 + c] = x5d[c]
        S[S_A62 + c] = S[S_A61 + c]
        S[S_A61 + c] = A6[c]
        S[S_PREV_U + c] = u_out[c]
    S[S_PREV_U + 3] = u_out[3]
    S[S_COUNT] = cnt + 1.0
    return OK, 0.0


@kernel
def swarm_control(step, ids, X, PD, VD, AD, MSG, S, ptr, nbr, W, lam, V, P, U, D):
    """Step k of N distributed agents in one call (the offline engine): each agent publishes
    its message row into MSG[i], then each computes its control from its neighbours' rows only.

    ptr, nbr, W: neighbours of agent i are nbr[ptr[i]:ptr[i + 1]] with weights W[ptr[i]:ptr[i + 1]].
    The per-agent arithmetic is agent_publish / agent_control, the functions the ROS agent node
    calls. Returns (code, agent index, value): OK, -1, 0.0 or the first agent's failed check.
    """
    n = X.shape[0]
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
        code, value = agent_control(i, X[i], VD[i], AD[i], MSG[i], nb, W[a:b], lam, V, cols, P[i], S[i], U[i], D[i])
        if code != OK:
            return code, i, value
    return OK, -1, 0.0


def warm_up():
    """Compile, or load from the cache, every kernel for the argument types the engine and the
    nodes pass (C-contiguous float64 arrays, int64 indices), on dummy data. The nodes call it
    before they connect, so that loading (~0.7 s) is not inside the first lockstep step."""
    n = 3
    z = np.zeros
    lam, V = z(n), np.eye(n)
    P = np.ones(P_LEN)
    P[P_N] = n
    ml, sl = msg_len(n), state_len(n)
    agent_publish(0, 1, z(12), z(3), z(3), z(sl), z(ml))
    agent_control(0, z(12), z(3), z(3), z(ml), z((1, ml)), np.ones(1), lam, V, np.array([0, 1], dtype=np.int64),
                  P, z(sl), z(4), z(D_LEN))
    swarm_control(0, np.arange(1, n + 1, dtype=np.int64), z((n, 12)), z((n, 3)), z((n, 3)), z((n, 3)), z((n, ml)),
                  z((n, sl)), np.array([0, 1, 3, 4], dtype=np.int64), np.array([1, 0, 2, 1], dtype=np.int64),
                  np.ones(4), lam, V, np.tile(P, (n, 1)), z((n, 4)), z((n, D_LEN)))
    rk4_step(z((n, 12)), z((n, 4)), np.ones((n, PLANT_LEN)), 0.01, z((n, 12)))
    truth(z((n, 12)), z((n, 3)), z((n, 3)), z((n, n)), lam, V, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, z(n), z((n, 2)))
    state_fault(z((n, 12)), 1e-3)
    resolvent_columns(V, np.ones(n), np.array([0, 1], dtype=np.int64), z((n, 2)))
    return JIT
