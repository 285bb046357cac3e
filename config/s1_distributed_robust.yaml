# Scenario 1 distributed in the robust form (control.form: robust, docs/DERIVATIONS.md:
# the formation damping, the initial shift, the consensus step, the delay damping and the
# row blend, all on by default) with gains found by
# blf-tune against a fault set: every trial runs in the lockstep and, if feasible there, 5
# times more on the offline asynchronous engine with 10 % Bernoulli loss on every consensus
# link, 12 ms delay and 2 ms tick jitter (timing.seed 0..4), 20 s:
#   blf-tune config/s1_distributed.yaml --set control.form=robust --robust timing.mode=async
#     --robust timing.loss=bernoulli:0.1 --robust timing.delay=fixed:0.012
#     --robust timing.jitter=0.002 --robust-seeds 5 --trials 150 --horizon 20 --workers 2
#     --seed 0 --out runs/tune-s1-robust
# Trial 126 (the best.yaml: fastest to settle, every robust run held), found with the
# formation damping alone (the other ingredients came later; the gains were not searched
# again). Checked with all of them: lockstep 100 s settled (|e| < 5 cm) in 4.30 s, 0.097 mm
# over 95..100 s (without the shift: 3.94 s, 1.17 mm); under that fault set every barrier held
# in 10 of 10 seeds (0..9, 30 s), and under 50 ms delay and 30 % loss in 10 of 10 (none
# before the delay damping and the row blend); with 2 ms jitter and 100 ppm skew every barrier
# held up to 100 ms delay at 30 % loss, 10 seeds (docs/PERFORMANCE.md, "rows with their age").
# The same gains in the paper form hold the first fault set as well: what buys that is the
# gains (a faster attitude loop); what the robust form adds is large graphs, large initial
# errors, and delays and losses beyond 10 ms at 30 %.
# The shipped tuned paper-form gains: s1_distributed_tuned.yaml (scripts/run.sh --gains tuned).
name: s1_distributed_robust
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
control:
  form: robust       # the robust form's defaults (docs/USAGE.md); attitude filter off
gains:
  kb1: 10.0
  ke1: 1.0
  kb3: 12.0
  ke3: 0.14
  kb5: 0.470931  # blf-tune trial 126
  k1: 4.0848e-06  # blf-tune trial 126
  k2: 0.837606  # blf-tune trial 126
  k3: 0.00990039  # blf-tune trial 126
  k4: 1.79736  # blf-tune trial 126
  k5: 20.1675  # blf-tune trial 126
  k6: 3.66137  # blf-tune trial 126
