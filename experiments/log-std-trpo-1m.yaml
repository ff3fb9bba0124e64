# Trains only at an older qntrpo, its options retired: log_std_step (qntrpo at commit 2b650ba trains qntrpo-zoo-stdtrpo). This qntrpo reports and evaluates its runs (docs/results/log-std-trpo-1m/runs.tar.gz).
# QNTRPO with the log-std moved by TRPO's step (--log-std-step trpo) against the narrowing of its inner
# steps (docs/design.md): QNTRPO of the headline (experiments/headline.yaml: zoo engine, δ̄ 0.4, K 10, final
# check and inner KL guard at the zoo's target KL) whose log-std takes its part of TRPO's step at θ_old (to
# the inner KL limit) while QNTRM moves the mean only. The headline's runs narrowed the policy the faster
# the more inner steps QNTRM accepted (docs/results/narrowing), and neither bounding the entropy
# (experiments/entropy-bound-1m.yaml) nor stopping at the guard (experiments/guard-stop-1m.yaml) kept it
# near TRPO's.
# The qntrpo-zoo-innerkl, trpo-zoo and trpo-zoo-kl cells are the headline's and the matched-KL control's
# (seeds 0-2), and so are experiments/guard-stop-1m.yaml's: sweeping into their directory reuses them. A
# screen, Walker2d-v5 and seeds 0-1 only: its AUC was the guard-only QNTRPO's (1679 ± 614 against
# 1661 ± 675), below the guard stop's and the matched-KL TRPO's, with the entropy held high (5.55 and
# 6.38 at the end against TRPO's 2.55), so it went no further. The runs are
# docs/results/log-std-trpo-1m/runs.tar.gz.
# Reproduce: qntrpo sweep experiments/log-std-trpo-1m.yaml --out runs/parity --workers 2 --report docs/results/log-std-trpo-1m
envs:
  Walker2d-v5: {}
algos:
  qntrpo-zoo-stdtrpo:
    algo: qntrpo
    preset: zoo
    max_radius: 0.4
    inner_iterations: 10
    final_kl_limit: 0.01
    inner_kl_limit: 0.01
    log_std_step: trpo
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
seeds: [0, 1]
total_steps: 1000000
thresholds: {Hopper-v5: 1500, Walker2d-v5: 1500, HalfCheetah-v5: 1500}
budgets: [250000, 500000, 1000000]
eval_episodes: 10
