# The headline (the fair-test issue): the best QNTRPO configuration of the screen (docs/results/fair-screen:
# the zoo engine, δ̄ 0.4, K 10, the final KL check at TRPO's target), our TRPO with the zoo preset and
# sb3-contrib's TRPO with the rl-zoo settings, 1M steps, 5 seeds, the same final evaluation (10
# deterministic episodes) and AUC (mean training return over the run) for all three.
# The trpo-zoo and sb3-trpo cells are those of experiments/parity.yaml (the same settings): sweeping into
# the parity directory reuses them (qntrpo unpack docs/results/parity/runs.tar.gz --out runs/parity).
# Reproduce: qntrpo sweep experiments/headline.yaml --out runs/parity --workers 2 --report docs/results/headline
# Staged: stage 1 ran QNTRPO on Hopper and Walker2d (5 seeds each) and HalfCheetah to ~240k (seeds 0-1);
# docs/results/headline/qntrpo-runs.tar.gz holds these QNTRPO runs. To go on: unpack the parity archive into
# runs/parity, unpack this one into runs/headline-stage and move its <env>/qntrpo-zoo directories into
# runs/parity/<env>/, then run the command above.
envs:
  Hopper-v5: {}
  Walker2d-v5: {}
  HalfCheetah-v5: {qntrpo-zoo: {final_kl_limit: 0.04}}
algos:
  qntrpo-zoo: {algo: qntrpo, preset: zoo, final_kl_limit: 0.01, max_radius: 0.4, inner_iterations: 10}
  trpo-zoo: {algo: trpo, preset: zoo}
  sb3-trpo: {}
seeds: 5
total_steps: 1000000
thresholds: {Hopper-v5: 1500, Walker2d-v5: 1500, HalfCheetah-v5: 1500}
budgets: [250000, 500000, 1000000]
eval_episodes: 10
