"""Physical parameters of one quadcopter (paper Section II-C and Section VI)."""

from dataclasses import dataclass, fields

G = 9.81
"""Gravity, m/s^2 (READING-NOTES: z up, g = 9.81)."""


@dataclass(frozen=True)
class QuadParams:
    """Physical parameters; defaults are the paper's Section VI values.

    The coefficients a1..a5 and B6 of eq. (6) are computed per agent in
    ``dynamics.ParamArrays`` (B6 = diag(1/Ixx, 1/Iyy, 1/Izz): the inputs are torques;
    the paper prints b = l/I, see docs/DERIVATIONS.md, "Input convention").

    Attributes
    ----------
    mass : float
        m_i, kg (Section VI: 1.47 kg).
    Ixx, Iyy, Izz : float
        Principal moments of inertia, kg m^2 (Section VI: 1.152e-2, 1.152e-2, 2.18e-2).
    Ir : float
        Propeller (rotor) inertia, kg m^2 (Section VI: 5.2e-5).
    arm : float
        l_i, distance from the centre of mass to a rotor axis, m (Section VI: 0.28 m).
    lift_coefficient : float
        k_f in f = k_f omega^2, N s^2 (not in the paper; used only to recover rotor
        speeds for the gyroscopic term Omega_r; 0 disables the term).
    drag_coefficient : float
        k_d in tau_M = k_d omega^2, N m s^2 (not in the paper; see lift_coefficient).
    max_rotor_thrust : float or None
        Largest thrust one rotor makes, N (not in the paper). None: twice the hover thrust,
        2 m g / 4 (:attr:`rotor_limit`); ``inf``: no upper limit. The plant clips every
        rotor to [0, limit] (:func:`blf_core.model.dynamics.saturate_rotors`).
    """

    mass: float = 1.47
    Ixx: float = 1.152e-2
    Iyy: float = 1.152e-2
    Izz: float = 2.18e-2
    Ir: float = 5.2e-5
    arm: float = 0.28
    lift_coefficient: float = 2.98e-6
    drag_coefficient: float = 1.14e-7
    max_rotor_thrust: float | None = None

    @property
    def hover_rotor_thrust(self):
        """m g / 4, N: what each rotor makes in hover."""
        return self.mass * G / 4.0

    @property
    def rotor_limit(self):
        """The per-rotor thrust limit in N: ``max_rotor_thrust``, or twice hover when None."""
        return 2.0 * self.hover_rotor_thrust if self.max_rotor_thrust is None else float(self.max_rotor_thrust)

    @classmethod
    def field_names(cls):
        return [f.name for f in fields(cls)]
