# Scenario 1 distributed with gains found by blf-tune (not the paper's): the
# barriers of s1_distributed.yaml unchanged, k1..k6 and kb5 searched under the
# barrier, completion, 5 % margin and rotor-thrust (7.2 N, twice hover)
# constraints, 20 s trials:
#   blf-tune config/s1_distributed.yaml --out runs/tune-s1 --trials 400 --workers 2 --horizon 20 --seed 0
# Trial 247, the fastest to settle of those with a steady-state error <= 5 mm
# (the lexicographic best.yaml, trial 302, settles in 4.39 s with 7.7 mm): settled
# (|e| < 5 cm) in 4.68 s, 3.4 mm over 15..20 s. docs/PERFORMANCE.md has the study.
# Tuned in the lockstep: under asynchronous timing with jitter these gains cross the
# attitude barrier (docs/PERFORMANCE.md); not for --timing async / realtime.
# The paper-feasible gains: config/s1_distributed.yaml (scripts/run.sh --gains paper).
name: s1_distributed_tuned
mode: distributed
dt: 0.01             # s (not printed)
horizon: 100.0       # s (Figs. 11, 15, 16 show 0-100 s; Fig. 12 runs to 1000 s: --set horizon=1000)
topology: topology_path3.yaml
trajectory: helix    # eq. (50)
initial:             # Section VI-A
  X1: [0.25, 0.5, 0.05]
  X2: [0.081, 0.081, 0.081]
  X3: [0.0, 3.5, 0.0, 3.5, 0.0, 3.5]
  X4: [1.5, 0.0, 1.5, 0.0, 1.5, 0.0]
  x5: [0.0, 0.0, 0.08]
  x6: [0.0, 0.0, 0.0]
gains:               # blf-tune trial 247 (values of s1_distributed.yaml after "was")
  kb1: 10.0
  ke1: 1.0            # printed 0.42: agent 2's a_e1 estimate < 0 at t = 0
  kb3: 12.0
  ke3: 0.14
  kb5: 0.49017        # was 0.17
  k1: 1.62764e-06     # was 1.0e-5
  k2: 0.841203        # was 10.0
  k3: 0.00857224      # was 2.2e-5
  k4: 0.745618        # was 1.0
  k5: 3.74593         # was 10.0
  k6: 0.214775        # was 10.0
