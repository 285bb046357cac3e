# The swarm as it flies (/swarm/progress; best effort, published every progress_period s of the
# run's time while anyone subscribes): the smallest margins of one record row and each agent's
# distance from its plan position.
uint32 run_id
uint64 step            # the record row
float64 t              # s of the run's time
uint32 plan_version    # the shared plan's newest version
float64[] margins      # smallest over the agents of the true a_b1, a_e1, a_b3, a_e3 and the agents' a_b5
int64[] agent_ids
float64[] errors       # m: |p_i - p_d,i|, each agent's distance from its plan position
