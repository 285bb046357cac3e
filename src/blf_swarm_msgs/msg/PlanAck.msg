# An agent holds the plan up to this version (its answer to PlanUpdate).
uint32 run_id
int64 agent_id
uint32 version
