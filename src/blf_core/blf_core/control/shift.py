"""The robust form's initial shift: each agent's reference starts where the agent is and joins
the scenario's reference smoothly (docs/DERIVATIONS.md, "The robust form's initial shift").

At its first control an agent takes its own errors e0 = p(t0) - pd(t0) and v0 = v(t0) - vd(t0)
and tracks

    pd_s(t) = pd(t) + e0 phi(tau) + v0 T g(tau),   tau = (t - t0) / T in [0, 1]

and its first two derivatives (vd_s, ad_s); from tau = 1 on, pd_s = pd. phi and g are the
degree-7 polynomials with phi(0) = 1, g'(0) = 1, every other derivative up to the third zero
at 0 and all of them zero at 1, so the errors it controls start at exactly 0 (and their rates),
the shift adds no acceleration at t0 or at T, and its jerk is continuous (the paper's law
differences the desired attitude, which depends on the acceleration: a jump there would be
a spike in Adot_6).

The duration T is the least for which the shift's own demand stays within a fraction eta of
what the attitude loop has (:func:`budgets`): its acceleration within A = g tan(eta max_tilt)
(the tilt it adds, at most eta of the clip of eq. (41)) and its jerk within J = eta g k5 kb5
(the tilt rate it adds, j / g, lags the attitude loop of gain k5 by about j / (g k5): at most
eta of the attitude barrier kb5). Half of each budget goes to each term (:func:`shift_duration`).

Layer: control. Imports params.
"""

import math

import numpy as np

from blf_core.params import G

PHI = (1.0, 0.0, 0.0, 0.0, -35.0, 84.0, -70.0, 20.0)
"""phi(tau) = (1 - tau)^4 (1 + 4 tau + 10 tau^2 + 20 tau^3), coefficients of tau^0..tau^7."""
PSI = (0.0, 1.0, 0.0, 0.0, -20.0, 45.0, -36.0, 10.0)
"""g(tau) = tau (1 - tau)^4 (1 + 4 tau + 10 tau^2), coefficients of tau^0..tau^7."""


def _deriv(c):
    return tuple(k * c[k] for k in range(1, len(c)))


def _horner(c, x):
    s = 0.0
    for a in reversed(c):
        s = s * x + a
    return s


PHI_D, PSI_D = _deriv(PHI), _deriv(PSI)
PHI_DD, PSI_DD = _deriv(PHI_D), _deriv(PSI_D)


def _peak(c):
    """max |p(tau)| on [0, 1] of the polynomial *c* (at an end or a root of its derivative)."""
    roots = np.roots(list(reversed(_deriv(c))))
    cand = [0.0, 1.0] + [float(r.real) for r in roots if abs(r.imag) < 1e-9 and 0.0 < r.real < 1.0]
    return max(abs(_horner(c, x)) for x in cand)


PHI_DD_MAX, PSI_DD_MAX = _peak(PHI_DD), _peak(PSI_DD)
"""The peaks of |phi''| and |g''| on [0, 1] (about 7.51 and 5.03)."""
PHI_DDD_MAX, PSI_DDD_MAX = _peak(_deriv(PHI_DD)), _peak(_deriv(PSI_DD))
"""The peaks of |phi'''| and |g'''| on [0, 1] (52.5 and about 26.6)."""


def budgets(eta, gains):
    """(A m/s^2, J m/s^3): the acceleration and jerk budgets of a shift of fraction *eta* for an
    agent of *gains* (max_tilt, k5, kb5; the module docstring)."""
    return G * math.tan(eta * gains.max_tilt), eta * G * gains.k5 * gains.kb5


def shift_duration(e0, v0, accel, jerk):
    """T (s) of the shift of errors *e0* (m) and *v0* (m/s) (3,) whose acceleration stays within
    *accel* (m/s^2) and whose jerk within *jerk* (m/s^3), half of each budget for each term:
    |e0| PHI_DD_MAX / T^2 <= A / 2, |v0| PSI_DD_MAX / T <= A / 2, |e0| PHI_DDD_MAX / T^3 <= J / 2,
    |v0| PSI_DDD_MAX / T^2 <= J / 2. 0 for no error."""
    ne, nv = math.sqrt(float(np.dot(e0, e0))), math.sqrt(float(np.dot(v0, v0)))
    return max(
        math.sqrt(2.0 * PHI_DD_MAX * ne / accel),
        2.0 * PSI_DD_MAX * nv / accel,
        (2.0 * PHI_DDD_MAX * ne / jerk) ** (1.0 / 3.0),
        math.sqrt(2.0 * PSI_DDD_MAX * nv / jerk),
    )


def path(e0, v0, T, samples=201):
    """(tau T (samples,) s, s (samples, 3) m): the shift e0 phi(tau) + v0 T g(tau) of errors *e0*
    (m) and *v0* (m/s) over its duration *T* (s) on an even grid of *samples* values of tau in
    [0, 1]: the true error of an agent that tracks its shifted reference exactly (its own errors
    zero). A single sample (tau = 0, s = e0) for T = 0."""
    e0, v0 = np.asarray(e0, dtype=float), np.asarray(v0, dtype=float)
    if not T > 0.0:
        return np.zeros(1), e0[None, :].copy()
    tau = np.linspace(0.0, 1.0, int(samples))
    phi = np.polyval(PHI[::-1], tau)
    g = np.polyval(PSI[::-1], tau)
    return tau * T, phi[:, None] * e0 + (T * g)[:, None] * v0


class InitialShift:
    """One agent's initial shift within the budgets *accel* (m/s^2) and *jerk* (m/s^3) (> 0).

    :meth:`begin` once, at the agent's first state; :meth:`apply` then gives the reference the
    agent tracks. ``t0`` is None until then; ``T`` its duration (s); ``e0``, ``v0`` the errors
    it starts from.
    """

    def __init__(self, accel, jerk):
        self.accel, self.jerk = float(accel), float(jerk)
        self.t0 = None
        self.T = 0.0
        self.e0 = self.v0 = None

    def begin(self, t, x, pd, vd):
        """Start at time *t* (s) from the agent's state *x* (12,) and the scenario's desired *pd*,
        *vd* (3,) there; nothing once started."""
        if self.t0 is not None:
            return
        self.t0 = float(t)
        self.e0 = np.asarray(x[0:3], dtype=float) - pd
        self.v0 = np.asarray(x[3:6], dtype=float) - vd
        self.T = shift_duration(self.e0, self.v0, self.accel, self.jerk)

    def restart(self):
        """Forget the start: the next :meth:`begin` starts again (an agent whose first control is
        still to come, or that rejoins as a new member)."""
        self.t0 = None

    def running(self, t):
        """Whether the shift is under way at *t* (s): started, at or after t0 and before t0 + T."""
        return self.t0 is not None and 0.0 <= t - self.t0 < self.T

    def apply(self, t, pd, vd, ad):
        """(pd_s, vd_s, ad_s) at *t* (s): the shifted desired position, velocity and acceleration;
        the arguments themselves (the same arrays) before :meth:`begin`, before t0 and from t0 + T on."""
        if not self.running(t):
            return pd, vd, ad
        T = self.T
        tau = (t - self.t0) / T
        f0, f1, f2 = _horner(PHI, tau), _horner(PHI_D, tau) / T, _horner(PHI_DD, tau) / (T * T)
        g0, g1, g2 = T * _horner(PSI, tau), _horner(PSI_D, tau), _horner(PSI_DD, tau) / T
        e0, v0 = self.e0, self.v0
        return pd + e0 * f0 + v0 * g0, vd + e0 * f1 + v0 * g1, ad + e0 * f2 + v0 * g2
