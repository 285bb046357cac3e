"""Distributed altitude control of agent i, eqs. (35)-(37) (Table 1 step 4).
Readable twin: :class:`blf_core.control.reference.ReferenceAgent` and :func:`blf_core.control.laws.thrust`.
The consensus filters that feed it (Table 1 steps 1-3, 5) are in :mod:`.consensus_filters`.
"""

import math

from blf_core.params import G
from .jit import kernel
from .layout import B2_SINGULAR, OK

B2_MIN = 1e-6
"""|cos(phi) cos(theta)| below this makes B2 of eq. (18) singular (laws.thrust too)."""


@kernel
def stabilizing_function(v_d, a_d, nf, k, ab, ae, abd, aed, l, l_dot):
    """alpha = v_d - N k a_b a_e l and its exact rate, eq. (37) (eq. 40 per axis with k3).

    v_d, a_d: desired velocity (m/s) and acceleration (m/s^2) of the axis; a_b, a_e and
    their rates: the agent's estimates; l, l_dot: the own alpha filter's output and rate.
    Returns (alpha, d/dt alpha), m/s and m/s^2.
    """
    alpha = v_d - nf * k * ab * ae * l
    alpha_dot = a_d - nf * k * ((abd * ae + ab * aed) * l + ab * ae * l_dot)
    return alpha, alpha_dot


@kernel
def thrust(alpha2_dot, e1, e2, ab1, ae1, lap_e1, k2, mass, phi, theta):
    """u1 of eq. (35), N: ``m / (cos phi cos theta) (alpha2_dot - e1/a_b1 - (L E1)_i/a_e1 - k2 e2 + g)``.

    Returns (OK, u1), or (B2_SINGULAR, cos phi cos theta) when |cos phi cos theta| < B2_MIN.
    """
    cc = math.cos(phi) * math.cos(theta)
    if abs(cc) < B2_MIN:
        return B2_SINGULAR, cc
    return OK, mass / cc * (alpha2_dot - e1 / ab1 - lap_e1 / ae1 - k2 * e2 + G)
