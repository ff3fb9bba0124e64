# Images: QNTRPO on MinAtar (10×10 multi-channel images) with its convolutional policy, beside our TRPO and
# sb3-contrib's TRPO with CnnPolicy and the same encoder (qntrpo.integrations.sb3.image_policy_kwargs: 16 3×3 filters,
# then two tanh layers of 64, an encoder each for the actor and the critic); the library's defaults for
# every line (2 envs × 1024 steps, the critic's 20 Adam epochs, the KL at 0.01, the pixels scaled, the
# rewards normalised), the same final evaluation (10 deterministic episodes) and AUC. Run once with the
# defaults frozen for the MuJoCo benchmark (experiments/benchmark.yaml); nothing is tuned here.
# The cost at this size (70,547 actor parameters): python -m bench.images (bench/results/images.md).
# 500k steps a run: about 50 min for QNTRPO, 15 for either TRPO on one core of a 2-core machine, so about
# 2 hours a game with two runs at a time. Run it a game at a time (--env), each stage committed with an
# archive of its runs (qntrpo pack --final).
# Reproduce: qntrpo sweep experiments/minatar.yaml --out runs/minatar --workers 2 --env MinAtar/Breakout-v1
# The report: qntrpo report runs/minatar --spec experiments/minatar.yaml --out docs/results/minatar
envs:
  MinAtar/Breakout-v1: {}
  MinAtar/SpaceInvaders-v1: {}
algos:
  qntrpo: {}
  trpo: {}
  sb3-trpo: {}
seeds: 3
total_steps: 500000
budgets: [125000, 250000, 500000]
eval_episodes: 10
