# Scenario 1 (paper Section VI-A, eq. 50): helix, line formation, centralized
# controller. The printed values (s1_printed_centralized.yaml) start outside the
# altitude formation barrier: E1(0)^T L E1(0) = 0.365 > ke1^2 = 0.1849. This
# variant changes one value, ke1, to the smallest round value for which blf-check
# passes every barrier (0.65 still violates the attitude barrier of agent 3).
name: s1_centralized
mode: centralized
dt: 0.005            # s (not printed; at 0.01 s a small limit cycle remains: |tau| 0.14 N m, |e| 6 mm)
horizon: 30.0        # s (Figs. 5-9 show 0-30 s)
topology: topology_path3.yaml
trajectory: helix    # eq. (50)
initial:             # Section VI-A
  X1: [0.25, 0.5, 0.05]
  X2: [0.081, 0.081, 0.081]
  X3: [0.0, 3.5, 0.0, 3.5, 0.0, 3.5]
  X4: [1.5, 0.0, 1.5, 0.0, 1.5, 0.0]
  x5: [0.0, 0.0, 0.08]
  x6: [0.0, 0.0, 0.0]
gains:               # Section VI-A.1
  kb1: 1.0
  ke1: 0.7            # printed 0.43: 0.43^2 = 0.1849 < E1^T L E1 = 0.365 at t = 0
  kb3: 1.12
  ke3: 0.14
  kb5: 0.17
  k1: 1.0
  k2: 1.0
  k3: 1.0
  k4: 1.0
  k5: 1.0
  k6: 1.0
