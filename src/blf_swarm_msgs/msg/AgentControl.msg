# Control input agent `agent_id` sends the simulator for lockstep `step`
# (held constant over [t_k, t_k + dt), zero-order hold).
#
# Convention (see docs/DERIVATIONS.md, "Input convention"): torque holds true
# body torques in N m and the dynamics use p_dot = ... + tau_phi / Ixx. The paper
# prints b1 = l / Ixx, which only has consistent units if its u2..u4 are forces
# on the arm (u2 = tau_phi / l). The closed loop is the same either way because
# the control law (49) divides by B6.

std_msgs/Header header     # stamp = simulated time of `step`
uint64 step                # lockstep index k this control is for
uint32 agent_id            # 1-based agent id
uint32 run_id              # identity of the run (blf-launch draws it); nodes drop other runs' messages

float64 thrust             # u1: total rotor thrust along body z, N
float64[3] torque          # [tau_phi, tau_theta, tau_psi] body torques (paper u2, u3, u4), N m

# What the controller computed on the way (agent `agent_id`'s own values; the
# simulator records them in the run record, nobody controls with them)
float64[3] desired_euler   # [phi_d, theta_d, psi_d] from eq. (41), rad
bool saturated             # (41) was clipped to +-max_tilt at this step
float64 ab5                # attitude barrier margin kb5^2 - |e5|^2, rad^2
float64 ab1                # the agent's estimate of a_b1, m^2 (centralized: the true value)
float64 ae1                # the agent's estimate of a_e1, m^2
float64 ab3                # the agent's estimate of a_b3, m^2
float64 ae3                # the agent's estimate of a_e3, m^2
float64 alpha2             # alpha_2i used for u1, m/s (eq. 37)
float64[2] alpha4          # alpha_4i used for u_v, m/s (eq. 40)

# Asynchronous timing (timing.mode realtime; 0 in the lockstep, where header.stamp is
# the step's time). In real-time mode header.stamp is the simulated time of the agent's
# control tick and `step` counts its controls (0 first; ticks without a new state make none).
float64 state_stamp        # simulated time of the own state this control was computed from, s
float64 lateness           # how late the tick fired after it was due on the agent's clock, s
float64 neighbour_age_max  # age of the oldest neighbour consensus message used at the tick, s
float64 neighbour_age_mean # mean age of the neighbour consensus messages used, s
float64 stale              # how many of them were older than timing.stale_after (a count)

# Membership (real-time mode; blf_core.membership): the sender's epochs, one per agent id of the
# topology (odd = in the swarm); the simulator merges them to know the swarm's members. Empty in
# the lockstep.
uint32[] membership
