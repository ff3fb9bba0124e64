# The matched-KL control of the headline: is what QNTRPO with the inner KL guard gains over TRPO the step
# rule, or only the larger step? Its steps take about the KL of its limit per iteration (0.0094 per action
# dimension on Hopper at the screen, where TRPO at max_kl 0.01 takes 0.0064, its quadratic model of the
# KL overestimating the actual one), so TRPO runs here with max_kl raised by half (0.015; HalfCheetah
# 0.06), the KL per iteration read beside each in the report.
# The qntrpo-zoo-innerkl and trpo-zoo cells are the headline's (seeds 0-2): sweeping into its directory
# reuses them. The 9 trpo-zoo-kl runs are docs/results/matched-kl-1m/runs.tar.gz. On HalfCheetah QNTRPO's
# steps turned out the smaller (a KL of 0.019 per iteration against the zoo TRPO's 0.027), so there the
# zoo TRPO is already the control at a larger step, and max_kl 0.06 (0.046) a larger one still.
# Reproduce: qntrpo sweep experiments/matched-kl-1m.yaml --out runs/parity --workers 2 --report docs/results/matched-kl-1m
envs:
  Hopper-v5: {}
  Walker2d-v5: {}
  HalfCheetah-v5:
    qntrpo-zoo-innerkl: {final_kl_limit: 0.04, inner_kl_limit: 0.04}
    trpo-zoo-kl: {max_kl: 0.06}
algos:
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
