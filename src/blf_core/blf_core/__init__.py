"""blf_core: the mathematics of blf-swarm, in numpy/scipy only (never rclpy).

Units and frames, once for the whole project: SI units and radians; the world
frame is inertial with z pointing up (gravity -g e_z, g = 9.81 m/s^2); Euler
angles are Z-Y-X (roll phi, pitch theta, yaw psi); body rates p, q, r are in the
body frame. Agents are numbered 1..N in configuration files and messages and
indexed 0..N-1 in arrays.

Modules
-------
errors      typed exceptions (ConfigError, BarrierViolation, NumericalFault)
params      physical parameters of a quadcopter (paper Section VI)
graph       topology: validation, Laplacian, neighbour sets, resolvent (a_e I + a_b L)^-1
dynamics    eqs. (6)-(8), fixed-step RK4 with zero-order-hold inputs
trajectory  desired trajectories (50), (51) and the general YAML form
config      scenario loading, defaults, strict validation, --set overrides
laws        the BLF control laws shared by both controllers (Theorems 1-2, Section V)
centralized the centralized controller (Theorems 1-2 + attitude)
distributed the per-agent distributed controller (Section IV, Table 1)
reference   the paper's equations in numpy, the readable twin of kernels (tests only)
kernels     the compiled per-step kernels, one module per concern (package docstring)
checker     barrier feasibility at t = 0
engine      offline engine: lockstep loop, recorder, run record
metrics     metrics of a run record
"""
