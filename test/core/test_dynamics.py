"""Dynamics (eqs. 6-8): hover, free fall, Euler kinematics, rotor mixer."""

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from blf_core.model.dynamics import ParamArrays, Plant, check_state, relative_rotor_speed
from blf_core.errors import NumericalFault
from blf_core.params import G, QuadParams

P = QuadParams()


def test_paper_parameters():
    assert (P.mass, P.Ixx, P.Iyy, P.Izz, P.Ir, P.arm) == (1.47, 1.152e-2, 1.152e-2, 2.18e-2, 5.2e-5, 0.28)


def test_hover_holds():
    x0 = np.zeros((2, 12))
    x0[:, 0:3] = [[1.0, 2.0, 3.0], [-1.0, 0.5, 10.0]]
    x0[:, 8] = [0.3, -1.2]  # any yaw
    plant = Plant(x0, [P, P])
    u = np.array([[P.mass * G, 0, 0, 0]] * 2)
    for _ in range(2000):
        plant.step(u, 0.005)
    np.testing.assert_allclose(plant.x, x0, atol=1e-11)


def test_free_fall_is_analytic():
    x0 = np.zeros((1, 12))
    x0[0, 0:6] = [0.5, -1.0, 20.0, 1.0, 2.0, 3.0]
    plant = Plant(x0, [P])
    dt, k = 0.01, 150
    for _ in range(k):
        plant.step(np.zeros((1, 4)), dt)
    t = dt * k
    expect = x0[0, 0:3] + x0[0, 3:6] * t + 0.5 * np.array([0, 0, -G]) * t**2
    np.testing.assert_allclose(plant.x[0, 0:3], expect, rtol=1e-12)
    np.testing.assert_allclose(plant.x[0, 5], 3.0 - G * t, rtol=1e-12)


def test_euler_kinematics_match_rotation_matrix():
    """Constant body rates (symmetric inertia, no torque, no gyroscopic term):
    the Euler angles of eq. (7) must integrate to R0 expm([w]x t) -- true only with
    cos(phi) in the theta_dot row (the paper prints cos(theta))."""
    sym = QuadParams(Ixx=0.02, Iyy=0.02, Izz=0.02, lift_coefficient=0.0)
    w = np.array([0.3, -0.2, 0.5])
    x0 = np.zeros((1, 12))
    x0[0, 6:9] = [0.1, -0.2, 0.4]
    x0[0, 9:12] = w
    plant = Plant(x0, [sym])
    u = np.array([[sym.mass * G, 0, 0, 0]])
    dt, k = 0.001, 2000
    for _ in range(k):
        plant.step(u, dt)
    R0 = Rotation.from_euler("ZYX", x0[0, [8, 7, 6]]).as_matrix()
    wx = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    R = R0 @ expm(wx * dt * k)
    ypr = Rotation.from_matrix(R).as_euler("ZYX")
    np.testing.assert_allclose(plant.x[0, [8, 7, 6]], ypr, atol=1e-9)
    np.testing.assert_allclose(plant.x[0, 9:12], w, atol=1e-12)


def test_mixer_recovers_rotor_speeds():
    pa = ParamArrays([P])
    w = np.array([1000.0, 1100.0, 1050.0, 980.0])
    w2 = w**2
    kf, kd, l = P.lift_coefficient, P.drag_coefficient, P.arm
    u = np.array(
        [[kf * w2.sum(), l * kf * (w2[3] - w2[1]), l * kf * (w2[2] - w2[0]), kd * (w2[0] - w2[1] + w2[2] - w2[3])]]
    )
    np.testing.assert_allclose(relative_rotor_speed(u, pa), [w[0] - w[1] + w[2] - w[3]], rtol=1e-9)
    off = ParamArrays([QuadParams(lift_coefficient=0.0)])
    assert relative_rotor_speed(u, off)[0] == 0.0


def test_faults_are_reported():
    x = np.zeros((2, 12))
    x[1, 7] = np.pi / 2
    with pytest.raises(NumericalFault, match="singular attitude of agent 2"):
        check_state(x, step=7, t=0.07)
    x[1, 7] = 0.0
    x[0, 3] = np.nan
    with pytest.raises(NumericalFault, match="non-finite state of agent 1 at step 3"):
        check_state(x, step=3, t=0.03)


def test_attitude_law_uses_the_exact_inverse_and_transpose_of_g():
    """The attitude controller applies g(x5)^-1 and g(x5)^T (eqs. 45, 49) in closed form;
    they must equal a linear solve with, and the transpose of, euler_rate_matrix."""
    from blf_core.control.reference import euler_rate_matrix
    from blf_core.control.laws import AttitudeController

    rng = np.random.default_rng(3)
    n = 7
    pa = ParamArrays([QuadParams()] * n)
    ctl = AttitudeController(pa, np.full(n, 1.5), np.full(n, 2.0), np.full(n, 3.0), 0.01)
    x5 = rng.uniform(-0.6, 0.6, (n, 3))
    x6 = rng.normal(size=(n, 3))
    x5d = x5 + rng.uniform(-0.3, 0.3, (n, 3))
    om = rng.normal(size=n)
    tau, d = ctl(x5, x6, x5d, om, 0, 0.0)
    g = euler_rate_matrix(x5[:, 0], x5[:, 1])
    e5, ab5 = x5 - x5d, 1.5**2 - np.sum((x5 - x5d) ** 2, axis=1)
    A6 = np.linalg.solve(g, (0.0 - 2.0 * ab5[:, None] * e5)[..., None])[..., 0]  # xdot_5d = 0 at step 0
    np.testing.assert_allclose(d["A6"], A6, rtol=1e-12, atol=1e-14)
    p, q, r = x6.T
    f = np.stack([pa.a1 * q * r - pa.a2 * om * q, pa.a3 * p * r + pa.a4 * om * p, pa.a5 * p * q], axis=1)
    gte5 = np.einsum("nji,nj->ni", g, e5)
    expected = (-f + 0.0 - gte5 / ab5[:, None] - 3.0 * (x6 - A6)) / pa.b
    np.testing.assert_allclose(tau, expected, rtol=1e-12, atol=1e-12)
