# The simulator's view of the swarm (/swarm/status; reliable, transient local: a late subscriber
# gets the newest), published when the run starts and ends, at every new plan version and, in
# real time, at every change of the members and when its clock slips (epoch_ns).
uint32 run_id
string state           # running, completed or stopped
string reason          # why the run stopped (empty otherwise)
uint64 step            # the plant's record step
float64 t              # s of the run's time
uint32 plan_version    # the shared plan's newest version
int64[] members        # the agents in the swarm
int64 epoch_ns         # real time: the system time (ns since the Unix epoch) of the run's t = 0, so that
                       # t = (system time - epoch_ns) * rtf; re-announced when the simulator slips; 0: lockstep
float64 rtf            # real time: the real-time factor asked (simulated s per wall s); 0: lockstep
