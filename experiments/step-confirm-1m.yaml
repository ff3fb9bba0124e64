# Trains only at an older qntrpo, its options retired: ratio_quantile (qntrpo at commit 6f196ce trains qntrpo-quantile99). This qntrpo reports and evaluates its runs (docs/results/step-confirm-1m/runs.tar.gz).
# Confirmation at 1M steps, 5 seeds, of the step screen's lead (experiments/step-screen.yaml,
# docs/results/step-screen): the ratio guard on the 99th percentile of |log π/π_old| instead of its largest
# value (qntrpo-quantile99). It is compared with the library's defaults, whose runs are the headline's
# qntrpo-zoo-guardstop-ratio20-powell. That line is the defaults written out on the zoo preset. Its seeds
# 0-2 are in docs/results/bfgs-1m/runs.tar.gz and seeds 3-4 in docs/results/headline/qntrpo-powell-runs.tar.gz.
# The comparison also has our TRPO with the zoo preset and sb3-contrib's TRPO with the rl-zoo settings,
# whose runs are the parity study's (docs/results/parity/runs.tar.gz). All of these are reused: unpack the
# three archives into runs/parity (the two QNTRPO archives into one label folder), and only
# qntrpo-quantile99 trains. HalfCheetah-v5 gets the zoo's target KL of 0.04 on every line, as in the
# headline.
# Staged by seeds. Stage 1 (seeds: 3, seeds 0-2) ran on 2026-12-22 on a 2-core AMD EPYC, 9 runs in about
# 60 minutes. It rejected the quantile guard (docs/results/step-confirm-1m/reading.md), so stage 2 (seeds: 5)
# was not run. docs/results/step-confirm-1m/runs.tar.gz holds the nine new runs, packed with --final.
# Reproduce: qntrpo sweep experiments/step-confirm-1m.yaml --out runs/parity --workers 2 --report docs/results/step-confirm-1m
envs:
  Hopper-v5: {}
  Walker2d-v5: {}
  HalfCheetah-v5:
    qntrpo-zoo-guardstop-ratio20-powell: &cheetah {final_kl_limit: 0.04, inner_kl_limit: 0.04}
    qntrpo-quantile99: *cheetah
algos:
  qntrpo-zoo-guardstop-ratio20-powell:
    algo: qntrpo
    preset: zoo
    max_radius: 0.4
    inner_iterations: 10
    final_kl_limit: 0.01
    inner_kl_limit: 0.01
    guard_stop: true
    ratio_limit: 20
    curvature_test: powell
    scale_initial_hessian: true
  qntrpo-quantile99: {algo: qntrpo, ratio_quantile: 0.99}
  trpo-zoo: {algo: trpo, preset: zoo}
  sb3-trpo: {}
seeds: 3
total_steps: 1000000
thresholds: {Hopper-v5: 1500, Walker2d-v5: 1500, HalfCheetah-v5: 1500}
budgets: [250000, 500000, 1000000]
eval_episodes: 10
