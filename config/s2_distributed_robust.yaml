# Scenario 2 distributed in the robust form (control.form: robust: the formation damping,
# the initial shift, the consensus step, the delay damping and the row blend,
# docs/DERIVATIONS.md) with gains found by blf-tune against a fault
# set, as s1_distributed_robust.yaml: every lockstep-feasible trial also runs 5 times on the
# offline asynchronous engine with 10 % loss, 12 ms delay and 2 ms jitter (timing.seed
# 0..4), 20 s:
#   blf-tune config/s2_distributed.yaml --set control.form=robust --robust timing.mode=async
#     --robust timing.loss=bernoulli:0.1 --robust timing.delay=fixed:0.012
#     --robust timing.jitter=0.002 --robust-seeds 5 --trials 150 --horizon 20 --workers 2
#     --seed 0 --out runs/tune-s2-robust
# Trial 112 (the best.yaml), found with the formation damping alone (the other ingredients
# came later). With them: lockstep 100 s settled in 2.70 s, 0.081 mm (without the shift 7.9 s
# and 2 cm, Table 1's alpha_2 bias left by the opening transient); the fault set above held in
# 10 of 10 seeds (0..9, 30 s), 50 ms delay with 30 % loss in 10 of 10 (docs/PERFORMANCE.md).
name: s2_distributed_robust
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
control:
  form: robust       # the robust form's defaults (docs/USAGE.md); attitude filter off
gains:
  kb1: 10.0
  ke1: 1.0
  kb3: 12.0
  ke3: 0.4
  kb5: 0.468503  # blf-tune trial 112
  k1: 0.00426677  # blf-tune trial 112
  k2: 0.559956  # blf-tune trial 112
  k3: 0.010556  # blf-tune trial 112
  k4: 0.484638  # blf-tune trial 112
  k5: 1.46278  # blf-tune trial 112
  k6: 1.21487  # blf-tune trial 112
