# The guard stop with a loose ratio guard, against the concentration that the step diagnostic finds late
# in a run (docs/results/ratios-zoo-late: at iteration 250 on Walker2d QNTRPO's guarded step takes 94% of
# its surrogate gain from 10 of the 2048 samples, with a largest importance ratio of about 6000 inside the
# mean KL limit; TRPO's largest is 11-17). QNTRPO of experiments/guard-stop-1m.yaml with --ratio-limit 20,
# so that no sample's π/π_old leaves [1/20, 20] while QNTRM runs: above TRPO's own largest ratios, far below
# QNTRPO's.
# The qntrpo-zoo-guardstop, qntrpo-zoo-innerkl and trpo-zoo-kl cells are those of experiments/guard-stop-1m.yaml
# and the matched-KL control (seeds 0-2): sweeping into their directory reuses them.
# Hopper-v5 and HalfCheetah-v5 (the headline's per-task KL targets, HalfCheetah 0.04) joined after Walker2d;
# the guard stop alone was run on Walker2d only. The ratio-guard runs are packed with the headline's
# (docs/results/headline/qntrpo-ratio-runs.tar.gz, seeds 0-4); trpo-zoo is the parity cell, reused.
# Reproduce: qntrpo sweep experiments/ratio-guard-1m.yaml --out runs/parity --workers 2 --report docs/results/ratio-guard-1m
envs:
  Hopper-v5:
    skip: [qntrpo-zoo-guardstop]
  Walker2d-v5: {}
  HalfCheetah-v5:
    skip: [qntrpo-zoo-guardstop]
    qntrpo-zoo-guardstop-ratio20: {final_kl_limit: 0.04, inner_kl_limit: 0.04}
    qntrpo-zoo-innerkl: {final_kl_limit: 0.04, inner_kl_limit: 0.04}
    trpo-zoo-kl: {max_kl: 0.06}
algos:
  qntrpo-zoo-guardstop-ratio20:
    algo: qntrpo
    preset: zoo
    max_radius: 0.4
    inner_iterations: 10
    final_kl_limit: 0.01
    inner_kl_limit: 0.01
    guard_stop: true
    ratio_limit: 20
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
