# The simulator's view of the swarm (/swarm/status; reliable, transient local: a late subscriber
# gets the newest), published when the run starts and ends, at every new plan version and, in
# real time, at every change of the members.
uint32 run_id
string state           # running, completed or stopped
string reason          # why the run stopped (empty otherwise)
uint64 step            # the plant's record step
float64 t              # s of the run's time
uint32 plan_version    # the shared plan's newest version
int64[] members        # the agents in the swarm
