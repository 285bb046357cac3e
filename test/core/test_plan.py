"""The shared plan (blf_core.model.plan): joins without a step, changes only forward, and each
piece against an independent form (finite differences of positions, the scenario's
Trajectory, the smoothstep written out)."""

import math

import numpy as np
import pytest

from blf_core.model import plan as P
from blf_core.model.trajectory import Trajectory, helix
from blf_core.scenario import mission as M

OFFSETS = [[1.0, 0.0, 0.0], [-0.5, 0.866, 0.0], [-0.5, -0.866, 0.0]]


def rest_plan():
    return P.Plan(Trajectory({"path": {}, "offsets": OFFSETS, "yaw": 0.1}, 3))


def fd_derivs(f, t, h=2e-3, order=4):
    """Derivatives 0..order of the position function f at t by central differences of f alone,
    one side only (side=-1: t - ..., side=+1: t + ...): np.polyfit of degree order + 2 through
    11 samples on that side, its derivatives at t."""
    out = {}
    for side in (-1, 1):
        ts = t + side * h * np.arange(0, 11)
        ys = np.array([f(x) for x in ts])
        c = [np.polyfit(ts - t, ys[:, k], order + 2) for k in range(3)]
        out[side] = np.array([[np.polyder(np.poly1d(c[k]), m)(0.0) for k in range(3)] for m in range(order + 1)])
    return out


def test_the_smoothstep_is_the_degree_9_rest_to_rest_polynomial():
    s = np.linspace(0, 1, 11)
    written = 126 * s**5 - 420 * s**6 + 540 * s**7 - 315 * s**8 + 70 * s**9
    got = [P.smoothstep(x)[0] for x in s]
    np.testing.assert_allclose(got, written, atol=1e-12)
    assert P.PEAK_RATE == pytest.approx(315 / 128, rel=1e-12)
    # flat at both ends through the snap: near an end, S^(m) is of order eps^(5 - m) (its
    # leading term 126 s^5, or 1 - 126 (1 - s)^5 at the other end, differentiated m times)
    for x, eps in ((1e-3, 1e-3), (1 - 1e-3, 1e-3)):
        d = np.abs(P.smoothstep(x)[1:])
        lead = [126 * math.factorial(5) / math.factorial(5 - m) * eps ** (5 - m) for m in range(1, 5)]
        assert np.all(d <= 1.01 * np.array(lead)), (x, d, lead)


def test_poly_derivs_is_numpys_polynomial_derivative():
    rng = np.random.default_rng(3)
    c = rng.normal(size=(10, 3))
    for s, T in ((0.3, 2.0), (0.9, 0.25)):
        got = P.poly_derivs(c, s, T)
        for k in range(3):
            poly = np.polynomial.Polynomial(c[:, k])
            want = [poly.deriv(m)(s) / T**m for m in range(5)]
            np.testing.assert_allclose(got[:, k], want, rtol=1e-12, atol=1e-12)


def test_hermite_meets_its_end_conditions_for_any_duration():
    rng = np.random.default_rng(1)
    for T in (0.1, 1.0, 37.0):
        d0, d1 = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
        c = P.hermite(d0, d1, T)
        np.testing.assert_allclose(P.poly_derivs(c, 0.0, T), d0, atol=1e-9)
        np.testing.assert_allclose(P.poly_derivs(c, 1.0, T), d1, rtol=1e-7, atol=1e-7)


def test_a_path_piece_is_the_scenario_trajectory():
    tr = Trajectory(helix(), 3)
    piece = P.Path(0.0, tr.c, tr.v, tr.sines)
    for t in (0.0, 1.3, 17.0):
        pos, vel, acc = tr.shared(t)
        d = piece.derivs(t)
        np.testing.assert_allclose(d[:3], [pos, vel, acc], atol=1e-12)
        fd = fd_derivs(lambda x: piece.derivs(x, 0)[0], t)
        np.testing.assert_allclose(d[3], fd[1][3], atol=2e-3)  # jerk from positions alone


def test_version_0_is_the_trajectory_bit_for_bit():
    tr = Trajectory(helix(), 3)
    plan = P.Plan(tr)
    for t in (0.0, 0.01, 5.5, 99.99):
        for a, b in zip(plan(t), tr(t)):
            assert np.array_equal(a, b)


@pytest.mark.parametrize(
    "cmd",
    [
        {"command": "go_to", "centre": [2.0, -1.0, 1.5], "duration": 3.0},
        {"command": "follow", "path": "helix", "blend": 2.0, "relative": True},
        {"command": "follow", "waypoints": [[1.0, 1.0, 0.0, 1.0], [2.5, 0.0, 1.0, 2.0]]},
        {"command": "hover", "duration": 1.5},
    ],
)
def test_a_change_joins_the_plan_without_a_step_through_the_snap(cmd):
    """From a moving plan (a helix), the new version's position and four derivatives at t_s equal
    the old one's: the derivatives the laws use (0-2) measured by finite differences of positions
    on each side of t_s, jerk and snap from the pieces on either side (poly_derivs is numpy's
    derivative: the test above)."""
    plan = P.Plan(Trajectory(helix(), 3))
    ts = 4.37
    before = {t: plan(t)[0].copy() for t in (1.0, 4.0, ts - 1e-3)}
    c = M.parse_command(cmd, 3, timed=False)
    M.apply(plan, M.change(c, plan, ts))
    for t, v in before.items():
        assert np.array_equal(plan(t)[0], v)  # forward only: nothing before t_s moved
    fd = fd_derivs(lambda x: plan.centre_derivs(x, 0)[0], ts, h=1e-3, order=2)
    for m in range(3):
        np.testing.assert_allclose(fd[-1][m], fd[1][m], atol=2e-4 * 10**m, err_msg=f"derivative {m}")
    old, new = plan.centre[-3 if cmd.get("waypoints") else -2], plan.centre_derivs(ts)
    left = old if old.t0 < ts else plan.centre[0]
    np.testing.assert_allclose(left.derivs(ts), new, atol=1e-9)


def test_the_plan_changes_forward_only():
    plan = rest_plan()
    c = M.parse_command({"command": "takeoff", "height": 1.0, "duration": 2.0}, 3, timed=False)
    M.apply(plan, M.change(c, plan, 5.0))
    with pytest.raises(ValueError, match="forward only"):
        M.apply(plan, M.change(c, plan, 4.0))
    assert plan.version == 1 and plan.history == [(0, 0.0), (1, 5.0)]


def test_a_go_to_at_a_speed_keeps_it_and_arrives_at_rest():
    plan = rest_plan()
    c = M.parse_command({"command": "go_to", "centre": [3.0, 4.0, 0.0], "speed": 0.5}, 3, timed=False)
    ch = M.change(c, plan, 1.0)
    M.apply(plan, ch)
    assert ch.ends - 1.0 == pytest.approx(315 / 128 * 5.0 / 0.5, rel=1e-9)  # rest to rest: T = S'(1/2) D / V
    ts = np.linspace(1.0, ch.ends, 2001)
    speed = [np.linalg.norm(plan.shared(t)[1]) for t in ts]
    assert max(speed) == pytest.approx(0.5, rel=1e-4)
    pos, vel, acc = plan.shared(ch.ends + 1.0)
    np.testing.assert_allclose(pos, [3.0, 4.0, 0.0], atol=1e-12)
    assert np.all(vel == 0) and np.all(acc == 0)


def test_a_go_to_at_a_speed_from_a_plan_moving_away_stops_first():
    plan = P.Plan(Trajectory(helix(), 3))  # 2 m/s along the helix
    c = M.parse_command({"command": "go_to", "centre": [0.0, 0.0, 0.0], "speed": 0.5}, 3, timed=False)
    ch = M.change(c, plan, 3.0)
    M.apply(plan, ch)
    ts = np.linspace(3.0, ch.ends, 4001)
    speed = np.array([np.linalg.norm(plan.shared(t)[1]) for t in ts])
    v0 = np.linalg.norm(Trajectory(helix(), 3).shared(3.0)[1])
    assert speed.max() <= v0 * 1.05  # the stop does not speed up beyond the start
    after = speed[ts > ts[np.argmax(speed < 1e-9)] + 1e-6]  # once at rest, at most the asked speed
    assert after.max() <= 0.5 * (1 + 1e-6)
    np.testing.assert_allclose(plan.shared(ch.ends)[0], [0.0, 0.0, 0.0], atol=1e-9)


def test_waypoints_are_passed_at_their_times():
    plan = rest_plan()
    wp = [[1.0, 1.0, 0.0, 1.0], [2.0, 1.0, 1.0, 1.0], [4.0, 0.0, 0.0, 2.0]]
    c = M.parse_command({"command": "follow", "waypoints": wp}, 3, timed=False)
    M.apply(plan, M.change(c, plan, 10.0))
    for t, x, y, z in wp:
        np.testing.assert_allclose(plan.shared(10.0 + t)[0], [x, y, z], atol=1e-9)
    # at the middle waypoint the velocity is the Catmull-Rom one: (p3 - p1) / (t3 - t1)
    np.testing.assert_allclose(plan.shared(12.0)[1], np.subtract(wp[2][1:], wp[0][1:]) / 3.0, atol=1e-9)


def test_a_formation_change_moves_the_offsets_by_the_smoothstep():
    plan = rest_plan()
    new = [[2.0, 0.0, 0.0], [-1.0, 1.7, 0.0], [-1.0, -1.7, 0.5]]
    c = M.parse_command({"command": "formation", "offsets": new, "duration": 4.0}, 3, timed=False)
    M.apply(plan, M.change(c, plan, 2.0))
    pd, vd, _ = plan(4.0)  # halfway: S(1/2) = 1/2, S'(1/2) / T
    np.testing.assert_allclose(pd, (np.array(OFFSETS) + np.array(new)) / 2, atol=1e-12)
    np.testing.assert_allclose(vd, (np.array(new) - OFFSETS) * (315 / 128) / 4.0, atol=1e-12)
    np.testing.assert_allclose(plan(6.0)[0], new, atol=1e-12)
    assert np.all(plan(6.0)[1] == 0)


def test_landing_points_closer_than_the_separation_are_refused():
    plan = P.Plan(Trajectory(helix(), 3))  # the paper's offsets differ in z only
    c = M.parse_command({"command": "land", "duration": 3.0}, 3, timed=False)
    with pytest.raises(M.CommandRefused, match=r"agents 1 and 2 would land 0 m apart, less than 0.3 m"):
        M.change(c, plan, 1.0)
    plan = rest_plan()  # 1 m apart in x, y: lands every agent at z = 0, offsets' z to 0
    M.apply(plan, M.change(c, plan, 1.0))
    assert np.all(plan(4.0)[0][:, 2] == 0.0)


def test_a_polynomial_file_is_read_in_crazyswarm_form_and_flown_relative(tmp_path):
    """One piece x = 0.5 tau^2 ... as a rest-to-rest quintic over 2 s in x: x(tau) = 10 (tau/2)^3 -
    15 (tau/2)^4 + 6 (tau/2)^5 times 1 m, written as Crazyswarm's coefficients in tau."""
    T = 2.0
    cx = [0, 0, 0, 10 / T**3, -15 / T**4, 6 / T**5, 0, 0]
    row = [T] + cx + [0.0] * 8 + [0.0] * 8 + [0.0] * 8
    f = tmp_path / "one.csv"
    f.write_text("Duration," + ",".join(f"{a}^{k}" for a in "x y z yaw".split() for k in range(8)) + "\n")
    f.write_text(f.read_text() + ",".join(map(str, row)) + "\n")
    plan = rest_plan()
    c = M.parse_command({"command": "follow", "polynomial": str(f), "blend": 1.0, "relative": True}, 3, timed=False)
    ch = M.change(c, plan, 3.0)
    M.apply(plan, ch)
    assert ch.ends == pytest.approx(3.0 + 1.0 + T)
    for tau in (0.0, 0.5, 1.0, 2.0):
        s = tau / T
        np.testing.assert_allclose(plan.shared(4.0 + tau)[0], [10 * s**3 - 15 * s**4 + 6 * s**5, 0, 0], atol=1e-12)


@pytest.mark.parametrize(
    "row, match",
    [
        ([2.0] + [0.0] * 31, "expected 33 numbers"),
        ([2.0] + [0.0, 1.0] + [0.0] * 30, "ends moving"),
        ([2.0] + [0.0] * 24 + [0.1] + [0.0] * 7, "yaw coefficients must be 0"),
        ([0.0] + [0.0] * 32, "durations must be at least"),
    ],
)
def test_a_bad_polynomial_file_is_refused(tmp_path, row, match):
    f = tmp_path / "bad.csv"
    f.write_text(",".join(map(str, row)) + "\n")
    with pytest.raises(M.ConfigError, match=match):
        M.parse_command({"command": "follow", "polynomial": str(f)}, 3, timed=False)


def test_a_polynomial_file_that_jumps_between_pieces_is_refused(tmp_path):
    a = [1.0] + [0.0] * 32
    b = [1.0, 0.5] + [0.0] * 31  # starts 0.5 m away from where the first ended
    f = tmp_path / "jump.csv"
    f.write_text("\n".join(",".join(map(str, r)) for r in (a, b)) + "\n")
    with pytest.raises(M.ConfigError, match="the position jumps by 0.5 between pieces 0 and 1"):
        M.parse_command({"command": "follow", "polynomial": str(f)}, 3, timed=False)


def test_the_offsets_velocity_enters_each_agents_desired_velocity():
    """Agent i's desired velocity is the centre's plus its offset's (independent: finite
    differences of the agent's desired position)."""
    plan = P.Plan(Trajectory(helix(), 3))
    new = [[1.0, 0.0, 0.5], [0.0, 1.0, 1.0], [-1.0, 0.0, 0.0]]
    c = M.parse_command({"command": "formation", "offsets": new, "duration": 2.0}, 3, timed=False)
    M.apply(plan, M.change(c, plan, 1.0))
    t, h = 1.7, 1e-5
    for i in range(3):
        p, v, a = plan.agent(i, t)
        fd_v = (plan.agent(i, t + h)[0] - plan.agent(i, t - h)[0]) / (2 * h)
        fd_a = (plan.agent(i, t + h)[1] - plan.agent(i, t - h)[1]) / (2 * h)
        np.testing.assert_allclose(v, fd_v, atol=1e-6)
        np.testing.assert_allclose(a, fd_a, atol=1e-5)
    assert math.isclose(float(plan.yaw[0]), 0.1)
