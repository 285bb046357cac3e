"""blf_core: the mathematics of blf-swarm, in numpy with numba kernels (never rclpy).

Units and frames, once for the whole project: SI units and radians; the world
frame is inertial with z pointing up (gravity -g e_z, g = 9.81 m/s^2); Euler
angles are Z-Y-X (roll phi, pitch theta, yaw psi); body rates p, q, r are in the
body frame. Agents are numbered 1..N in configuration files and messages and
indexed 0..N-1 in arrays.

Layers
------
A module may import from its own layer and the layers below it, never from a layer
above; there is no import cycle (test/core/test_layers.py checks both over the sources).
Bottom to top:

errors, params  typed exceptions; a quadcopter's physical parameters (Section VI)
kernels/        the per-step hot paths as scalar loops compiled by numba
model/          graph, trajectories, links, quadcopter dynamics (eqs. 6-8)
scenario/       loading and validating a scenario, its timing section
control/        the BLF laws, the centralized and distributed controllers, baselines, t = 0 check
protocol/       lockstep and asynchronous message protocols, membership, the plant-side step
record/         the run record on disk and its metrics
engine/         the offline engines (lockstep, asynchronous event loop) and AsyncPlant
tools/          blf-run, blf-check, blf-report, blf-compare
studies/        blf-tune, blf-sweep, blf-robustness
"""
