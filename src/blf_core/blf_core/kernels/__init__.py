"""Compiled per-step kernels: the distributed agent's control law, the plant's RK4 step and
the true margins, as scalar loops that numba compiles. One module per concern, each the
compiled mirror of a readable numpy form (:mod:`blf_core.control.reference` unless named otherwise):

==================== =============================================================
``jit``              the ``kernel`` decorator, ``JIT`` and the ``BLF_JIT`` switch
``layout``           flat array layouts (offsets ``M_*``, ``S_*``, ``GAIN_*``, ``P_*``,
                     ``PP_*``, ``D_*``, status codes) and the row/record converters
``plant``            eqs. (6)-(8): Omega_r, state derivative, RK4 step, state test
``consensus_filters`` eq. (1) and Table 1 steps 1, 2, 3, 5 (a_b, a_e, the per-row alpha
                     filters, the agent's own resolvent columns), with their
                     translational twins (Section IV-B)
``altitude``         eqs. (35), (37): alpha_2 and the thrust u1 (Table 1 step 4)
``translation``      eqs. (38), (40), (41): u_v and the desired roll and pitch
``attitude``         eqs. (42)-(49): A6 and the torques
``truth``            the true centralized margins and alphas, eqs. (19), (23), (31), (34)
``agent``            agent_publish, agent_control (a composition of the above),
                     swarm_control (N agents in one call)
==================== =============================================================

Why compiled: a step of the numpy form is some 60 small numpy calls per agent, each paying
numpy's call overhead on arrays of a few elements; as compiled scalar loops the same
arithmetic pays none. test_kernels.py checks the agent kernels against ReferenceAgent along whole runs and the
plant and truth kernels against the numpy forms on random states.

One source, two ways to run it (:mod:`.jit`): compiled with numba, or the very same
functions as plain Python. The kernels use only + - * /, comparisons and ``math``
functions on float64 scalars, in a fixed order, with no reductions handed to BLAS and no
fast-math, so the compiled and the interpreted run give bit-identical results
(test_kernels.py checks that too), and the ROS agent nodes, which call the same compiled
kernel through :class:`blf_core.control.distributed.Agent`, give the offline engine's numbers bit
for bit.

May import params and errors only (and each other): the kernels know nothing of the layers
above them (model, scenario, control, ...).
"""

import numpy as np

from .agent import agent_control, agent_publish, estimates_fault, formation_damping, swarm_control
from .altitude import B2_MIN, stabilizing_function, thrust
from .attitude import attitude_control, attitude_margin, backward_difference, torques, virtual_rates
from .consensus_filters import (
    alpha2_filter_rates,
    alpha4_filter_rates,
    filter_output,
    formation_margin,
    node_rate,
    own_resolvent,
    resolvent_columns,
    tracking_margin,
)
from .jit import JIT, kernel
from .layout import *  # noqa: F401,F403  (every offset constant and converter of the layouts)
from .layout import D_LEN, GAINS_LEN, P_LEN, P_N, PLANT_LEN, msg_len, state_len
from .plant import (
    derivative,
    omega_r,
    rate_drift,
    rk4_stage,
    rk4_step,
    rotor_clip,
    rotor_forces,
    rotor_stats,
    state_fault,
)
from .truth import matrix_product, truth
from .translation import desired_angles, virtual_input_axis


def warm_up():
    """Compile, or load from the cache, every kernel for the argument types the engine and the
    nodes pass (C-contiguous float64 arrays, int64 indices), on dummy data. The nodes call it
    before they connect, so that loading the compiled code is not inside the first lockstep
    step. Returns JIT."""
    n = 3
    z = np.zeros
    lam, V = z(n), np.eye(n)
    P = np.ones(P_LEN)
    P[P_N] = n
    ml, sl = msg_len(n), state_len(n)
    agent_publish(0, 1, z(12), z(3), z(3), z(sl), z(ml))
    agent_control(
        0,
        z(12),
        z(3),
        z(3),
        z(ml),
        z((1, ml)),
        np.ones(1),
        np.ones(1),
        lam,
        V,
        np.array([0, 1], dtype=np.int64),
        P,
        z(sl),
        z(4),
        z(D_LEN),
        z(sl),
    )
    swarm_control(
        0,
        np.arange(1, n + 1, dtype=np.int64),
        z((n, 12)),
        z((n, 3)),
        z((n, 3)),
        z((n, 3)),
        z((n, ml)),
        z((n, sl)),
        np.array([0, 1, 3, 4], dtype=np.int64),
        np.array([1, 0, 2, 1], dtype=np.int64),
        np.ones(4),
        np.ones(4),
        lam,
        V,
        np.tile(P, (n, 1)),
        z((n, 4)),
        z((n, D_LEN)),
    )
    rk4_step(z((n, 12)), z((n, 4)), np.ones((n, PLANT_LEN)), 0.01, z((n, 12)))
    rotor_stats(z((n, 4)), np.ones((n, PLANT_LEN)), z((n, 3)))
    truth(z((n, 12)), z((n, 3)), z((n, 3)), z((n, n)), lam, V, np.ones(GAINS_LEN), z(n), z((n, 2)))
    state_fault(z((n, 12)), 1e-3)
    resolvent_columns(V, np.ones(n), np.array([0, 1], dtype=np.int64), z((n, 2)))
    return JIT
