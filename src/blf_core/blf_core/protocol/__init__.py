"""How agents and plant exchange messages, without ROS: what each side buffers, when it acts.

lockstep      the lockstep protocol: buffering by step, late / duplicate / foreign messages,
              when a step may advance, what is missing (agent side and plant side)
asynchronous  agents on their own clocks: AsyncAgent (an agent's tick), Schedule (its timer),
              HeldControls and the fallback (the plant side), the run's seeds
membership    who is in the swarm: epochs by max-consensus, the members' component as an
              agent's graph, the departure remedy, join checks, run-time topology changes
stepping      the plant side's per-step sequence (state check, true margins, record, RK4)

Every ROS node and every offline engine drives these same classes. May import control,
scenario, model, kernels, params and errors; nothing above (record, engine, tools, studies).
"""
