# State of one quadcopter, sent by the simulator to agent `agent_id` at lockstep `step`.
#
# Frames and units (the whole project): SI units, radians; world frame is
# inertial with z pointing up (gravity along -z); body rates are in the body frame.
# Euler angles are Z-Y-X (yaw psi, pitch theta, roll phi), paper eqs. (6)-(8).

std_msgs/Header header     # stamp = simulated time t = step * dt; frame_id = "world"
uint64 step                # lockstep index k (t = k * dt)
uint32 agent_id            # 1-based agent id, as in the topology YAML
uint32 run_id              # identity of the run (blf-launch draws it); nodes drop other runs' messages

float64[3] position        # [x, y, z] in the world frame, m
float64[3] velocity        # [xdot, ydot, zdot] in the world frame, m/s
float64[3] euler           # [phi, theta, psi] roll, pitch, yaw, rad
float64[3] body_rates      # [p, q, r] body angular rates, rad/s
