# Trains only at an older qntrpo, its options retired: value_precision (qntrpo at commit 2d34c5c trains trpo-critic-f32). This qntrpo reports and evaluates its runs (docs/results/value-precision-1m/runs.tar.gz).
# The learning check for the float32 critic (the speed issue, part 2): our TRPO with the library's
# defaults before the fair test (the paper preset with the Fisher on a fifth: batch 15000, 25 L-BFGS
# iterations of the value fit on the whole batch), the value network in float64 and in float32
# (--value-precision float32, 0.41-0.43x the fit's time in bench/results/critic.md), 1M steps, seeds 0-2.
# Everything but the critic's arithmetic is the same, so the two lines differ by what float32 changes in
# the fit and in the value predictions GAE uses. Hopper-v5 ran first, Walker2d-v5 in a later session.
# Reproduce: qntrpo sweep experiments/value-precision-1m.yaml --out runs/critic --workers 2 --report docs/results/value-precision-1m
envs:
  Hopper-v5: {}
  Walker2d-v5: {}
algos:
  trpo: {algo: trpo}
  trpo-critic-f32: {algo: trpo, value_precision: float32}
preset: paper
fisher_fraction: 0.2
seeds: 3
total_steps: 1000000
thresholds: {Hopper-v5: 1500, Walker2d-v5: 1500}
budgets: [250000, 500000, 1000000]
eval_episodes: 10
