"""The sampled-data check of the distributed law (docs/DERIVATIONS.md, "Why large graphs
oscillate"): how fast the formation's fastest mode grows or decays in the closed loop as it
is implemented, at the scenario's control step.

In continuous time the translational law (38) gives each Laplacian mode lambda of the
formation error, about exact tracking, ``e'' + k4 e' + (lambda / a_e3) e = 0`` (the
formation term -(L E3)_i / a_e3 is a stiffness, -k4 e4 the only damping; the e3 / a_b3 and
alpha_4 terms are small there). The fastest mode, omega = sqrt(lambda_max(L) / a_e3) with
a_e3 = ke3^2 at zero error, has the damping ratio k4 / (2 omega): 0.014 for the tuned
scenario 1 gains on a 30-agent graph. The control step, the backward differences of the
attitude loop and the attitude loop's own lag add a phase lag that grows with omega dt, and
a lightly damped mode needs little of it to grow. How much exactly depends on every gain of
the cascade, so the check does not fit a formula: it runs the closed loop twice from exact
tracking, once with the fastest mode excited by 10 um, and measures the growth rate of the
difference (the linearised loop's, since the difference stays small), with the kernels the
runs use. A positive rate means an oscillation that grows until a barrier is crossed (a_b5
first: the desired tilt follows the mode at omega); how soon depends on the rate and the start.
"""

import copy
import math
from dataclasses import dataclass, replace

import numpy as np

from blf_core.control.distributed import Swarm
from blf_core.errors import RunStopped
from blf_core.kernels import formation_damping
from blf_core.model.dynamics import Plant


@dataclass
class ModeGrowth:
    """The fastest formation mode of a scenario (see module docstring).

    lam : lambda_max(L);  omega : rad/s, sqrt(lambda_max / ke3^2);  omega_dt : omega dt;
    k4 : the velocity gain at zero error (the robust form's formation damping included);
    zeta : k4 / (2 omega), its continuous-time damping ratio;  growth : 1/s, the measured
    growth rate of the excited difference (> 0: unstable), nan when the unperturbed run
    itself stopped (stop: why)."""

    lam: float
    omega: float
    omega_dt: float
    k4: float
    zeta: float
    growth: float
    stop: str = ""

    @property
    def unstable(self):
        return bool(self.growth > 0.0)


def tracking_start(scn):
    """The scenario's initial state moved onto its reference at t = 0 (positions and velocities;
    the attitude at the paper form's desired attitude of that state, two fixed-point passes,
    rates 0)."""
    from blf_core.control.checker import desired_attitude
    from blf_core.scenario.config import ControlForm

    pd, vd, _ = scn.trajectory(0.0)
    x0 = np.array(scn.x0, dtype=float)
    x0[:, 0:3], x0[:, 3:6], x0[:, 9:12] = pd, vd, 0.0
    s = copy.copy(scn)
    s.control = ControlForm()
    for _ in range(2):
        s.x0 = x0
        x5d, _ = desired_attitude(s)
        x0 = x0.copy()
        x0[:, 6:9] = x5d
    return x0


def _fly(scn, x0, steps):
    """States (steps + 1, N, 12) of the lockstep closed loop from x0; raises RunStopped where a
    check of the law fails. Without the initial shift: the probe's excitation is an error the
    loop must carry, not a start the shift would plan away."""
    control = scn.control if scn.control is None else replace(scn.control, initial_shift=0.0)
    swarm = Swarm(scn.graph, scn.gains, scn.params, scn.trajectory, scn.dt, rows=scn.row_inputs, control=control)
    plant = Plant(x0, scn.params)
    out = [plant.x.copy()]
    for k in range(steps):
        pd, vd, ad = scn.trajectory(k * scn.dt)
        U, _ = swarm(k, plant.x, pd, vd, ad)
        plant.step(U, scn.dt)
        out.append(plant.x.copy())
    return np.array(out)


def formation_mode(scn, seconds=8.0, eps=1e-5):
    """:class:`ModeGrowth` of a distributed scenario: the closed loop flown *seconds* from exact
    tracking (:func:`tracking_start`) with and without the positions displaced by at most *eps*
    m (a fixed random pattern plus the eigenvector of lambda_max(L), so that every mode is
    excited). The growth rate is the least-squares slope of log max |roll, pitch difference|
    per quarter second over the last half: the fast formation modes move the position by
    a1 / omega^2 but the attitude by a1 / g, so the attitude shows them first."""
    lam, v = scn.graph.lambda_max, scn.graph.eigvecs[:, -1]
    omega = math.sqrt(lam / scn.gains.ke3**2)
    k4 = formation_damping(scn.gains.k4, scn.control.formation_damping, scn.graph.eigvals, scn.gains.ke3**2, 0.0)
    res = ModeGrowth(lam, omega, omega * scn.dt, k4, k4 / (2.0 * omega), math.nan)
    block = max(1, int(round(0.25 / scn.dt)))
    steps = block * max(8, int(round(seconds / (block * scn.dt))))
    x0 = tracking_start(scn)
    xp = x0.copy()
    r = np.random.default_rng(0).standard_normal((len(v), 2))
    r[:, 0] += v / np.max(np.abs(v))
    xp[:, 0:2] += eps * r / np.max(np.abs(r))
    try:
        a = _fly(scn, x0, steps)
    except RunStopped as e:
        res.stop = f"the unperturbed run stopped: {e}"
        return res
    try:
        b = _fly(scn, xp, steps)
    except RunStopped as e:  # the excited run crossed a barrier: the mode grew
        res.growth, res.stop = math.inf, f"the excited run stopped: {e}"
        return res
    d = np.abs(b[1:, :, 6:8] - a[1:, :, 6:8]).reshape(steps // block, -1).max(axis=1)
    t = block * scn.dt * np.arange(len(d))
    half = t >= 0.5 * t[-1]
    res.growth = float(np.polyfit(t[half], np.log(np.maximum(d[half], 1e-300)), 1)[0])
    return res


def sampled_note(scn):
    """blf-check's line on the sampled-data loop of a distributed scenario (None otherwise):
    the fastest formation mode, its damping, the first-order condition and the measured
    growth rate (:func:`formation_mode`)."""
    if scn.mode != "distributed" or scn.n < 2:
        return None
    m = formation_mode(scn)
    floored = m.k4 > scn.gains.k4
    gain = f"k4 = {m.k4:.3g}" + (f" (the formation damping's floor; gains.k4 = {scn.gains.k4:.3g})" if floored else "")
    head = (
        f"sampled-data: fastest formation mode lambda_max(L) = {m.lam:.4g}, omega = sqrt(lambda_max / ke3^2) = "
        f"{m.omega:.3g} rad/s, omega dt = {m.omega_dt:.3g}, {gain}, damping k4 / (2 omega) = {m.zeta:.3g}"
    )
    bound = 0.5 * m.omega**2 * scn.dt  # the ZOH's half-step delay against the damping, to first order
    if m.stop and not math.isinf(m.growth):
        return f"{head}; the closed loop from exact tracking stopped ({m.stop})"
    if m.unstable:
        return (
            f"{head}; growth on the implemented loop {m.growth:+.3g} 1/s: UNSTABLE, expect an oscillation at "
            f"about {m.omega / (2 * math.pi):.2g} Hz that grows until a barrier is crossed (how soon depends on "
            f"the rate and the start; first-order condition k4 > omega^2 dt / 2 = {bound:.3g}; "
            + (
                "raise control.formation_damping or lower dt)"
                if floored
                else "raise k4, lower dt, or control.formation_damping)"
            )
        )
    return f"{head}; growth on the implemented loop {m.growth:+.3g} 1/s: stable"
