# A run-time change of the swarm's graph as the simulator judged it (/swarm/topology; the typed
# twin of blf/sim/topology, which the agents read): accepted with the version and the time it
# takes effect, or refused with the reason.
uint32 run_id
string source          # where the change came from (a file, blf-topology, the schedule)
float64 t_asked        # s of the run's time
bool accepted
string reason          # why it was refused (empty when accepted)
uint32 version         # the topology's version from t_effective on (accepted)
float64 t_effective    # s (accepted)
int64[] agent_ids
int64[] edges          # pairs of agent ids, flattened
float64[] weights      # one per edge
