"""ROS glue shared by the blf-swarm nodes (``blf_agent``, ``blf_sim``); no control law here.

=============  ================================================================
interface.py   topic names, QoS profiles, node parameters -> validated Scenario
wire.py        lockstep messages <-> CDR bytes (step, agent id, float64 values)
cdr.py         CDR codec without message objects; fixed-offset layouts
executor.py    LeanExecutor (every node's), BLF_EXECUTOR choice
runtime.py     Finished (a node's end), linger, BLF_PROFILE_DIR profiling
identity.py    run ids and run-tagged status strings (no rclpy)
=============  ================================================================
"""
