"""A run's scenario: loaded, defaulted and validated before anything runs.

config     load_scenario (the one loader of every command and node), strict validation, --set
timing     the timing section (lockstep | async | realtime), integer-ns periods, the fault schedule
generated  scenarios generated in code (helix_line, ground_line: N agents, for benchmarks and tests)
mission    mission files: commands with their times, checked; what each makes of the plan

May import model, kernels, params and errors; nothing above (control, protocol, record,
engine, tools, studies).
"""
