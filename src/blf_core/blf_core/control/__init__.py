"""The control laws: the paper's controllers, the comparison methods and the t = 0 check.

laws         the BLF laws in numpy as the centralized controller runs them: stabilizer, thrust
             (18), virtual input (30), desired angles (41), attitude (45)/(49); the robust
             form's command filter and filtered attitude loop (twins of the kernels)
centralized  the centralized controller (Theorems 1-2 + attitude)
distributed  the per-agent distributed controller on the kernels (Section IV, Table 1): Agent, Swarm
baselines    comparison methods (finite-time leader-follower, backstepping)
checker      barrier feasibility at t = 0 (blf-check)
sampled      the sampled-data loop's fastest formation mode, its growth rate (blf-check)
shift        the robust form's initial shift: each agent's reference starts at its own state
reference    the paper's equations in numpy, the readable twin of the kernels (tests only)

May import scenario, model, kernels, params and errors; nothing above (protocol, record,
engine, tools, studies).
"""
