# What became of an accepted mission command (/swarm/outcome; reliable, transient local), also
# written to the run's commands.jsonl: reached when the run reaches its end, preempted when a
# newer command replaced its part of the plan (centre, offsets) first.
uint32 run_id
uint32 version         # the plan version the command made
string command
string outcome         # reached or preempted
string preempted_by    # the command that replaced it (empty when reached)
uint64 step            # the record row of the outcome
float64 t              # s of the run's time
float64 max_error      # m: reached: the agents' largest distance from the plan at its end; else 0
