"""BLF control laws in numpy: what the centralized controller runs, and the numpy
distributed agent of :mod:`blf_core.control.reference` (the distributed runs use the
compiled :mod:`blf_core.kernels`, the same arithmetic; test_kernels.py).

Everything here works on arrays over the agents a controller is responsible
for (all N for the centralized controller, one for a distributed agent).

Time derivatives (docs/DERIVATIONS.md, "Time derivatives"), the same in every
controller and every engine:

- Adot2, Adot4 in closed form from the measured state and the desired
  trajectory's analytic derivatives (:func:`stabilizer`; the distributed agent
  differentiates its filter outputs the same way);
- xdot5d and Adot6 as backward differences over the control step dt
  (:class:`BackwardDifference`), 0 at the first step. Their closed forms would need
  the third derivative of the position errors. The first A6 is made with xdot5d = 0;
  at the second step it is re-evaluated with the xdot5d then known, so that Adot6
  does not jump (:class:`AttitudeController`).
"""

import math

import numpy as np

from blf_core.model.dynamics import rate_drift
from blf_core.errors import BarrierViolation, NumericalFault
from blf_core.kernels import B2_MIN
from blf_core.params import G


class BackwardDifference:
    """d/dt of a sampled signal by backward differences.

    Second order, ``(3 v_k - 4 v_{k-1} + v_{k-2}) / (2 dt)`` (error O(dt^2)), once two
    past samples exist; first order ``(v_k - v_{k-1}) / dt`` at the second sample;
    0 at the first.
    """

    def __init__(self, dt):
        self.dt = float(dt)
        self.prev = None
        self.prev2 = None

    def __call__(self, value):
        value = np.array(value, dtype=float)
        if self.prev is None:
            d = np.zeros_like(value)
        elif self.prev2 is None:
            d = (value - self.prev) / self.dt
        else:
            d = (3.0 * value - 4.0 * self.prev + self.prev2) / (2.0 * self.dt)
        self.prev2, self.prev = self.prev, value
        return d


def g_inverse(x5, v):
    """g(x5)^-1 v of eq. (42) for each agent's attitude x5 (n, 3) and vector v (n, 3)."""
    sp, cp = np.sin(x5[:, 0]), np.cos(x5[:, 0])
    st, ct = np.sin(x5[:, 1]), np.cos(x5[:, 1])
    out = np.empty_like(v)
    out[:, 0] = v[:, 0] - st * v[:, 2]
    out[:, 1] = cp * v[:, 1] + sp * ct * v[:, 2]
    out[:, 2] = -sp * v[:, 1] + cp * ct * v[:, 2]
    return out


def margins(graph, kb, ke, E):
    """Barrier margins a_b = kb^2 - E:E and a_e = ke^2 - E:(L E), eqs. (23)/(34); E of shape (N,) or (N, m)."""
    return kb**2 - float(np.sum(E * E)), ke**2 - float(np.sum(E * (graph.laplacian @ E)))


def stabilizer(graph, kb, ke, k, E, Edot, vd, ad):
    """Margins, stabilizing function and its exact time derivative, eqs. (19)/(31).

    ``A = vd - k a_b a_e M E`` with ``M = (a_e I + a_b L)^-1`` (kron I2 for the 2-D case)
    and, since ``d/dt M = -M (adot_e I + adot_b L) M``::

        adot_b = -2 E:Edot,   adot_e = -2 E:(L Edot)
        Adot   = ad - k [(adot_b a_e + a_b adot_e) M E + a_b a_e (M Edot - M (adot_e I + adot_b L) M E)]

    Parameters
    ----------
    E, Edot, vd, ad : ndarray, shape (N, m)
        Errors, their rates (measured velocity minus desired velocity), desired
        velocity and acceleration; m = 1 (altitude) or 2 (translational).

    Returns
    -------
    ab, ae : float;  A, Adot : ndarray (N, m);  ME : ndarray (N, m)
    """
    L = graph.laplacian
    ab, ae = margins(graph, kb, ke, E)
    if not (ab > 0 and ae > 0):
        return ab, ae, None, None, None
    abd = -2.0 * float(np.sum(E * Edot))
    aed = -2.0 * float(np.sum(E * (L @ Edot)))
    apply_m = lambda X: graph.apply_resolvent(ae, ab, X)  # noqa: E731
    ME = apply_m(E)
    Mdot_E = -apply_m(aed * ME + abd * (L @ ME))
    A = vd - k * ab * ae * ME
    Adot = ad - k * ((abd * ae + ab * aed) * ME + ab * ae * (apply_m(Edot) + Mdot_E))
    return ab, ae, A, Adot, ME


def require_positive(name, value, step, t, who=""):
    """Raise :class:`BarrierViolation` unless every entry of *value* is finite and > 0."""
    if isinstance(value, float) or np.ndim(value) == 0:
        if 0.0 < value < math.inf:  # False for NaN as well
            return
        v = np.atleast_1d(float(value))
    else:
        v = np.asarray(value)
        if v.min() > 0 and v.max() < math.inf:
            return
    bad = ~(np.isfinite(v) & (v > 0))
    k = int(np.flatnonzero(bad)[0])
    where = f"{who}: " if who else ""
    raise BarrierViolation(f"{where}barrier margin {name} = {v[k]:.6g} <= 0 at step {step} (t = {t:.6g} s)", step, t)


def b2_singular(cc, step, t, who=""):
    """The NumericalFault of a singular B2 (|cos(phi) cos(theta)| = cc < B2_MIN)."""
    return NumericalFault(
        f"{who + ': ' if who else ''}B2 singular: cos(phi) cos(theta) = {abs(cc):.3g} at step {step} (t = {t:.6g} s)",
        step,
        t,
    )


def thrust_not_positive(u1, step, t, who=""):
    """The NumericalFault of a thrust u1 <= 0 (B4 of eq. (30) singular)."""
    return NumericalFault(
        f"{who + ': ' if who else ''}thrust u1 = {u1:.6g} N <= 0 at step {step} (t = {t:.6g} s): B4 is singular",
        step,
        t,
    )


def thrust(alpha2_dot, e1, e2, ab1, ae1, lap_e1, k2, mass, phi, theta, step, t, who=""):
    """u1, eq. (18) row-wise = eq. (35), N.

    ``u1 = m / (cos phi cos theta) (alpha2_dot - e1/a_b1 - (L E1)/a_e1 - k2 e2 + g)``
    (the (a_e1 I + a_b1 L) E1 / (a_e1 a_b1) term of (18) split into its two parts).
    """
    cc = np.cos(phi) * np.cos(theta)
    if np.any(np.abs(cc) < B2_MIN):
        raise b2_singular(np.min(np.abs(cc)), step, t, who)
    return mass / cc * (alpha2_dot - e1 / ab1 - lap_e1 / ae1 - k2 * e2 + G)


def virtual_input(alpha4_dot, e3, e4, ab3, ae3, lap_e3, k4, mass, u1, step, t, who=""):
    """u_v = [u_x, u_y], eq. (30) row-wise = eq. (38); shape (n, 2), dimensionless.

    ``u_v = m / u1 (alpha4_dot - e3/a_b3 - ((L kron I2) E3)_i / a_e3 - k4 e4)``.
    """
    if np.any(~(u1 > 0)):
        raise thrust_not_positive(u1[int(np.flatnonzero(~(u1 > 0))[0])], step, t, who)
    return (mass / u1)[:, None] * (alpha4_dot - e3 / ab3 - lap_e3 / ae3 - k4 * e4)


def desired_angles(uv, psi, max_tilt):
    """phi_d, theta_d from u_v and the measured yaw, eq. (41) corrected.

    From (11): ``u_x sin psi - u_y cos psi = sin phi`` and
    ``u_x cos psi + u_y sin psi = sin theta cos phi``. We divide by cos(phi_d) so
    that the attitude (phi_d, theta_d, psi) reproduces u_v exactly (the paper's
    printed numerator "u_x sin psi + u_y sin psi" is a typo). Each sine is
    clipped to +-sin(max_tilt); the returned flag says where that happened.

    Returns
    -------
    phi_d, theta_d : ndarray, shape (n,)
    saturated : ndarray of bool, shape (n,)
    """
    ux, uy = uv[:, 0], uv[:, 1]
    sp, cp = np.sin(psi), np.cos(psi)
    smax = np.sin(max_tilt)
    s_phi = ux * sp - uy * cp
    sat = np.abs(s_phi) > smax
    s_phi = np.clip(s_phi, -smax, smax)
    phi_d = np.arcsin(s_phi)
    s_th = (ux * cp + uy * sp) / np.cos(phi_d)
    sat |= np.abs(s_th) > smax
    theta_d = np.arcsin(np.clip(s_th, -smax, smax))
    return phi_d, theta_d, sat


class AttitudeController:
    """BLF attitude control of n agents, Section V, eqs. (42)-(49) corrected.

    ``A6 = g(x5)^-1 (xdot_5d - k5 a_b5 e5)`` (eq. 45 with the dot the paper drops),
    ``u = B6^-1 (-f(x6) + Adot6 - g(x5)^T e5 / a_b5 - k6 e6)`` (eq. 49 with g^T: the
    term must cancel e5^T g e6 / a_b5 of eq. 46, and e5^T g e6 = e6^T g^T e5).

    Parameters
    ----------
    pa : dynamics.ParamArrays
        Parameters of the n agents.
    kb5, k5, k6 : array_like, shape (n,)
        Attitude barrier (rad) and gains (1/s).
    dt : float
        Control step, s.
    """

    def __init__(self, pa, kb5, k5, k6, dt, barrier=True):
        self.pa = pa
        self.barrier = barrier
        self.kb5, self.k5, self.k6 = (np.asarray(v, dtype=float) for v in (kb5, k5, k6))
        self.dx5d = BackwardDifference(dt)
        self.dA6 = BackwardDifference(dt)
        self.x5_first = None  # the attitude of the first step (its A6 is re-evaluated at the second)

    def __call__(self, x5, x6, x5d, omega_r, step, t, who=""):
        """Torques (n, 3) in N m, plus diagnostics dict (e5, a_b5, A6, x5d_dot)."""
        pa = self.pa
        e5 = x5 - x5d
        ab5 = self.kb5**2 - np.sum(e5 * e5, axis=1)
        if self.barrier:
            require_positive("a_b5", ab5, step, t, who)
            w = ab5  # BLF: k5 a_b5 e5 in (45), g^T e5 / a_b5 in (49)
        else:
            w = np.ones_like(ab5)  # plain backstepping: k5 e5, g^T e5 (ab5 only recorded)
        # g(x5) of eq. (42) and its inverse in closed form (reference.euler_rate_matrix;
        # g^-1 = [[1, 0, -s_th], [0, c_phi, s_phi c_th], [0, -s_phi, c_phi c_th]])
        sp, cp = np.sin(x5[:, 0]), np.cos(x5[:, 0])
        st, ct = np.sin(x5[:, 1]), np.cos(x5[:, 1])
        x5d_dot = self.dx5d(x5d)
        b = x5d_dot - (self.k5 * w)[:, None] * e5  # g A6 = xdot_5d - k5 a_b5 e5, eq. (45)
        A6 = np.empty_like(b)
        A6[:, 0] = b[:, 0] - st * b[:, 2]
        A6[:, 1] = cp * b[:, 1] + sp * ct * b[:, 2]
        A6[:, 2] = -sp * b[:, 1] + cp * ct * b[:, 2]
        e6 = x6 - A6
        if self.dA6.prev is None:
            self.x5_first = np.array(x5, dtype=float)
        elif self.dA6.prev2 is None:
            # the first A6 had xdot5d = 0 (one sample: unknown); with this step's xdot5d in it, Adot6
            # is the derivative of A6, not of the feedforward switched on (a jump of g^-1 xdot5d / dt)
            self.dA6.prev = self.dA6.prev + g_inverse(self.x5_first, x5d_dot)
        A6_dot = self.dA6(A6)
        f = rate_drift(x6, omega_r, pa)
        gte5 = np.empty_like(e5)  # g(x5)^T e5, eq. (49)
        tt = st / ct
        gte5[:, 0] = e5[:, 0]
        gte5[:, 1] = sp * tt * e5[:, 0] + cp * e5[:, 1] + sp / ct * e5[:, 2]
        gte5[:, 2] = cp * tt * e5[:, 0] - sp * e5[:, 1] + cp / ct * e5[:, 2]
        tau = (-f + A6_dot - gte5 / w[:, None] - self.k6[:, None] * e6) / pa.b
        return tau, {"e5": e5, "ab5": ab5, "A6": A6, "e6": e6}


# ---------------------------------------------------------------- the robust form's attitude loop
class CommandFilter:
    """The command filter of the robust form (kernels.command_filter; docs/DERIVATIONS.md,
    "The robust form"), per axis of n agents' attitude references::

        xdot_c = z,   zdot = 2 zeta wn (clip(wn / (2 zeta) (x_d - x_c), -R, R) - z)

    :meth:`advance` integrates it over h with x_d held: m sub-steps (wn h / m <= 0.5, at most
    1000), each in the closed form of the mode (linear or rate-clipped) of its start.
    """

    SUBSTEP, MAX_SUBSTEPS = 0.5, 1000

    def __init__(self, wn, zeta, rate):
        self.wn, self.zeta, self.rate = float(wn), float(zeta), float(rate)
        self.xc = None  # (n, 3) reference, rad; None before the first control
        self.z = None  # (n, 3) its rate, rad/s

    def accel(self, xd):
        """zdot (n, 3), rad/s^2, at the filter's state with the input xd."""
        wn, zeta = self.wn, self.zeta
        v = np.clip(wn / (2.0 * zeta) * (xd - self.xc), -self.rate, self.rate)
        return 2.0 * zeta * wn * (v - self.z)

    def advance(self, xd, h):
        """Advance the state over h s with the input xd (n, 3) held."""
        wn, zeta, R = self.wn, self.zeta, self.rate
        m = min(self.MAX_SUBSTEPS, max(1, int(math.ceil(wn * h / self.SUBSTEP))))
        hs = h / m
        mu, d2 = -zeta * wn, wn * wn * (zeta * zeta - 1.0)
        if d2 > 1e-24:
            d = math.sqrt(d2)
            c, s = math.cosh(d * hs), math.sinh(d * hs) / d
        elif d2 < -1e-24:
            d = math.sqrt(-d2)
            c, s = math.cos(d * hs), math.sin(d * hs) / d
        else:
            c, s = 1.0, hs
        e, cc = math.exp(mu * hs), 2.0 * zeta * wn
        decay = math.exp(-cc * hs)
        for _ in range(m):
            v = wn / (2.0 * zeta) * (xd - self.xc)
            lim = np.where(v > R, R, np.where(v < -R, -R, np.nan))
            y = self.xc - xd
            y1 = e * (c * y + s * (zeta * wn * y + self.z))  # exp(A hs) [y, z], A = [[0, 1], [-wn^2, -2 zeta wn]]
            z1 = e * (c * self.z + s * (-wn * wn * y - zeta * wn * self.z))
            clipped = ~np.isnan(lim)
            limv = np.where(clipped, lim, 0.0)
            xs = self.xc + limv * hs + (self.z - limv) * (1.0 - decay) / cc
            zs = limv + (self.z - limv) * decay
            self.xc = np.where(clipped, xs, xd + y1)
            self.z = np.where(clipped, zs, z1)


class FilteredAttitudeController:
    """The robust form's attitude loop of n agents: eqs. (42)-(49) with x5d replaced by the
    command-filtered reference x_r (:class:`CommandFilter`), started at the measured attitude,
    and Adot6 in closed form (kernels.attitude.exact_virtual_rates), no backward difference.

    Same call as :class:`AttitudeController` (x5d: the desired attitude of eq. 41, the
    filter's input) with the elapsed time *h* since the previous call.
    """

    def __init__(self, pa, kb5, k5, k6, wn, zeta, rate):
        self.pa = pa
        self.kb5, self.k5, self.k6 = (np.asarray(v, dtype=float) for v in (kb5, k5, k6))
        self.filter = CommandFilter(wn, zeta, rate)
        self.x5d_prev = None

    def __call__(self, x5, x6, x5d, omega_r, h, step, t, who=""):
        """Torques (n, 3) in N m, plus diagnostics dict (e5, a_b5, A6, e6, xr)."""
        f = self.filter
        if f.xc is None:
            f.xc, f.z = np.array(x5, dtype=float), np.zeros_like(x5)
        else:
            f.advance(self.x5d_prev, h)
        self.x5d_prev = np.array(x5d, dtype=float)
        zr, zr_dot = f.z, f.accel(x5d)
        e5 = x5 - f.xc
        ab5 = self.kb5**2 - np.sum(e5 * e5, axis=1)
        require_positive("a_b5", ab5, step, t, who)
        phi, theta = x5[:, 0], x5[:, 1]
        sp, cp, st, ct = np.sin(phi), np.cos(phi), np.sin(theta), np.cos(theta)
        g = np.zeros((len(phi), 3, 3))  # xdot5 = g(x5) x6, eq. (42)
        g[:, 0] = np.stack([np.ones_like(phi), sp * st / ct, cp * st / ct], axis=1)
        g[:, 1] = np.stack([np.zeros_like(phi), cp, -sp], axis=1)
        g[:, 2] = np.stack([np.zeros_like(phi), sp / ct, cp / ct], axis=1)
        x5dot = np.einsum("nij,nj->ni", g, x6)
        e5dot = x5dot - zr
        ab5dot = -2.0 * np.sum(e5 * e5dot, axis=1)
        b = zr - (self.k5 * ab5)[:, None] * e5
        bdot = zr_dot - self.k5[:, None] * (ab5dot[:, None] * e5 + ab5[:, None] * e5dot)
        ginv = np.linalg.inv(g)
        # d/dt g^-1 = -g^-1 (d/dt g) g^-1, d/dt g from the partial derivatives of g in phi, theta
        dg_dphi = np.zeros_like(g)
        dg_dphi[:, 0, 1], dg_dphi[:, 0, 2] = cp * st / ct, -sp * st / ct
        dg_dphi[:, 1, 1], dg_dphi[:, 1, 2] = -sp, -cp
        dg_dphi[:, 2, 1], dg_dphi[:, 2, 2] = cp / ct, -sp / ct
        dg_dth = np.zeros_like(g)
        dg_dth[:, 0, 1], dg_dth[:, 0, 2] = sp / ct**2, cp / ct**2
        dg_dth[:, 2, 1], dg_dth[:, 2, 2] = sp * st / ct**2, cp * st / ct**2
        gdot = dg_dphi * x5dot[:, 0, None, None] + dg_dth * x5dot[:, 1, None, None]
        ginv_dot = -np.einsum("nij,njk,nkl->nil", ginv, gdot, ginv)
        A6 = np.einsum("nij,nj->ni", ginv, b)
        A6_dot = np.einsum("nij,nj->ni", ginv_dot, b) + np.einsum("nij,nj->ni", ginv, bdot)
        e6 = x6 - A6
        fx6 = rate_drift(x6, omega_r, self.pa)
        gte5 = np.einsum("nji,nj->ni", g, e5)  # g(x5)^T e5
        tau = (-fx6 + A6_dot - gte5 / ab5[:, None] - self.k6[:, None] * e6) / self.pa.b
        return tau, {"e5": e5, "ab5": ab5, "A6": A6, "e6": e6, "xr": f.xc.copy()}  # x5d stays the caller's
