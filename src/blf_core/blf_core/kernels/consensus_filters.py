"""The high-pass consensus filters of the distributed agent: paper eq. (1), Table 1 steps
1, 2, 3 and 5, and their translational twins (Section IV-B). Readable twin:
:class:`blf_core.control.reference.ReferenceAgent`.

Agent i reads its own message row ``me`` and its neighbours' rows ``nb`` (deg, msg_len)
with the weights ``w`` (deg,) = a_ij. An error block of a row is ``dim`` columns from
``e_col``: (M_E1, 1) for the altitude error e1, (M_E3, 2) for the translational e3
(the rates at M_E1D, M_E3D). Filter step (eq. 1, forward Euler over dt)::

    qdot_i = sum_j c_ij (q_j - q_i) + sum_j c_ij (r_j - r_i),   l_i = q_i + r_i

with the filters' weights ``wf`` = c_ij: a_ij in the paper's form, the symmetric implicit
step's a_ij / (1 + dt max(d_i, d_j)) in the robust form (control.distributed.consensus_weights;
docs/DERIVATIONS.md, "A consensus step stable for any dt lambda_max(L)"). The inputs r_ae of
the a_e filters and the formation terms keep a_ij.
"""

import numpy as np

from .jit import kernel
from .layout import M_E1, M_E3, M_QA2, S_QA2, S_QAB1, S_QAB3, S_QAE1, S_QAE3, S_RAE1, S_RAE3


# ---------------------------------------------------------------- neighbour sums
@kernel
def neighbour_weight(w):
    """sum_j a_ij, the degree of node i."""
    s = 0.0
    for j in range(w.shape[0]):
        s += w[j]
    return s


@kernel
def laplacian_row(w, nb, col, e_i, wsum):
    """(L e)_i = sum_j a_ij (e_i - e_j) of the column *col* of the rows, as W e_i - sum_j a_ij e_j
    (the formation term of eqs. 35 and 38); *wsum* = sum_j a_ij."""
    s = 0.0
    for j in range(nb.shape[0]):
        s += w[j] * nb[j, col]
    return wsum * e_i - s


@kernel
def block_dot(row, col, col2, dim):
    """u . v of the blocks row[col:col + dim] and row[col2:col2 + dim] (|e|^2 with col2 = col)."""
    s = row[col] * row[col2]
    for c in range(1, dim):
        s += row[col + c] * row[col2 + c]
    return s


@kernel
def edge_sum(w, me, nb, col, col2, dim):
    """sum_j a_ij (u_i - u_j) . (v_i - v_j) of the blocks u at *col* and v at *col2* of the rows:
    with col2 = col the input r_ae_i = sum_j a_ij |e_i - e_j|^2 of Table 1 step 2 (eq. 36;
    eq. 39 with dim = 2), with v = edot half its time derivative."""
    s = 0.0
    for j in range(nb.shape[0]):
        t = (me[col] - nb[j, col]) * (me[col2] - nb[j, col2])
        for c in range(1, dim):
            t += (me[col + c] - nb[j, col + c]) * (me[col2 + c] - nb[j, col2 + c])
        s += w[j] * t
    return s


# ---------------------------------------------------------------- eq. (1) at node i
@kernel
def node_rate(w, nb, q_col, q_i, r_col, r_i):
    """qdot_i of eq. (1) with the neighbours' states nb[:, q_col] and inputs nb[:, r_col]."""
    s = 0.0
    for j in range(nb.shape[0]):
        a = w[j]
        s += a * (nb[j, q_col] - q_i) + a * (nb[j, r_col] - r_i)
    return s


@kernel
def node_rate_of_squares(w, nb, q_col, q_i, e_col, dim, r_i):
    """qdot_i of eq. (1) with the inputs r_j = |e_j|^2 formed from the neighbours' errors."""
    s = 0.0
    for j in range(nb.shape[0]):
        a = w[j]
        s += a * (nb[j, q_col] - q_i) + a * (block_dot(nb[j], e_col, e_col, dim) - r_i)
    return s


# ---------------------------------------------------------------- Table 1 steps 1 and 2
@kernel
def tracking_margin(wf, me, nb, e_col, ed_col, dim, q_col, q_i, kb, nf):
    """Table 1 step 1: a_b1i = kb1^2 - N l_i, l_i = q_i + e1i^2 (a_b3i with dim = 2, Section IV-B.1);
    *wf* the filters' weights.

    Returns (a_b, d/dt a_b, qdot_i); d/dt a_b = -N (qdot_i + 2 e_i . edot_i), exact
    (docs/DERIVATIONS.md, "Time derivatives").
    """
    r_i = block_dot(me, e_col, e_col, dim)
    dq = node_rate_of_squares(wf, nb, q_col, q_i, e_col, dim, r_i)
    ab = kb * kb - nf * (q_i + r_i)
    abd = -nf * (dq + 2.0 * block_dot(me, e_col, ed_col, dim))
    return ab, abd, dq


@kernel
def formation_margin(w, wf, me, nb, e_col, ed_col, dim, q_col, r_col, q_i, r_prev, ke, nf):
    """Table 1 step 2: a_e1i = ke1^2 - (N/2) l_i, l_i = q_i + r_ae1i (a_e3i with dim = 2); the
    input r_ae1i with the weights *w* = a_ij (eq. 36), the filter with *wf*.

    The neighbours' inputs r_j arrive one step late (their rows carry r(k-1)), so the
    difference term of eq. (1) uses the own r_prev = r_i(k-1) as well (blf_core.control.distributed).
    Returns (a_e, d/dt a_e, qdot_i, r_i(k)).
    """
    r_i = edge_sum(w, me, nb, e_col, e_col, dim)
    dq = node_rate(wf, nb, q_col, q_i, r_col, r_prev)
    ae = ke * ke - 0.5 * nf * (q_i + r_i)
    aed = -0.5 * nf * (dq + 2.0 * edge_sum(w, me, nb, e_col, ed_col, dim))
    return ae, aed, dq, r_i


# ---------------------------------------------------------------- Table 1 steps 3 and 5
@kernel
def resolvent_denominators(ae, ab, lam, out):
    """d_k = a_e + a_b lambda_k: M = (a_e I + a_b L)^-1 = V diag(1/d) V^T."""
    for k in range(lam.shape[0]):
        out[k] = ae + ab * lam[k]


@kernel
def resolvent_columns(V, d, cols, out):
    """Columns *cols* of M = (a_e I + a_b L)^-1 = V diag(1/d) V^T into out (N, len(cols)),
    d = a_e + a_b lambda: O(N^2 len(cols)) instead of the printed O(N^3) inversion (eqs. 37, 40)."""
    n, m = V.shape[0], cols.shape[0]
    Wc = np.empty((m, n))  # Wc[c, k] = V[cols[c], k] / d[k]
    for c in range(m):
        for k in range(n):
            Wc[c, k] = V[cols[c], k] / d[k]
    n4 = n - n % 4
    for r in range(n):  # out[r, c] = sum_k V[r, k] Wc[c, k], rows read in order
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
def resolvent_diagonal_rate(V, i, lam, d, aed, abd):
    """d/dt [M]_ii = -[M (adot_e I + adot_b L) M]_ii = -sum_k V_ik^2 (adot_e + adot_b lambda_k) / d_k^2."""
    s = 0.0
    for k in range(lam.shape[0]):
        s += (V[i, k] * V[i, k]) * ((aed + abd * lam[k]) / (d[k] * d[k]))
    return -s


@kernel
def own_resolvent(i, V, lam, cols, ae, ab, aed, abd, M):
    """Table 1 step 3, first line: the columns *cols* = [i, neighbours] of agent i's own
    M_i = (a_ei I + a_bi L)^-1 into M (N, len(cols)); returns d/dt [M_i]_ii.
    The translational (a_e3 I + a_b3 (L kron I2))^-1 is M_i kron I2: the same columns serve."""
    d = np.empty(lam.shape[0])
    resolvent_denominators(ae, ab, lam, d)
    resolvent_columns(V, d, cols, M)
    return resolvent_diagonal_rate(V, i, lam, d, aed, abd)


@kernel
def alpha2_filter_rates(w, nb, wsum, M, e1, q, dq, rows, r_prev, r_now):
    """Table 1 steps 3 and 5: qdot of the per-row filters l = 1..N of alpha_2 into dq (N,);
    q (N,) the own states, M = own_resolvent's. The own input of row l is r_i = [M_i]_li e1i
    (into r_now (N,)). A neighbour's input: with *rows* 0 (the paper) r_j = [M_i]_lj e1j of the
    step-k errors and the own M_i; with *rows* 1 (sum-preserving) the r_j(k-1) it published,
    against the own r_prev = r_i(k-1) (docs/DERIVATIONS.md, "A bias of Table 1")."""
    n = q.shape[0]
    ro = M_QA2 + 3 * n
    for r in range(n):
        r_now[r] = M[r, 0] * e1
        if rows == 0:
            s = -wsum * q[r] - (wsum * e1) * M[r, 0]
            for j in range(nb.shape[0]):
                a = w[j]
                s += a * nb[j, M_QA2 + r] + M[r, j + 1] * (a * nb[j, M_E1])
        else:
            s = -wsum * q[r] - wsum * r_prev[r]
            for j in range(nb.shape[0]):
                a = w[j]
                s += a * nb[j, M_QA2 + r] + a * nb[j, ro + r]
        dq[r] = s


@kernel
def alpha4_filter_rates(w, nb, wsum, M, e3x, e3y, q, dq, rows, r_prev, r_now):
    """The per-row filters of alpha_4 (Section IV-B.2, Table 1 steps 3 and 5 with 2-vectors):
    qdot into dq (2N,), rows [x, y]; q (2N,) the own states; the same M as alpha_2's; the own
    inputs into r_now (2N,); *rows*, r_prev as alpha2_filter_rates."""
    n = q.shape[0] // 2
    ro = M_QA2 + 4 * n
    for r in range(n):
        r_now[2 * r] = M[r, 0] * e3x
        r_now[2 * r + 1] = M[r, 0] * e3y
        if rows == 0:
            sx = -wsum * q[2 * r] - wsum * M[r, 0] * e3x
            sy = -wsum * q[2 * r + 1] - wsum * M[r, 0] * e3y
            for j in range(nb.shape[0]):
                a = w[j]
                sx += a * nb[j, M_QA2 + n + 2 * r] + M[r, j + 1] * (a * nb[j, M_E3])
                sy += a * nb[j, M_QA2 + n + 2 * r + 1] + M[r, j + 1] * (a * nb[j, M_E3 + 1])
        else:
            sx = -wsum * q[2 * r] - wsum * r_prev[2 * r]
            sy = -wsum * q[2 * r + 1] - wsum * r_prev[2 * r + 1]
            for j in range(nb.shape[0]):
                a = w[j]
                sx += a * (nb[j, M_QA2 + n + 2 * r] + nb[j, ro + 2 * r])
                sy += a * (nb[j, M_QA2 + n + 2 * r + 1] + nb[j, ro + 2 * r + 1])
        dq[2 * r] = sx
        dq[2 * r + 1] = sy


@kernel
def filter_output(q_i, dq_i, m_ii, m_ii_dot, e, e_dot):
    """Table 1 step 3: l_i = q_i + [M_i]_ii e_i and its exact rate qdot_i + d/dt([M_i]_ii) e_i
    + [M_i]_ii edot_i."""
    return q_i + m_ii * e, dq_i + m_ii_dot * e + m_ii * e_dot


# ---------------------------------------------------------------- advance to k + 1
@kernel
def advance_filters(S, R, dt, r_ae1, r_ae3, r_rows):
    """q(k+1) = q(k) + dt qdot(k) for every filter state of S (state_len,), with the rates R in
    S's layout; stores the a_e filters' inputs r_ae1, r_ae3 and the per-row inputs r_rows (3N,)
    of step k for the next message."""
    for c in (S_QAB1, S_QAE1, S_QAB3, S_QAE3):
        S[c] = S[c] + dt * R[c]
    n3 = r_rows.shape[0]
    for c in range(S_QA2, S_QA2 + n3):
        S[c] = S[c] + dt * R[c]
    for c in range(n3):
        S[S_QA2 + n3 + c] = r_rows[c]
    S[S_RAE1], S[S_RAE3] = r_ae1, r_ae3
