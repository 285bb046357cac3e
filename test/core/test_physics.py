"""The dynamics terms of eqs. (6)-(8), each against an expectation derived here by hand,
independent of both the compiled kernel and its numpy twin:

- translational acceleration (8): R(phi, theta, psi) [0, 0, u1/m] - [0, 0, g] with R from scipy (Z-Y-X);
- Euler-rate kinematics (7): solve w = W(eta) eta_dot, W the body-rate map of Z-Y-X angles;
- body-rate dynamics (6): Euler's equations I w_dot = -w x (I w) - w x [0, 0, Ir Omega_r] + tau
  (the gyroscopic term with its sign), with the raw inertias, not a1..a5;
- Omega_r = w1 - w2 + w3 - w4 from rotor speeds chosen first, the inputs built from them
  with the mixer (thrust and drag coefficients) of dynamics.relative_rotor_speed's docstring;
- Plant.step (RK4, zero-order hold, Omega_r from the held input) against scipy's solve_ivp
  of the hand-written right-hand side.
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from blf_core import kernels
from blf_core.model.dynamics import ParamArrays, Plant
from blf_core.params import G, QuadParams

# unequal inertias so that every coupling term is non-zero
P = QuadParams(mass=1.3, Ixx=1.1e-2, Iyy=1.4e-2, Izz=2.3e-2, Ir=6.0e-4, arm=0.25)


def pp_of(p):
    return kernels.plant_params(ParamArrays([p]), 0)


def rotor_inputs(w, p):
    """[u1, tau_phi, tau_theta, tau_psi] of rotor speeds w (4,), rad/s (mixer: rotors 1, 3 on x, 2, 4 on y)."""
    w2 = np.asarray(w, float) ** 2
    kf, kd, l = p.lift_coefficient, p.drag_coefficient, p.arm
    return np.array(
        [kf * w2.sum(), l * kf * (w2[3] - w2[1]), l * kf * (w2[2] - w2[0]), kd * (w2[0] - w2[1] + w2[2] - w2[3])]
    )


def hand_rhs(x, u, om, p):
    """xdot of eqs. (6)-(8), derived independently (module docstring)."""
    phi, theta, psi = x[6:9]
    w = x[9:12]
    R = Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()  # body -> world
    acc = R @ np.array([0.0, 0.0, u[0] / p.mass]) - np.array([0.0, 0.0, G])
    sp, cp, st, ct = np.sin(phi), np.cos(phi), np.sin(theta), np.cos(theta)
    W = np.array(
        [
            [1.0, 0.0, -st],  # [p, q, r] = W [phi_dot, theta_dot, psi_dot]
            [0.0, cp, sp * ct],
            [0.0, -sp, cp * ct],
        ]
    )
    eta_dot = np.linalg.solve(W, w)
    I = np.diag([p.Ixx, p.Iyy, p.Izz])
    h_rotor = np.array([0.0, 0.0, p.Ir * om])  # rotor angular momentum along body z
    w_dot = np.linalg.solve(I, -np.cross(w, I @ w) - np.cross(w, h_rotor) + u[1:4])
    return np.concatenate([x[3:6], acc, eta_dot, w_dot])


def random_state(rng):
    x = np.empty(12)
    x[0:3] = rng.normal(size=3) * 3
    x[3:6] = rng.normal(size=3)
    x[6:9] = [rng.uniform(-1.0, 1.0), rng.uniform(-1.2, 1.2), rng.uniform(-3, 3)]
    x[9:12] = rng.normal(size=3) * 2
    return x


def test_omega_r_is_the_relative_rotor_speed():
    pp = pp_of(P)
    for w in ([1000.0, 1100.0, 1050.0, 980.0], [700.0, 650.0, 720.0, 690.0], [900.0, 900.0, 900.0, 900.0]):
        assert kernels.omega_r(rotor_inputs(w, P), pp) == pytest.approx(w[0] - w[1] + w[2] - w[3], abs=1e-6)
    assert (
        kernels.omega_r(rotor_inputs([1000.0, 1100.0, 1050.0, 980.0], P), pp_of(QuadParams(drag_coefficient=0.0)))
        == 0.0
    )


def test_derivative_matches_eqs_6_to_8_term_by_term():
    rng = np.random.default_rng(42)
    pp = pp_of(P)
    out = np.empty(12)
    for _ in range(200):
        x = random_state(rng)
        u = np.array([rng.uniform(0, 30), *rng.normal(size=3) * 0.3])
        om = rng.uniform(-400, 400)  # the gyroscopic term clearly non-zero
        kernels.derivative(x, u, om, pp, out)
        expect = hand_rhs(x, u, om, P)
        np.testing.assert_allclose(out[0:6], expect[0:6], rtol=1e-12, atol=1e-12, err_msg="eq. (8)")
        np.testing.assert_allclose(out[6:9], expect[6:9], rtol=1e-10, atol=1e-10, err_msg="eq. (7)")
        np.testing.assert_allclose(out[9:12], expect[9:12], rtol=1e-10, atol=1e-10, err_msg="eq. (6)")


def test_gyroscopic_term_alone():
    """Only p, q and Omega_r non-zero, inertia symmetric in x/y: the rotor couples p and q
    with q_dot = +Ir Om p / Iyy and p_dot = -Ir Om q / Ixx."""
    p = QuadParams(Ixx=0.02, Iyy=0.02, Izz=0.03, Ir=1e-3)
    x = np.zeros(12)
    x[9:11] = [0.4, -0.7]
    out = np.empty(12)
    kernels.derivative(x, np.array([p.mass * G, 0.0, 0.0, 0.0]), 150.0, pp_of(p), out)
    assert out[9] == pytest.approx(-1e-3 * 150.0 * -0.7 / 0.02, rel=1e-12)
    assert out[10] == pytest.approx(1e-3 * 150.0 * 0.4 / 0.02, rel=1e-12)
    assert out[11] == pytest.approx((0.02 - 0.02) * 0.4 * -0.7 / 0.03, abs=1e-15)


@pytest.mark.parametrize("rotors", [[1000.0, 1100.0, 1050.0, 980.0], [820.0, 760.0, 900.0, 700.0]])
def test_plant_step_integrates_the_hand_dynamics(rotors):
    """Plant.step (RK4 with the held input and its Omega_r) over 0.5 s converges to solve_ivp of
    the hand right-hand side with RK4's fourth order (halving dt divides the error by ~16);
    dropping or flipping the gyroscopic term moves the rates by > 1e-3."""
    rng = np.random.default_rng(7)
    x0 = random_state(rng)
    x0[6:9] = [0.3, -0.4, 1.0]
    u = rotor_inputs(rotors, P)
    om = rotors[0] - rotors[1] + rotors[2] - rotors[3]
    sol = solve_ivp(lambda t, x: hand_rhs(x, u, om, P), (0, 0.5), x0, rtol=1e-13, atol=1e-13)
    err = {}
    for dt in (0.002, 0.001):
        plant = Plant(x0[None, :], [P])
        for _ in range(round(0.5 / dt)):
            plant.step(u[None, :], dt)
        err[dt] = np.max(np.abs(plant.x[0] - sol.y[:, -1]))
    assert err[0.001] < 1e-8, err
    assert 12 < err[0.002] / err[0.001] < 20, err  # fourth order: the same ODE, not a nearby one
    without = solve_ivp(lambda t, x: hand_rhs(x, u, 0.0, P), (0, 0.5), x0, rtol=1e-13, atol=1e-13)
    assert np.max(np.abs(without.y[9:12, -1] - sol.y[9:12, -1])) > 1e-3  # the check can see the term


def test_plant_steps_agents_independently_with_their_own_parameters():
    """N agents with different parameters: each row evolves as if alone (no index mix-up)."""
    rng = np.random.default_rng(3)
    ps = [P, QuadParams(), QuadParams(mass=2.0, Ixx=0.03, Iyy=0.02, Izz=0.04, Ir=1e-4, arm=0.3)]
    x0 = np.stack([random_state(rng) for _ in ps])
    U = np.stack(
        [
            rotor_inputs(w, p)
            for w, p in zip(([1000, 1100, 1050, 980], [900, 950, 870, 940], [1200, 1100, 1250, 1150]), ps)
        ]
    )
    both = Plant(x0, ps)
    both.step(U, 0.01)
    for i, p in enumerate(ps):
        alone = Plant(x0[i : i + 1], [p])
        alone.step(U[i : i + 1], 0.01)
        np.testing.assert_array_equal(both.x[i], alone.x[0])
    assert not np.allclose(both.x[0], both.x[1])
