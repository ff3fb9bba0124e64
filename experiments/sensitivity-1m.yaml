# The sensitivity screen's leads confirmed at 1M steps with 5 seeds (the fair-test issue's part 2):
# docs/results/sensitivity-screen found QNTRPO's defaults insensitive to δ̄ and K, and two leads at 300k
# steps on 2 seeds: the defaults with δ₀ 0.0025 (ahead on Hopper-v5 and HalfCheetah-v5, behind on
# Walker2d-v5) and TRPO at max_kl 0.02 (ahead on Hopper-v5 and Walker2d-v5). Both against the headline's
# lines, whose cells (qntrpo-zoo-guardstop-ratio20-powell, the defaults; trpo-zoo; sb3-trpo) this spec
# names with the same settings: sweeping into the parity directory reuses them (experiments/headline.yaml
# says where their runs are packed). HalfCheetah-v5's QNTRPO takes the zoo's KL of 0.04 there, as in the
# headline; TRPO's max_kl 0.02 is the same on every task.
# 30 new runs of 1M steps. They ran on 2026-12-15 on a 2-core Intel Xeon in 77 minutes, two at a time
# (the headline's runs ran on a 2-core AMD EPYC, so the report's seconds per iteration do not compare
# across those lines). The new runs are packed in docs/results/sensitivity-1m/runs.tar.gz (7.4 MB,
# 247 kB per run); unpack them into the parity directory beside the headline's.
# Reproduce: qntrpo sweep experiments/sensitivity-1m.yaml --out runs/parity --workers 2 --report docs/results/sensitivity-1m
envs:
  Hopper-v5: {}
  Walker2d-v5: {}
  HalfCheetah-v5:
    qntrpo-zoo-guardstop-ratio20-powell: {final_kl_limit: 0.04, inner_kl_limit: 0.04}
    qntrpo-zoo-guardstop-ratio20-powell-r0025: {final_kl_limit: 0.04, inner_kl_limit: 0.04}
algos:
  qntrpo-zoo-guardstop-ratio20-powell: &defaults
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
  qntrpo-zoo-guardstop-ratio20-powell-r0025: {<<: *defaults, initial_radius: 0.0025}
  trpo-zoo: {algo: trpo, preset: zoo}
  trpo-zoo-kl0.02: {algo: trpo, preset: zoo, max_kl: 0.02}
  sb3-trpo: {}
seeds: 5
total_steps: 1000000
thresholds: {Hopper-v5: 1500, Walker2d-v5: 1500, HalfCheetah-v5: 1500}
budgets: [250000, 500000, 1000000]
eval_episodes: 10
