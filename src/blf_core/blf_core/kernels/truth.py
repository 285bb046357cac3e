"""The true (centralized) barrier margins and alpha values of the whole swarm, eqs. (19),
(23), (31), (34): what the distributed estimates are compared with in the run record.
Readable twin: :func:`blf_core.control.centralized.position_terms` (live code of the centralized
controller).
"""

import numpy as np

from .jit import kernel
from .layout import GAIN_K1, GAIN_K3, GAIN_KB1, GAIN_KB3, GAIN_KE1, GAIN_KE3


@kernel
def matrix_product(A, B, transpose, out):
    """out = A B (A^T B if *transpose*) for square A (N, N) and B (N, m), each sum in index order."""
    n, m = B.shape
    for i in range(n):
        for c in range(m):
            s = 0.0
            for j in range(n):
                s += (A[j, i] if transpose else A[i, j]) * B[j, c]
            out[i, c] = s


@kernel
def truth(X, PD, VD, L, lam, V, K, alpha2, alpha4):
    """True margins of the full state X (N, 12) against the desired positions PD (N, 3).

    Parameters
    ----------
    X : (N, 12)        states;  PD, VD : (N, 3) desired positions (m) and velocities (m/s)
    L : (N, N)         Laplacian;  lam, V : (N,), (N, N) with L = V diag(lam) V^T
    K : (GAINS_LEN,)   packed gains (layout.pack_gains)
    alpha2, alpha4 : (N,), (N, 2)  filled where every margin is positive

    Returns
    -------
    (a_b1, a_e1, a_b3, a_e3, ok): the margins of eqs. (23)/(34), m^2, and whether all four
    are positive, in which case alpha2 (19) and alpha4 (31), m/s, hold the true values.
    """
    n = X.shape[0]
    E = np.empty((n, 3))  # columns: E1 (altitude), E3 (x, y)
    for i in range(n):
        E[i, 0] = X[i, 2] - PD[i, 2]
        E[i, 1] = X[i, 0] - PD[i, 0]
        E[i, 2] = X[i, 1] - PD[i, 1]
    LE = np.empty((n, 3))
    matrix_product(L, E, False, LE)
    s1 = 0.0
    s3 = 0.0
    l1 = 0.0
    l3 = 0.0
    for i in range(n):
        s1 += E[i, 0] * E[i, 0]
        s3 += E[i, 1] * E[i, 1] + E[i, 2] * E[i, 2]
        l1 += E[i, 0] * LE[i, 0]
        l3 += E[i, 1] * LE[i, 1] + E[i, 2] * LE[i, 2]
    kb1, ke1, kb3, ke3 = K[GAIN_KB1], K[GAIN_KE1], K[GAIN_KB3], K[GAIN_KE3]
    ab1, ae1 = kb1 * kb1 - s1, ke1 * ke1 - l1
    ab3, ae3 = kb3 * kb3 - s3, ke3 * ke3 - l3
    if not (ab1 > 0.0 and ae1 > 0.0 and ab3 > 0.0 and ae3 > 0.0):
        return ab1, ae1, ab3, ae3, False
    # M E = V ((V^T E) / (a_e + a_b lambda)), the resolvent applied without forming it
    Y = np.empty((n, 3))
    matrix_product(V, E, True, Y)
    for k in range(n):
        d1 = ae1 + ab1 * lam[k]
        d3 = ae3 + ab3 * lam[k]
        Y[k, 0] = Y[k, 0] / d1
        Y[k, 1] = Y[k, 1] / d3
        Y[k, 2] = Y[k, 2] / d3
    ME = np.empty((n, 3))
    matrix_product(V, Y, False, ME)
    k1, k3 = K[GAIN_K1], K[GAIN_K3]
    for i in range(n):
        alpha2[i] = VD[i, 2] - k1 * ab1 * ae1 * ME[i, 0]
        alpha4[i, 0] = VD[i, 0] - k3 * ab3 * ae3 * ME[i, 1]
        alpha4[i, 1] = VD[i, 1] - k3 * ab3 * ae3 * ME[i, 2]
    return ab1, ae1, ab3, ae3, True
