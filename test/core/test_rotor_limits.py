"""Rotor thrust limits in the plant: every rotor between 0 and ``params.max_rotor_thrust``
(default twice hover), the command clipped rotor by rotor and mixed back, counted in the
record. Expectations are built here from rotor thrusts chosen first and a forward mixer
written from the mixer equations of dynamics.relative_rotor_speed's docstring."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from blf_core import kernels as kn
from blf_core.scenario.config import ConfigError, load_scenario
from blf_core.model.dynamics import ParamArrays, Plant, saturate_rotors
from blf_core.engine import run
from blf_core.params import G, QuadParams

from helpers import ROOT

P = QuadParams(mass=1.3, arm=0.25, max_rotor_thrust=5.0)


def mix(f, p):
    """[u1, tau_phi, tau_theta, tau_psi] of the rotor thrusts f (4,), N: u1 = sum f,
    tau_phi = l (f4 - f2), tau_theta = l (f3 - f1), tau_psi = (kd / kf) (f1 - f2 + f3 - f4)."""
    f = np.asarray(f, float)
    r = p.drag_coefficient / p.lift_coefficient if p.lift_coefficient > 0 else 0.0
    return np.array([f.sum(), p.arm * (f[3] - f[1]), p.arm * (f[2] - f[0]), r * (f[0] - f[1] + f[2] - f[3])])


CASES = [
    ([3.0, 3.2, 2.9, 3.1], 0),
    ([6.5, 3.2, 2.9, 3.1], 1),
    ([3.0, -0.4, 5.5, 3.1], 2),
    ([7.0, 8.0, 6.0, -1.0], 4),
    ([5.0, 0.0, 5.0, 0.0], 0),
]


@pytest.mark.parametrize("f,clipped", CASES)
def test_saturation_clips_each_rotor_and_mixes_back(f, clipped):
    pa = ParamArrays([P])
    u = mix(f, P)
    applied, n = saturate_rotors(u[None, :], pa)
    assert n[0] == clipped
    np.testing.assert_allclose(applied[0], mix(np.clip(f, 0.0, 5.0), P), rtol=1e-12, atol=1e-12)
    if clipped == 0:
        assert applied[0].tolist() == u.tolist()  # an input inside the limits is passed exactly


def test_the_kernel_clips_as_the_numpy_form_does():
    """kernels.rotor_clip (inside rk4_step) and rotor_stats against saturate_rotors on random
    commands, about half of them outside the limits, for agents with and without a mixer."""
    rng = np.random.default_rng(11)
    ps = [
        P,
        QuadParams(),
        QuadParams(lift_coefficient=0.0, max_rotor_thrust=4.0),
        QuadParams(max_rotor_thrust=math.inf),
    ]
    pa = ParamArrays(ps)
    pp = np.stack([kn.plant_params(pa, i) for i in range(len(ps))])
    seen = set()
    for _ in range(200):
        f = rng.uniform(-1.0, 7.5, size=(len(ps), 4))
        U = np.stack([mix(fi, p) for fi, p in zip(f, ps)])
        U[2, 3] = rng.normal() * 0.01  # no mixer: any yaw torque
        applied, n = saturate_rotors(U, pa)
        out = np.empty((len(ps), 3))
        kn.rotor_stats(U, pp, out)
        assert out[:, 0].tolist() == n.tolist()
        seen.update(n.tolist())
        for i in range(len(ps)):
            fa, ua = np.empty(4), np.empty(4)
            assert kn.rotor_clip(U[i], pp[i], fa, ua) == n[i]
            np.testing.assert_allclose(ua, applied[i], rtol=1e-12, atol=1e-12)
        assert applied[2, 3] == U[2, 3]  # without a mixer yaw passes unchanged
        np.testing.assert_allclose(out[[0, 1, 3], 1], f[[0, 1, 3]].max(axis=1), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(out[[0, 1, 3], 2], f[[0, 1, 3]].min(axis=1), rtol=1e-12, atol=1e-12)
    assert {0, 1, 2} <= seen


def test_the_plant_flies_the_clipped_command():
    """One RK4 step under a command with a rotor over its limit equals the step under the
    clipped command on a plant without a limit, and differs from the unclipped one."""
    x0 = np.zeros((1, 12))
    x0[0, 6:9] = [0.1, -0.2, 0.3]
    f = [7.0, 3.2, 2.9, -0.5]
    u = mix(f, P)[None, :]
    lim = Plant(x0, [P])
    free = Plant(x0, [QuadParams(mass=1.3, arm=0.25, max_rotor_thrust=math.inf)])
    free_raw = Plant(x0, [QuadParams(mass=1.3, arm=0.25, max_rotor_thrust=math.inf)])
    lim.step(u, 0.01)
    free.step(mix(np.clip(f, 0.0, 5.0), P)[None, :], 0.01)
    free_raw.step(mix(np.clip(f, 0.0, None), P)[None, :], 0.01)
    np.testing.assert_allclose(lim.x, free.x, rtol=1e-12, atol=1e-15)
    assert np.max(np.abs(lim.x - free_raw.x)) > 1e-4
    # with no upper limit a rotor still cannot pull: the negative one is clipped at 0
    inf = Plant(x0, [QuadParams(mass=1.3, arm=0.25, max_rotor_thrust=math.inf)])
    inf.step(u, 0.01)
    np.testing.assert_allclose(inf.x, free_raw.x, rtol=1e-12, atol=1e-15)


def test_the_default_limit_is_twice_hover_and_the_config_checks_it(tmp_path):
    p = QuadParams()
    assert p.rotor_limit == pytest.approx(2 * p.mass * G / 4)
    assert load_scenario(ROOT / "config/s1_distributed.yaml").params[0].rotor_limit == pytest.approx(7.21035)
    scn = load_scenario(ROOT / "config/s1_distributed.yaml", ["params.max_rotor_thrust=.inf"])
    assert math.isinf(scn.params[0].rotor_limit)
    scn = load_scenario(ROOT / "config/s1_distributed.yaml", ["params.max_rotor_thrust=4.5", "params.mass=1.6"])
    assert scn.params[0].rotor_limit == 4.5
    for bad, words in (
        ("3.6", ["params.max_rotor_thrust", "3.6 N", "hover", "3.605"]),
        ("-1", ["params.max_rotor_thrust", "> 0"]),
        ("fast", ["params.max_rotor_thrust", "number"]),
    ):
        with pytest.raises(ConfigError) as e:
            load_scenario(ROOT / "config/s1_distributed.yaml", [f"params.max_rotor_thrust={bad}"])
        assert all(w in str(e.value) for w in words), str(e.value)


def test_the_default_limit_leaves_the_papers_run_alone(tmp_path):
    """Scenario 1 centralized (the paper's fastest start): no rotor reaches twice hover, so its
    record is the one of a plant without an upper limit, row for row."""
    a = run(load_scenario(ROOT / "config/s1_centralized.yaml", ["horizon=3"]), tmp_path / "a", progress=False)
    b = run(
        load_scenario(ROOT / "config/s1_centralized.yaml", ["horizon=3", "params.max_rotor_thrust=.inf"]),
        tmp_path / "b",
        progress=False,
    )
    assert a["completed"] and a["rotors"]["clipped_steps"] == 0
    assert b["completed"] and b["rotors"]["clipped_steps"] == 0
    assert 0.0 < a["rotors"]["commanded_min_N"] and a["rotors"]["commanded_max_N"] < 7.21
    ta = (tmp_path / "a" / "timeseries.csv").read_text()
    assert ta == (tmp_path / "b" / "timeseries.csv").read_text()


def test_a_tight_limit_is_clipped_recorded_and_counted(tmp_path):
    """Tuned scenario 1 with the rotors limited to 3.75 N (its start asks up to ~4.3 N): the
    record says which rotors were clipped; metrics.json counts the agent-steps (the last row's
    control is not applied), the first time and the extremes; the run differs from the
    unlimited one from the first clipped step on; blf-run prints the count."""
    d = tmp_path / "tight"
    argv = [
        str(ROOT / "config/s1_distributed_tuned.yaml"),
        "--out",
        str(d),
        "--no-report",
        "--set",
        "horizon=1.5",
        "--set",
        "params.max_rotor_thrust=3.75",
    ]
    r = subprocess.run(
        [sys.executable, "-c", f"import sys; from blf_core.tools.cli import run_main; sys.exit(run_main({argv!r}))"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    m = json.loads((d / "metrics.json").read_text())
    data = np.genfromtxt(d / "timeseries.csv", delimiter=",", names=True)
    ids = [1, 2, 3]
    clipped = np.stack([data[f"rotors_clipped_{a}"] for a in ids], axis=1)
    assert set(np.unique(clipped)) <= {0, 1, 2, 3, 4}
    hi = np.stack([data[f"rotor_max_{a}"] for a in ids], axis=1)
    lo = np.stack([data[f"rotor_min_{a}"] for a in ids], axis=1)
    np.testing.assert_array_equal(clipped > 0, (hi > 3.75) | (lo < 0))
    assert m["rotors"]["clipped_steps"] == int(np.sum(clipped[:-1] > 0)) > 0
    assert m["rotors"]["first_clipped_t"] == data["t"][np.flatnonzero((clipped[:-1] > 0).any(axis=1))[0]]
    assert m["rotors"]["commanded_max_N"] == pytest.approx(hi.max(), rel=1e-12)
    assert m["rotors"]["limit_N"] == {"1": 3.75, "2": 3.75, "3": 3.75}
    assert "rotors clipped:" in r.stdout and f"{m['rotors']['clipped_steps']} agent-steps" in r.stdout, r.stdout
    free = run(
        load_scenario(ROOT / "config/s1_distributed_tuned.yaml", ["horizon=1.5"]), tmp_path / "free", progress=False
    )
    assert free["rotors"]["clipped_steps"] == 0
    k = int(np.flatnonzero((clipped[:-1] > 0).any(axis=1))[0])
    fd = np.genfromtxt(tmp_path / "free" / "timeseries.csv", delimiter=",", names=True)
    assert data["z_2"][k] == fd["z_2"][k]  # the same up to the first clipped step
    assert max(abs(data[f"z_{a}"][k + 2] - fd[f"z_{a}"][k + 2]) for a in ids) > 0


def test_a_stopped_run_counts_its_last_rows_clipped_control(tmp_path):
    """A run that stops flew the control of every row it recorded (the check that stops it comes
    before the row): its last row counts; a completed run's last row (not flown) does not."""
    from blf_core.record.metrics import rotor_summary

    t = np.array([0.0, 0.01, 0.02])
    clipped = np.array([[0], [0], [2]])
    hi, lo = np.full((3, 1), 4.0), np.full((3, 1), 1.0)
    assert rotor_summary(t, clipped, hi, lo, [1], completed=True)["clipped_steps"] == 0
    r = rotor_summary(t, clipped, hi, lo, [1], completed=False)
    assert r["clipped_steps"] == 1 and r["first_clipped_t"] == 0.02
    m = run(
        load_scenario(ROOT / "config/s1_distributed_tuned.yaml", ["params.max_rotor_thrust=3.75"]),
        tmp_path / "r",
        progress=False,
    )
    data = np.genfromtxt(tmp_path / "r" / "timeseries.csv", delimiter=",", names=True)
    clip = np.stack([data[f"rotors_clipped_{a}"] for a in (1, 2, 3)], axis=1)
    assert not m["completed"] and m["rotors"]["clipped_steps"] == int(np.sum(clip > 0))
