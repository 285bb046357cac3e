# Consensus state agent `agent_id` publishes to its graph neighbours at lockstep `step`
# (paper Section IV, Table 1). Everything a neighbour j needs to run its own
# high-pass consensus filters (eq. 1) and its distributed control (eqs. 35, 38).
# Nothing here is another agent's data: every field is agent `agent_id`'s own.
#
# Units: e1, e3 in m; e1_dot, e3_dot in m/s; q and r of the a_b and a_e filters
# in m^2; the per-row alpha filters in 1/m (rows of (a_e I + a_b L)^-1 E: 1/m^2 times m).
# The discrete filters and the one-step-late r values: docs/DERIVATIONS.md.

std_msgs/Header header     # stamp = simulated time of `step`
uint64 step                # lockstep index k whose states produced these values
uint32 agent_id            # 1-based id of the publishing agent
uint32 run_id              # identity of the run (blf-launch draws it); nodes drop other runs' messages

float64 e1                 # altitude tracking error e_1i = z_i - z_id, m
float64[2] e3              # planar tracking error e_3i = [x_i - x_id, y_i - y_id], m
float64 e1_dot             # d/dt e1 = zdot_i - zdot_id, m/s (for the exact d/dt of the estimates)
float64[2] e3_dot          # d/dt e3, m/s

# Altitude (Table 1)
float64 q_ab1              # consensus state q_{i,a_b1} (input r = e1^2), m^2
float64 q_ae1              # consensus state q_{i,a_e1}, m^2
float64 r_ae1              # its input r_{i,a_e1} = sum_{j in N_i} a_ij (e1i - e1j)^2 of step - 1, m^2
float64[] q_alpha2         # per-row consensus states q_{i,alpha2_l}, l = 1..N (length N)

# Translational (Section IV-B)
float64 q_ab3              # consensus state q_{i,a_b3} (input r = |e3|^2), m^2
float64 q_ae3              # consensus state q_{i,a_e3}, m^2
float64 r_ae3              # its input r_{i,a_e3} = sum_{j in N_i} a_ij |e3i - e3j|^2 of step - 1, m^2
float64[] q_alpha4         # per-row 2-vector consensus states q_{i,alpha4_l}, l = 1..N,
                           # flattened [l1_x, l1_y, l2_x, l2_y, ...] (length 2N)

# Sum-preserving form of Table 1 (scenario consensus.row_inputs: sum_preserving; empty in the
# paper's form): the sender's own inputs of its per-row filters at step - 1, 1/m.
float64[] r_alpha2         # [(a_e1 I + a_b1 L)^-1]_{l,i} e_1i with the sender's estimates, l = 1..N (length N)
float64[] r_alpha4         # the same with e_3i, flattened like q_alpha4 (length 2N)

# Membership (real-time mode; blf_core.membership): who is in the swarm as the sender knows it.
# An epoch per agent of the topology, in the order of topology.agent_ids: odd = in the swarm,
# even = out; merged by element-wise max. Empty in the lockstep.
uint32 topology_version    # version of the topology the sender controls with (0: the run's own)
uint32[] membership        # epochs, one per agent id of the topology (length N or 0)
