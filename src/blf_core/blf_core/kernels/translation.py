"""Distributed translational control of agent i, eqs. (38)-(41): the virtual input u_v and
the desired roll and pitch it asks for. Readable twin: :class:`blf_core.control.reference.ReferenceAgent`,
:func:`blf_core.control.laws.virtual_input` and :func:`blf_core.control.laws.desired_angles`. alpha_4 of
eq. (40) is :func:`.altitude.stabilizing_function` per axis; the filters that feed it are
in :mod:`.consensus_filters` (r_ae3 of eq. 39 there).
"""

import math

from .jit import kernel


@kernel
def virtual_input_axis(mu, alpha4_dot, e3, e4, ab3, ae3, lap_e3, k4):
    """One axis of u_v, eq. (38), dimensionless: ``mu (alpha4_dot - e3/a_b3 - (L E3)_i/a_e3 - k4 e4)``
    with mu = m / u1 = [B4]_ii^-1 (the caller checks u1 > 0)."""
    return mu * (alpha4_dot - e3 / ab3 - lap_e3 / ae3 - k4 * e4)


@kernel
def desired_angles(ux, uy, psi, max_tilt):
    """phi_d, theta_d (rad) from u_v and the measured yaw psi, eq. (41) corrected
    (laws.desired_angles: divided by cos(phi_d), each sine clipped to +-sin(max_tilt)).
    Returns (phi_d, theta_d, saturated)."""
    sps, cps = math.sin(psi), math.cos(psi)
    smax = math.sin(max_tilt)
    s_phi = ux * sps - uy * cps
    sat = abs(s_phi) > smax
    s_phi = min(max(s_phi, -smax), smax)
    phi_d = math.asin(s_phi)
    s_th = (ux * cps + uy * sps) / math.cos(phi_d)
    sat = sat or abs(s_th) > smax
    theta_d = math.asin(min(max(s_th, -smax), smax))
    return phi_d, theta_d, sat
