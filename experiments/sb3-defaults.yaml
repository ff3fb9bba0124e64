# qntrpo.integrations.sb3.QNTRPO at the library's defaults beside the engine's QNTRPO at the same defaults, with
# sb3-contrib's TRPO as the reference: does the SB3 class learn as the engine does? Both QNTRPO lines take
# their step from QNTRPOConfig(): δ̄ 0.4, K 10, Powell's damped update, the scaled initial Hessian, the
# inner KL guard and the final KL check at 0.01, the ratio guard at 20 with the guard stop; the class
# takes them by itself (qntrpo.integrations.sb3.QNTRPO("MlpPolicy", env)), and so does the sb3-qntrpo peer without a
# preset. The class's observation statistics then learned at every step, VecNormalize's own timing; it has
# since learned them once per rollout by default (experiments/sb3-rollout-norm.yaml), so the line names
# obs_norm_update: step. The zoo's HalfCheetah target KL of 0.04 goes to every line, as in experiments/benchmark.yaml.
# The qntrpo and sb3-trpo cells are those of experiments/benchmark.yaml (seeds 0-2 of its development
# tasks): sweeping into the benchmark directory reuses them, and only the 9 sb3-qntrpo-defaults runs are new.
# Reproduce: qntrpo sweep experiments/sb3-defaults.yaml --out runs/benchmark --workers 2 --report docs/results/sb3-defaults
# Stage 1 (Hopper-v5, Walker2d-v5; 6 new runs) ran on 2026-12-22 on a 2-core Intel Xeon, one --env at a time:
# docs/results/sb3-defaults/sb3-qntrpo-defaults-stage1-runs.tar.gz. Stage 2 (HalfCheetah-v5; 3 new runs) the same day on the
# Intel Xeon: docs/results/sb3-defaults/sb3-qntrpo-defaults-stage2-runs.tar.gz (docs/results/sb3-defaults/reading.md).
envs:
  Hopper-v5: {}
  Walker2d-v5: {}
  HalfCheetah-v5:
    qntrpo: {final_kl_limit: 0.04, inner_kl_limit: 0.04}
    sb3-qntrpo-defaults: {final_kl_limit: 0.04, inner_kl_limit: 0.04}
algos:
  qntrpo: {}
  sb3-qntrpo-defaults: {algo: sb3-qntrpo, obs_norm_update: step}
  sb3-trpo: {}
seeds: 3
total_steps: 1000000
thresholds: {Hopper-v5: 1500, Walker2d-v5: 1500, HalfCheetah-v5: 1500}
budgets: [250000, 500000, 1000000]
eval_episodes: 10
