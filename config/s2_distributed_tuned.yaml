# Scenario 2 distributed with gains found by blf-tune (not the paper's): the
# barriers of s2_distributed.yaml unchanged, k1..k6 and kb5 searched under the
# barrier, completion, 5 % margin and rotor-thrust (7.2 N, twice hover)
# constraints, 20 s trials:
#   blf-tune config/s2_distributed.yaml --out runs/tune-s2 --trials 400 --workers 2 --horizon 20 --seed 0
# Trial 309 (the study's best.yaml): settled (|e| < 5 cm) in 3.58 s, then a constant
# altitude offset of 21.7 mm, the same for the three agents, at 20 s as at 100 s (no trial
# of the 400 was below 17.9 mm at 20 s). docs/PERFORMANCE.md has the study. The
# paper-feasible gains: config/s2_distributed.yaml.
name: s2_distributed_tuned
mode: distributed
dt: 0.01             # s (not printed)
horizon: 100.0       # s (Figs. 24-25 show 0-30 s; the distributed errors need longer)
topology: topology_path3.yaml
trajectory: s_shape  # eq. (51)
initial:             # Section VI-B
  X1: [-0.1, 0.6, 0.1]
  X2: [0.081, 0.081, 0.081]
  X3: [-0.1, 3.5, 0.3, 3.5, 0.8, 3.5]
  X4: [0.08, 0.0, 0.08, 0.0, 0.08, 0.0]   # printed garbled "[0.08, 0.5, 0.0] (0.08, 0, 0.08, 0)": read as
                                          # x-velocity 0.08, y-velocity 0 for every agent (docs/DERIVATIONS.md)
  x5: [0.0, 0.0, 0.08]
  x6: [0.0, 0.0, 0.0]
gains:               # blf-tune trial 309 (values of s2_distributed.yaml after "was")
  kb1: 10.0
  ke1: 1.0            # printed 0.42: a_e1 estimates < 0 at t = 0
  kb3: 12.0
  ke3: 0.4            # printed 0.14: desired tilt at t = 0 outside the attitude barrier
  kb5: 0.493778       # was 0.17
  k1: 0.0100604       # was 1.0e-5
  k2: 1.05664         # was 10.0
  k3: 0.0119437       # was 2.2e-5
  k4: 1.15843         # was 1.0
  k5: 1.27349         # was 10.0
  k6: 1.60905         # was 10.0
