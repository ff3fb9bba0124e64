# Trains only at an older qntrpo, its options retired: entropy_drop_limit (qntrpo at commit 2b650ba trains qntrpo-zoo-entropy). This qntrpo reports and evaluates its runs (docs/results/entropy-bound-1m/runs.tar.gz).
# The entropy bound against the collapse the inner KL guard leaves (docs/design.md): QNTRPO of the headline
# (experiments/headline.yaml: zoo engine, δ̄ 0.4, K 10, final check and inner KL guard at the zoo's target
# KL) with each policy step lowering the entropy by at most X nats per action dimension. X is about TRPO's
# mean entropy change per iteration on the same engine (docs/results/narrowing, the headline's trpo-zoo
# runs): 0.0019 on Walker2d, 0.0023 on Hopper, 0.0038 on HalfCheetah per action dimension, so X = 0.002
# (0.004 on HalfCheetah); QNTRPO's own are 0.0044, 0.0037 and 0.0053.
# The qntrpo-zoo-innerkl, trpo-zoo and trpo-zoo-kl cells are the headline's and the matched-KL control's
# (seeds 0-2): sweeping into their directory reuses them. Walker2d-v5 only, the task on which QNTRPO's
# entropy fell furthest below TRPO's: there the bound held the entropy far above TRPO's own (6.8 at the
# end against 2.8) and QNTRPO's AUC stayed well below TRPO's, so HalfCheetah and Hopper (entropy_drop_limit
# 0.004 and 0.002) were not run. The 3 runs are docs/results/entropy-bound-1m/runs.tar.gz.
# Reproduce: qntrpo sweep experiments/entropy-bound-1m.yaml --out runs/parity --workers 2 --report docs/results/entropy-bound-1m
envs:
  Walker2d-v5: {}
algos:
  qntrpo-zoo-entropy:
    algo: qntrpo
    preset: zoo
    max_radius: 0.4
    inner_iterations: 10
    final_kl_limit: 0.01
    inner_kl_limit: 0.01
    entropy_drop_limit: 0.002
  qntrpo-zoo-innerkl:
    algo: qntrpo
    preset: zoo
    max_radius: 0.4
    inner_iterations: 10
    final_kl_limit: 0.01
    inner_kl_limit: 0.01
  trpo-zoo: {algo: trpo, preset: zoo}
  trpo-zoo-kl: {algo: trpo, preset: zoo, max_kl: 0.015}
seeds: 3
total_steps: 1000000
thresholds: {Hopper-v5: 1500, Walker2d-v5: 1500, HalfCheetah-v5: 1500}
budgets: [250000, 500000, 1000000]
eval_episodes: 10
