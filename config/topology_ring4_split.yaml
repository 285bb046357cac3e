# Two pairs, 1-2 and 3-4, not connected: a topology change that a running swarm of
# topology_ring4.yaml refuses (lambda_2 = 0), kept to show the refusal.
/**:
  ros__parameters:
    topology:
      agent_ids: [1, 2, 3, 4]
      edges: [1, 2, 3, 4]
      weights: [1.0, 1.0]
