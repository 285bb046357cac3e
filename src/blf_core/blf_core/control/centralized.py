"""Centralized BLF formation controller: Theorem 1 (altitude), Theorem 2
(translational) and the per-agent attitude controller of Section V.

Stacked over all N agents (E1, E2 in R^N; E3, E4 as (N, 2) arrays, which is the
paper's 2N vector with the kron(L, I2) structure)::

    a_b1 = kb1^2 - E1^T E1              a_e1 = ke1^2 - E1^T L E1          (23)
    A2   = Xdot1d - k1 a_b1 a_e1 (a_e1 I + a_b1 L)^-1 E1                   (19)
    E2   = X2 - A2                       (printed "Xdot2 - A2": a typo)
    U1   = B2^-1 (Adot2 - (a_e1 I + a_b1 L) E1 / (a_e1 a_b1) - k2 E2 + G)  (18)

and the same with E3, L kron I2 for A4 (31) and U_v (30).
"""

import numpy as np

from blf_core.model.dynamics import ParamArrays, relative_rotor_speed
from blf_core.control.laws import (
    AttitudeController,
    desired_angles,
    margins,
    require_positive,
    stabilizer,
    thrust,
    virtual_input,
)


def position_terms(graph, gains, e1, e3):
    """True (centralized) barrier margins and the resolvent products.

    Returns
    -------
    dict with a_b1, a_e1, a_b3, a_e3 (floats), and ME1 = (a_e1 I + a_b1 L)^-1 E1 (N,),
    ME3 = ((a_e3 I + a_b3 L)^-1 kron I2) E3 as (N, 2).
    """
    ab1, ae1 = margins(graph, gains.kb1, gains.ke1, e1)
    ab3, ae3 = margins(graph, gains.kb3, gains.ke3, e3)
    out = {"ab1": ab1, "ae1": ae1, "ab3": ab3, "ae3": ae3}
    if ab1 > 0 and ae1 > 0:
        out["ME1"] = graph.apply_resolvent(ae1, ab1, e1)
    if ab3 > 0 and ae3 > 0:
        out["ME3"] = graph.apply_resolvent(ae3, ab3, e3)
    return out


class CentralizedController:
    """The centralized controller for the whole swarm (one object, full state).

    Parameters
    ----------
    graph : graph.Graph
    gains : config.Gains
    params : sequence of params.QuadParams
    trajectory : trajectory.Trajectory
    dt : float
        Control step, s (inputs are held over it).
    """

    mode = "centralized"

    def __init__(self, graph, gains, params, trajectory, dt):
        self.graph, self.gains, self.traj, self.dt = graph, gains, trajectory, float(dt)
        self.pa = ParamArrays(params)
        n = graph.n
        self.att = AttitudeController(self.pa, np.full(n, gains.kb5), np.full(n, gains.k5), np.full(n, gains.k6), dt)
        self.prev_u = np.zeros((n, 4))

    def __call__(self, step, x):
        """Control (N, 4) for the state x (N, 12) at step k, plus a diagnostics dict."""
        g, L, t = self.gains, self.graph.laplacian, step * self.dt
        pd, vd, ad = self.traj(t)
        E = x[:, 0:3] - pd
        Edot = x[:, 3:6] - vd
        ab1, ae1, A2, A2dot, _ = stabilizer(
            self.graph, g.kb1, g.ke1, g.k1, E[:, 2:3], Edot[:, 2:3], vd[:, 2:3], ad[:, 2:3]
        )
        ab3, ae3, A4, A4dot, _ = stabilizer(
            self.graph, g.kb3, g.ke3, g.k3, E[:, 0:2], Edot[:, 0:2], vd[:, 0:2], ad[:, 0:2]
        )
        for name, v in (("a_b1", ab1), ("a_e1", ae1), ("a_b3", ab3), ("a_e3", ae3)):
            require_positive(name, v, step, t, "centralized")
        e1, e3 = E[:, 2], E[:, 0:2]
        alpha2 = A2[:, 0]
        e2 = x[:, 5] - alpha2
        u1 = thrust(A2dot[:, 0], e1, e2, ab1, ae1, L @ e1, g.k2, self.pa.m, x[:, 6], x[:, 7], step, t)
        alpha4 = A4
        e4 = x[:, 3:5] - alpha4
        uv = virtual_input(A4dot, e3, e4, ab3, ae3, L @ e3, g.k4, self.pa.m, u1, step, t)
        phi_d, theta_d, sat = desired_angles(uv, x[:, 8], g.max_tilt)
        x5d = np.stack([phi_d, theta_d, self.traj.yaw], axis=1)
        om = relative_rotor_speed(self.prev_u, self.pa)
        tau, att = self.att(x[:, 6:9], x[:, 9:12], x5d, om, step, t)
        u = np.column_stack([u1, tau])
        self.prev_u = u
        diag = {
            "x5d": x5d,
            "saturated": sat,
            "ab5": att["ab5"],
            "alpha2": alpha2,
            "alpha4": alpha4,
            "ab1": ab1,
            "ae1": ae1,
            "ab3": ab3,
            "ae3": ae3,
        }
        return u, diag
