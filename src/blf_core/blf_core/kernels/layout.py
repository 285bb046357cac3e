"""Flat array layouts of the kernels, and the converters between them and Python records.

Every kernel works on flat float64 vectors whose entries sit at the offsets below:

- message row (``msg_len(N) = 14 + 6 N`` floats): what ``ConsensusState`` carries
  (:class:`ConsensusMsg` is the same record as a dataclass), offsets ``M_*``; the last 3 N
  (the per-row inputs, :func:`m_rows`) are sent only in the sum-preserving form;
- agent state (``state_len(N) = 32 + 6 N``): consensus filter states q (eq. 1), the a_e
  filters' and the per-row filters' inputs of the previous step, the attitude law's backward-difference samples,
  the attitude of the first sample (``S_X50``, its start-up), the previous input (for
  Omega_r), offsets ``S_*``, and the robust form's command filter (:func:`s_filter`);
- gains (``GAINS_LEN``): the fields of :class:`blf_core.scenario.config.Gains` in their order,
  offsets ``GAIN_*``, packed by :func:`pack_gains` (the agent kernels and
  :func:`blf_core.kernels.truth` read the same block);
- plant parameters (``PLANT_LEN``): mass, a1..a5 and b of eq. (6), the mixer constants,
  the rotor thrust limit, offsets ``PP_*``, packed by :func:`plant_params`;
- agent parameters (``P_LEN``): N, dt, psi_d, then the gains block at ``P_GAINS``, the
  plant block at ``PLANT_P``, the elapsed times of the backward differences at
  ``P_H1``, ``P_H2`` and the law's N at ``P_NF``, packed by :func:`agent_params`;
- diagnostics (``D_LEN``): the estimates, alpha values, x5d, a_b5, saturation flag,
  offsets ``D_*``.

Errors leave a kernel as a status code (``OK``, ``BAD_AB1`` ...) with the offending value;
:func:`blf_core.control.distributed.raise_fault` turns them into the usual exceptions.
"""

import math
from dataclasses import dataclass, field

import numpy as np

# ---------------------------------------------------------------- message row
M_STEP, M_ID, M_E1, M_E3, M_E1D, M_E3D = 0, 1, 2, 3, 5, 6
M_QAB1, M_QAE1, M_RAE1, M_QAB3, M_QAE3, M_RAE3, M_QA2 = 8, 9, 10, 11, 12, 13, 14


def msg_len(n):
    """Length of a message row: 14 scalars, q_alpha2 (N), q_alpha4 (2N, rows [x, y]), then the
    per-row inputs r_alpha2 (N), r_alpha4 (2N) of the step before (at :func:`m_rows`)."""
    return 14 + 6 * n


def m_rows(n):
    """Offset of r_alpha2 in a message row (r_alpha4 follows at + N)."""
    return M_QA2 + 3 * n


def wire_len(n, rows):
    """How many values of a message row from M_E1 on an agent sends: all of them with the
    sum-preserving row inputs (*rows* true), else up to the q_alpha4 block (the paper's form)."""
    return msg_len(n) - M_E1 - (0 if rows else 3 * n)


# ---------------------------------------------------------------- agent state
S_QAB1, S_QAE1, S_QAB3, S_QAE3, S_RAE1, S_RAE3, S_COUNT = 0, 1, 2, 3, 4, 5, 6
S_PREV_U, S_X5D1, S_X5D2, S_A61, S_A62, S_X50, S_QA2 = 7, 11, 14, 17, 20, 23, 26


def state_len(n):
    """Length of an agent's state vector: 26 scalars, q_alpha2 (N), q_alpha4 (2N), the own
    per-row inputs r_alpha2 (N), r_alpha4 (2N) of the last control (at :func:`s_rows`), then
    the robust form's command filter state x_c, z (3 + 3, at :func:`s_filter`; 0 in the paper form)."""
    return 32 + 6 * n


def s_filter(n):
    """Offset of the attitude command filter's state [x_c (3), z (3)] in an agent's state vector."""
    return S_QA2 + 6 * n


def s_rows(n):
    """Offset of the own per-row inputs in an agent's state vector."""
    return S_QA2 + 3 * n


# ---------------------------------------------------------------- gains
GAIN_FIELDS = ("kb1", "ke1", "kb3", "ke3", "kb5", "k1", "k2", "k3", "k4", "k5", "k6", "max_tilt")
"""The fields of config.Gains in the order of the packed gains block."""
(GAIN_KB1, GAIN_KE1, GAIN_KB3, GAIN_KE3, GAIN_KB5, GAIN_K1, GAIN_K2, GAIN_K3, GAIN_K4, GAIN_K5, GAIN_K6, GAIN_TILT) = (
    range(12)
)
GAINS_LEN = len(GAIN_FIELDS)


def pack_gains(gains):
    """The gains block (GAINS_LEN,) of a :class:`blf_core.scenario.config.Gains`: barriers in m and rad,
    gains k1..k6, max_tilt in rad, at the offsets GAIN_*."""
    return np.array([float(getattr(gains, f)) for f in GAIN_FIELDS])


# ---------------------------------------------------------------- plant and agent parameters
PP_MASS, PP_A1, PP_B, PP_KF, PP_KD, PP_ARM, PP_MIXER, PP_FMAX = 0, 1, 6, 9, 10, 11, 12, 13  # a1..a5, b (3)
PLANT_LEN = 14

P_N, P_DT, P_YAW, P_GAINS = 0, 1, 2, 3
PLANT_P = P_GAINS + GAINS_LEN  # the plant's parameters start here (P[PLANT_P:PLANT_P + PLANT_LEN])
P_H1 = PLANT_P + PLANT_LEN  # s since the previous control (backward differences, eqs. 45, 49)
P_H2 = P_H1 + 1  # s between the two controls before that
P_NF = P_H2 + 1  # the N of the law (a_b1i = kb1^2 - N l_i ...): the agent's swarm size
P_ROWS = P_NF + 1  # 1: the per-row filters take their neighbours' published inputs (sum-preserving)
P_CF = P_ROWS + 1  # 1: the attitude loop tracks the command-filtered x5d (robust form), 0: the paper's
P_CF_WN, P_CF_ZETA, P_CF_RATE = P_CF + 1, P_CF + 2, P_CF + 3  # the filter's wn (rad/s), zeta, rate limit (rad/s)
P_FD = P_CF_RATE + 1  # the robust form's formation damping ratio zeta_f (0: k4 as given, the paper's)
P_AGE = P_FD + 1  # s, the neighbour rows' age the delay damping answers (0: none; the lockstep's)
P_LEN = P_AGE + 1

ROW_INPUTS = ("paper", "sum_preserving")
"""How the per-row alpha filters (Table 1 steps 3, 5) form a neighbour's input: ``paper``,
[M_i]_lj e_j with the agent's own M_i; ``sum_preserving``, the neighbour's own [M_j]_lj e_j,
which it publishes (docs/DERIVATIONS.md, "A bias of Table 1")."""


def plant_params(pa, i):
    """Row i of ParamArrays *pa* as the kernel's physical-parameter block (PLANT_LEN,):
    mass (kg), a1..a5 and b (1/(kg m^2)) of eq. (6), kf, kd, arm (m), mixer flag, rotor thrust
    limit (N, may be inf)."""
    return np.array(
        [
            pa.m[i],
            pa.a1[i],
            pa.a2[i],
            pa.a3[i],
            pa.a4[i],
            pa.a5[i],
            pa.b[i, 0],
            pa.b[i, 1],
            pa.b[i, 2],
            pa.kf[i],
            pa.kd[i],
            pa.arm[i],
            1.0 if pa.mixer[i] else 0.0,
            pa.fmax[i],
        ]
    )


def control_params(control):
    """The robust form's block [P_CF, P_CF_WN, P_CF_ZETA, P_CF_RATE, P_FD, P_AGE] of *control* (an
    object with ``attitude_filter`` (bool), ``filter_wn``, ``filter_zeta``, ``filter_rate``,
    ``formation_damping``: scenario.config.ControlForm), or the paper form's (None)."""
    if control is None:
        return [0.0, 0.0, 1.0, math.inf, 0.0, 0.0]
    fd = float(control.formation_damping)
    if not control.attitude_filter:
        return [0.0, 0.0, 1.0, math.inf, fd, 0.0]
    return [1.0, float(control.filter_wn), float(control.filter_zeta), float(control.filter_rate), fd, 0.0]


def agent_params(n, dt, gains, yaw_d, pa, i, rows="paper", control=None):
    """Parameter vector (P_LEN,) of agent index i: N, dt (s), psi_d (rad), gains, plant, the
    backward differences' elapsed times h1 = h2 = dt, N, and the row-input form *rows*
    (:data:`ROW_INPUTS`).

    P_DT is the step of the consensus filters' forward Euler (eq. 1) from this control to the
    next; P_H1, P_H2 are the elapsed times of the last two intervals between controls. The
    lockstep has all three equal to dt; the asynchronous agent (blf_core.protocol.asynchronous) writes
    them per tick. P_NF, the N of the law, is *n* unless the agent's swarm is a part of the
    topology (blf_core.protocol.membership: the arrays keep the topology's size, N counts the members).
    *control*: the control form (:func:`control_params`; None is the paper's)."""
    head = np.array([n, dt, yaw_d], dtype=float)
    tail = [dt, dt, n, ROW_INPUTS.index(rows)] + control_params(control)
    return np.concatenate([head, pack_gains(gains), plant_params(pa, i), tail])


# ---------------------------------------------------------------- diagnostics, status codes
D_AB1, D_AE1, D_AB3, D_AE3, D_ALPHA2, D_ALPHA4, D_X5D, D_AB5, D_SAT = 0, 1, 2, 3, 4, 5, 7, 10, 11
D_LEN = 12

OK, BAD_AB1, BAD_AE1, BAD_AB3, BAD_AE3, B2_SINGULAR, THRUST_NOT_POSITIVE, BAD_AB5 = range(8)


# ---------------------------------------------------------------- records <-> rows
@dataclass
class ConsensusMsg:
    """What agent ``agent_id`` publishes at step ``step``: exactly the fields of
    ``blf_swarm_msgs/ConsensusState`` (units there)."""

    step: int
    agent_id: int
    e1: float
    e3: np.ndarray  # (2,)
    e1_dot: float  # d/dt e1 = zdot - zdot_d
    e3_dot: np.ndarray  # (2,) d/dt e3
    q_ab1: float
    q_ae1: float
    r_ae1: float  # input of the a_e1 filter at step - 1
    q_alpha2: np.ndarray  # (N,)
    q_ab3: float
    q_ae3: float
    r_ae3: float  # input of the a_e3 filter at step - 1
    q_alpha4: np.ndarray = field(default=None)  # (2N,) flattened rows [x, y]
    r_alpha2: np.ndarray = field(default=None)  # (N,) own per-row inputs at step - 1 (sum-preserving form)
    r_alpha4: np.ndarray = field(default=None)  # (2N,) the same, rows [x, y]


def message_from_row(row):
    """The ConsensusMsg of a message row (msg_len(N),)."""
    n = (len(row) - 14) // 6
    q, r = M_QA2, m_rows(n)
    return ConsensusMsg(
        step=int(row[M_STEP]),
        agent_id=int(row[M_ID]),
        e1=float(row[M_E1]),
        e3=row[M_E3 : M_E3 + 2].copy(),
        e1_dot=float(row[M_E1D]),
        e3_dot=row[M_E3D : M_E3D + 2].copy(),
        q_ab1=float(row[M_QAB1]),
        q_ae1=float(row[M_QAE1]),
        r_ae1=float(row[M_RAE1]),
        q_alpha2=row[q : q + n].copy(),
        q_ab3=float(row[M_QAB3]),
        q_ae3=float(row[M_QAE3]),
        r_ae3=float(row[M_RAE3]),
        q_alpha4=row[q + n : q + 3 * n].copy(),
        r_alpha2=row[r : r + n].copy(),
        r_alpha4=row[r + n : r + 3 * n].copy(),
    )


def message_row(m, out):
    """Write ConsensusMsg *m* into the message row *out* (msg_len(N),)."""
    n = len(m.q_alpha2)
    out[M_STEP], out[M_ID], out[M_E1] = m.step, m.agent_id, m.e1
    out[M_E3 : M_E3 + 2] = m.e3
    out[M_E1D] = m.e1_dot
    out[M_E3D : M_E3D + 2] = m.e3_dot
    out[M_QAB1], out[M_QAE1], out[M_RAE1] = m.q_ab1, m.q_ae1, m.r_ae1
    out[M_QAB3], out[M_QAE3], out[M_RAE3] = m.q_ab3, m.q_ae3, m.r_ae3
    out[M_QA2 : M_QA2 + n] = m.q_alpha2
    out[M_QA2 + n : M_QA2 + 3 * n] = m.q_alpha4
    r = m_rows(n)
    out[r : r + n] = 0.0 if m.r_alpha2 is None else m.r_alpha2
    out[r + n : r + 3 * n] = 0.0 if m.r_alpha4 is None else m.r_alpha4


def diag_dict(D):
    """Agent.last of a diagnostics row D (D_LEN,)."""
    return {
        "ab1": float(D[D_AB1]),
        "ae1": float(D[D_AE1]),
        "ab3": float(D[D_AB3]),
        "ae3": float(D[D_AE3]),
        "alpha2": float(D[D_ALPHA2]),
        "alpha4": D[D_ALPHA4 : D_ALPHA4 + 2].copy(),
        "x5d": D[D_X5D : D_X5D + 3].copy(),
        "ab5": float(D[D_AB5]),
        "saturated": bool(D[D_SAT]),
    }


def diag_row(d, out):
    """Write an Agent.last-style dict *d* into diagnostics *out* (the inverse of diag_dict): one
    row (D_LEN,), or a block (N, D_LEN) when the entries of *d* are per-agent arrays
    (scalars are broadcast to every row)."""
    out[..., D_AB1], out[..., D_AE1], out[..., D_AB3], out[..., D_AE3] = (d["ab1"], d["ae1"], d["ab3"], d["ae3"])
    out[..., D_ALPHA2] = d["alpha2"]
    out[..., D_ALPHA4 : D_ALPHA4 + 2] = d["alpha4"]
    out[..., D_X5D : D_X5D + 3] = d["x5d"]
    out[..., D_AB5] = d["ab5"]
    out[..., D_SAT] = np.asarray(d["saturated"], dtype=float)
    return out


__all__ = [
    name for name in list(globals()) if not name.startswith("_") and name not in ("dataclass", "field", "math", "np")
]
