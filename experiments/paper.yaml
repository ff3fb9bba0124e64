# The paper's experiment (its Figure 2 and Table 2) at its own length, on the local pool in stages: the
# paper's settings (batch 15000, γ 0.99, λ 0.97, δ̄ 0.1, K 10, no final KL check; the other QNTRM
# parameters its defaults) with the library's measured-harmless speed settings (Fisher on a fifth of the
# batch, docs/results/speedups), QNTRPO and TRPO, 3 seeds. Humanoid-v5 to 5.25M steps (350 iterations),
# where the paper's QNTRPO reaches about 3000; the other tasks to 3M (200 iterations), where its curves
# separate. 24 runs, 5.25M × 6 + 3M × 18 = 85.5M steps: about 5 hours of a 2-core machine running two at
# a time (from the seconds per 1M steps in docs/results/1m), so in stages, each packed and committed before
# the next (qntrpo pack runs/paper --out docs/results/paper/runs.tar.gz):
#   qntrpo sweep experiments/paper.yaml --out runs/paper --workers 2 --until 1000000
#   qntrpo sweep experiments/paper.yaml --out runs/paper --workers 2 --until 2000000
#   qntrpo sweep experiments/paper.yaml --out runs/paper --workers 2 --until 3000000
#   qntrpo sweep experiments/paper.yaml --out runs/paper --workers 2 --report docs/results/paper
# (a new machine starts each stage with qntrpo unpack docs/results/paper/runs.tar.gz --out runs/paper).
# Stage 1 (every run to 1M steps, 24M steps) ran on 2026-12-15 on a 2-core AMD EPYC in 87 minutes, two
# runs at a time. Stage 2a (--until 2000000: every run to 2,010,000 steps, 134 iterations) ran on
# 2026-12-15 on the same machine in 75 minutes. Stage 2b (--until 3000000: Hopper-v5, Walker2d-v5 and
# HalfCheetah-v5 finished at 3M, Humanoid-v5 at 3M of its 5.25M, 200 iterations) ran on 2026-12-15 on a
# 2-core Intel Xeon in 60 minutes. Stage 3 (the last command: Humanoid-v5 from 3M to 5.25M, 150
# iterations; the other runs are finished and skipped) ran on 2026-12-15 on the same Intel Xeon in 68
# minutes. The archive holds every run at its end (5.3 MB, 220 kB per run), and
# docs/results/paper/report.md reports them (qntrpo report runs/paper --out docs/results/paper --spec
# experiments/paper.yaml; its reading is docs/results/paper/reading.md).
envs:  # in the order the sweep runs them: the 3M-step tasks first, so that a stage ends them first
  HalfCheetah-v5: {}
  Hopper-v5: {}
  Walker2d-v5: {}
  Humanoid-v5: {total_steps: 5250000}
algos: [qntrpo, trpo]
preset: paper   # with the Fisher on a fifth of the batch: the speed setting the header names
fisher_fraction: 0.2
seeds: 3
total_steps: 3000000
batch_size: 15000
gamma: 0.99
gae_lambda: 0.97
max_radius: 0.1
inner_iterations: 10
final_kl_limit: null
thresholds: {Humanoid-v5: 3000, HalfCheetah-v5: 1500, Hopper-v5: 2500, Walker2d-v5: 2500}
budgets: [1000000, 3000000, 5250000]
eval_episodes: 10
