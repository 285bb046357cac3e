"""blf_core: the mathematics of blf-swarm, in numpy with numba kernels (never rclpy).

Units and frames, once for the whole project: SI units and radians; the world
frame is inertial with z pointing up (gravity -g e_z, g = 9.81 m/s^2); Euler
angles are Z-Y-X (roll phi, pitch theta, yaw psi); body rates p, q, r are in the
body frame. Agents are numbered 1..N in configuration files and messages and
indexed 0..N-1 in arrays.

Modules
-------
errors      typed exceptions (ConfigError, BarrierViolation, NumericalFault)
params      physical parameters of a quadcopter (paper Section VI)
graph       topology: validation, Laplacian, neighbour sets, eigendecomposition
dynamics    eqs. (6)-(8), fixed-step RK4 with zero-order-hold inputs
trajectory  desired trajectories (50), (51) and the general YAML form
config      scenario loading, defaults, strict validation, --set overrides
laws        the BLF control laws in numpy, as the centralized controller runs them
centralized the centralized controller (Theorems 1-2 + attitude)
distributed the per-agent distributed controller (Section IV, Table 1)
reference   the paper's equations in numpy, the readable twin of kernels (tests only)
kernels     the compiled per-step kernels, one module per concern (package docstring)
checker     barrier feasibility at t = 0
protocol    the step protocol (lockstep): buffering by step, when a step may advance
stepping    the plant side's per-step sequence (offline engine and simulator node)
engine      offline engine: blf-run
record      the run record: columns, writer, reader
scenarios   scenarios generated in code (helix_line)
metrics     metrics of a run record
report      blf-report: figures and report.md
baselines   comparison methods (finite-time leader-follower, backstepping)
compare     blf-compare
cli         blf-run, blf-check
"""
