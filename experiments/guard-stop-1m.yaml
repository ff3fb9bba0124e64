# The guard stop against the narrowing of QNTRPO's later inner steps (docs/design.md, "Bounding the whole
# step"): QNTRPO of the headline (experiments/headline.yaml: zoo engine, δ̄ 0.4, K 10, final check and
# inner KL guard at the zoo's target KL) with --guard-stop, so that the inner loop ends at the first trial
# point the inner KL guard refuses, that step shortened to the guard's boundary. The headline's runs
# narrowed the policy the faster the more inner steps QNTRM accepted (docs/results/narrowing); with the
# stop, QNTRM's steps grow until they reach the KL limit and end there.
# The qntrpo-zoo-innerkl, trpo-zoo and trpo-zoo-kl cells are the headline's and the matched-KL control's
# (seeds 0-2): sweeping into their directory reuses them. Stage 1 is Walker2d-v5, the task on which
# QNTRPO's entropy fell furthest (HalfCheetah and Hopper follow: their cells are the ones commented out
# below). The runs are docs/results/guard-stop-1m/runs.tar.gz.
# Reproduce: qntrpo sweep experiments/guard-stop-1m.yaml --out runs/parity --workers 2 --report docs/results/guard-stop-1m
envs:
  Walker2d-v5: {}
  # HalfCheetah-v5:
  #   qntrpo-zoo-guardstop: {final_kl_limit: 0.04, inner_kl_limit: 0.04}
  #   qntrpo-zoo-innerkl: {final_kl_limit: 0.04, inner_kl_limit: 0.04}
  #   trpo-zoo-kl: {max_kl: 0.06}
  # Hopper-v5: {}
algos:
  qntrpo-zoo-guardstop:
    algo: qntrpo
    preset: zoo
    max_radius: 0.4
    inner_iterations: 10
    final_kl_limit: 0.01
    inner_kl_limit: 0.01
    guard_stop: true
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
