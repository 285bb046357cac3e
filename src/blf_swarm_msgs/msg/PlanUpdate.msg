# A new version of the swarm's shared plan (blf_core/model/plan.py): the command that makes it,
# from t_start on. Published by the simulator (reliable, transient local: a late joiner gets
# them all); every agent applies the versions in order and answers with PlanAck.
uint32 run_id
uint32 version          # the version this update makes: 1, 2, ... (the scenario's trajectory is 0)
float64 t_start         # s of the run's time: the plan changes from here on, for every agent
MissionCommand command
