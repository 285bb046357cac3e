# Ring 1-2-3-4-1 with the chord 1-3 (weight 0.5): a run-time topology change for the ring of
# topology_ring4.yaml (blf-run --timing async --graph config/topology_ring4_chord.yaml@5).
/**:
  ros__parameters:
    topology:
      agent_ids: [1, 2, 3, 4]
      edges: [1, 2, 2, 3, 3, 4, 4, 1, 1, 3]
      weights: [1.0, 1.0, 1.0, 1.0, 0.5]
